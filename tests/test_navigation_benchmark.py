"""benchmarks/navigation.py: training columns of a PPO run trained elsewhere come from an earlier record."""

import importlib.util
import json
from pathlib import Path

import pytest

from edgenavmamba.errors import EdgeNavError

ROOT = Path(__file__).resolve().parent.parent


def _load(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "benchmarks" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


NAVIGATION = _load("navigation")


def _record(tmp_path: Path) -> Path:
    row = {"scenario": "three_boxes", "run": "runs/nav/three_boxes", "detector": "oracle", "timesteps": 1000,
           "training_success_last_100": 0.5, "ppo_wall_s": 60.0}  # fmt: skip
    path = tmp_path / "navigation.json"
    path.write_text(json.dumps({"commit": "abcdef0123456789", "date": "2026-12-17T00:00:00", "rows": [row]}))
    return path


def test_the_earlier_record_gives_the_columns_and_where_they_came_from(tmp_path) -> None:
    found = NAVIGATION.earlier_training_columns(_record(tmp_path))
    columns = found[("three_boxes", 1000)]
    assert (columns["training_success_last_100"], columns["ppo_wall_s"]) == (0.5, 60.0)
    assert columns["run"] == "runs/nav/three_boxes"
    assert columns["training_columns_from"]["commit"] == "abcdef0123456789"
    assert ("three_boxes", 2000) not in found  # another policy's timesteps: not the same policy


def test_a_record_that_took_them_from_another_keeps_the_first_source(tmp_path) -> None:
    path = _record(tmp_path)
    record = json.loads(path.read_text())
    record["rows"][0]["training_columns_from"] = {"file": "old.json", "commit": "0123", "date": "2026-12-01"}
    record["commit"] = "fedcba"
    path.write_text(json.dumps(record))
    columns = NAVIGATION.earlier_training_columns(path)[("three_boxes", 1000)]
    assert columns["training_columns_from"]["file"] == "old.json"


@pytest.mark.parametrize("text", ["{not json", '{"rows": [{"scenario": "one_box"}]}', "[]"])
def test_a_file_that_is_no_navigation_record_is_a_one_line_error(tmp_path, text) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(EdgeNavError, match=r"bad\.json: not a navigation record") as error:
        NAVIGATION.earlier_training_columns(path)
    assert "\n" not in str(error.value)


def test_the_table_names_where_its_training_columns_came_from() -> None:
    render = _load("render_readme")
    source = {"file": "benchmarks/results/navigation.json", "commit": "abcdef0123456789", "date": "2026-12-17T00:00"}
    record = {"rows": [{"training_columns_from": source}]}
    note = render._earlier_training_note(record)
    assert "`benchmarks/results/navigation.json` at commit `abcdef012345` (2026-12-17)" in note
    assert render._earlier_training_note({"rows": [{}]}) == ""


def test_another_record_leaves_the_docs_pictures_alone(tmp_path, monkeypatch) -> None:
    docs = {path: path.read_bytes() for path in (ROOT / "docs").glob("*.gif")}
    docs[ROOT / "docs" / "success_rate.png"] = (ROOT / "docs" / "success_rate.png").read_bytes()
    out = tmp_path / "navigation_other.json"
    argv = ["navigation.py", "--scenarios", "three_boxes", "--detectors", "oracle", "--episodes", "1",
            "--workers", "1", "--runs", str(tmp_path), "--out", str(out)]  # fmt: skip
    monkeypatch.setattr("sys.argv", argv)
    NAVIGATION.main()
    assert [row["scenario"] for row in json.loads(out.read_text())["rows"]] == ["three_boxes"]
    assert all(path.read_bytes() == data for path, data in docs.items())
    assert not NAVIGATION.is_project_record(out)
    assert NAVIGATION.is_project_record(ROOT / "benchmarks" / "results" / "navigation.json")
