"""benchmarks/training_curves.py: curves of runs trained elsewhere come from an earlier record."""

import importlib.util
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _load_script():
    spec = importlib.util.spec_from_file_location("training_curves", ROOT / "benchmarks" / "training_curves.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


CURVES = _load_script()


def _run(monkeypatch, *argv: str) -> int:
    monkeypatch.setattr(sys, "argv", ["training_curves.py", *argv])
    return CURVES.main()


def test_a_run_gone_from_runs_keeps_its_curve_and_names_where_it_was_read(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # no runs/ here: every curve must come from the earlier record
    point = {"epoch": 0, "minutes": 3.5, "map50": 0.9, "map50_95": 0.6}
    older = {"source": "runs/old at commit 111111111111", "points": [point], "final_test": None}
    earlier = {"commit": "abcdef0123456789", "runs": {"seed2": {"points": [point], "final_test": None}, "old": older}}
    (tmp_path / "earlier.json").write_text(json.dumps(earlier))
    assert _run(monkeypatch, "--runs", "seed2", "old", "--earlier", "earlier.json", "--out", "curves.json") == 0
    runs = json.loads((tmp_path / "curves.json").read_text())["runs"]
    assert runs["seed2"] == {"source": "runs/seed2 at commit abcdef012345", "points": [point], "final_test": None}
    assert runs["old"]["source"] == "runs/old at commit 111111111111"  # first read there, not re-dated


@pytest.mark.parametrize("earlier", [None, "earlier.json", "bad.json"])
def test_a_run_found_nowhere_is_a_one_line_error(tmp_path, monkeypatch, capsys, earlier) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "earlier.json").write_text(json.dumps({"commit": "abc", "runs": {}}))
    (tmp_path / "bad.json").write_text("{not json")
    argv = ["--runs", "missing", "--out", "curves.json"] + (["--earlier", earlier] if earlier else [])
    assert _run(monkeypatch, *argv) == 2
    error = capsys.readouterr().err.strip()
    assert error.startswith("training_curves: error:") and "\n" not in error
    assert ("not a training_curves record" in error) if earlier == "bad.json" else ("runs/missing" in error)
    assert not (tmp_path / "curves.json").exists()


@pytest.mark.parametrize(
    "record",
    [
        "{not json",
        '{"commit": null, "runs": {}}',
        '{"commit": "abc", "runs": []}',
        '{"commit": "abc", "runs": {"x": 5}}',
    ],
    ids=["not-json", "no-commit", "runs-a-list", "run-not-a-dict"],
)
def test_a_malformed_earlier_record_is_a_one_line_error(tmp_path, monkeypatch, capsys, record) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "bad.json").write_text(record)
    assert _run(monkeypatch, "--runs", "x", "--earlier", "bad.json", "--out", "curves.json") == 2
    error = capsys.readouterr().err.strip()
    assert "bad.json: not a training_curves record" in error and "\n" not in error


def test_a_curve_read_from_a_dirty_tree_says_so(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    point = {"epoch": 0, "minutes": 3.5, "map50": 0.9, "map50_95": 0.6}
    earlier = {"commit": "abcdef0123456789-dirty", "runs": {"seed2": {"points": [point], "final_test": None}}}
    (tmp_path / "earlier.json").write_text(json.dumps(earlier))
    assert _run(monkeypatch, "--runs", "seed2", "--earlier", "earlier.json", "--out", "curves.json") == 0
    runs = json.loads((tmp_path / "curves.json").read_text())["runs"]
    assert runs["seed2"]["source"] == "runs/seed2 at commit abcdef012345-dirty"
