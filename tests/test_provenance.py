"""Honest provenance: no machine's checkout path in the repository or in recorded commands, and
the project's own result files are written only when a command is told to."""

import inspect
import json
import subprocess
import sys
from pathlib import Path

import pytest

from edgenavmamba.cli import build_parser
from edgenavmamba.measure import recorded_command, repo_relative, write_results

ROOT = Path(__file__).resolve().parent.parent
BINARY_SUFFIXES = {".onnx", ".ckpt", ".zip", ".png", ".gif", ".pt", ".bin", ".safetensors"}


def _git(*args: str) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")


def test_no_tracked_text_file_holds_the_checkout_path() -> None:
    top = Path(_git("rev-parse", "--show-toplevel").stdout.decode().strip())
    needles = {str(p).encode() for p in (top, ROOT, top.resolve())}
    found = []
    for name in filter(None, _git("ls-files", "-z").stdout.decode().split("\0")):
        path = top / name
        if path.suffix in BINARY_SUFFIXES or path.is_symlink() or not path.is_file():
            continue
        if any(needle in path.read_bytes() for needle in needles):
            found.append(name)
    assert not found, f"{top} appears in {found}: write paths relative to the repository"


def test_recorded_commands_are_relative_to_the_repository(tmp_path: Path) -> None:
    root = tmp_path / "checkout"
    console = [str(root / ".venv/bin/edgenav"), "ablate", "--config", str(root / "edgenavmamba/configs/study.yaml")]
    console += [f"--out={root / 'runs/ablate/a.json'}", "/tmp/prof/model.onnx", "data/shapes"]
    assert recorded_command(console, root) == (
        "edgenav ablate --config edgenavmamba/configs/study.yaml --out=runs/ablate/a.json /tmp/prof/model.onnx "
        "data/shapes"
    )
    script = [str(root / "benchmarks/latency.py"), "--out", str(root / "benchmarks/results/latency.json")]
    assert recorded_command(script, root) == "python benchmarks/latency.py --out benchmarks/results/latency.json"
    assert recorded_command(["benchmarks/scan.py", "--name", "two words"], root) == (
        "python benchmarks/scan.py --name 'two words'"
    )
    assert recorded_command(["-c", "--flag"], root) == "python -c '<inline code, not recorded>' --flag"
    assert repo_relative(str(root), root) == "."
    assert repo_relative(f"{root}2/x.onnx", root) == f"{root}2/x.onnx"  # a sibling folder is outside


def test_result_files_record_the_command_as_typed_in_the_repository(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(ROOT)
    argv = [str(ROOT / ".venv/bin/edgenav"), "bench", "--models", str(ROOT / "edgenavmamba/weights/x.onnx")]
    monkeypatch.setattr(sys, "argv", argv)
    record = json.loads(write_results(tmp_path / "r.json", {"rows": []}).read_text())
    assert record["command"] == "edgenav bench --models edgenavmamba/weights/x.onnx"
    pinned = json.loads(write_results(tmp_path / "s.json", {"rows": []}, commit="abc123").read_text())
    assert pinned["commit"] == "abc123"  # read by a script before it changed tracked files


@pytest.mark.parametrize(
    ("command", "option", "project_file"),
    [
        ("bench", "out", "benchmarks/results/edge_bench.json"),
        ("ablate", "out", "benchmarks/results/ablations.json"),
        ("ablate", "plot", "docs/ablations.png"),
    ],
)
def test_bench_and_ablate_write_the_projects_results_only_when_told(command, option, project_file) -> None:
    parser = build_parser()
    assert getattr(parser.parse_args([command]), option).startswith("runs/")
    assert getattr(parser.parse_args([command, f"--{option}", project_file]), option) == project_file


def test_python_defaults_of_bench_and_ablate_write_under_runs() -> None:
    from edgenavmamba.ablate import run_study
    from edgenavmamba.edge.bench import DEFAULT_OUT

    defaults = inspect.signature(run_study).parameters
    assert str(defaults["out"].default).startswith("runs/") and str(defaults["plot"].default).startswith("runs/")
    assert DEFAULT_OUT.parts[0] == "runs"


def test_every_benchmark_records_the_commit_it_started_on() -> None:
    """A benchmark runs for minutes; what lands meanwhile must not be credited with its figures."""
    late = []
    for script in sorted((ROOT / "benchmarks").glob("*.py")):
        body = script.read_text().split("\ndef ", 1)[-1]  # the code after the imports
        call = body.find("write_results(")
        if call < 0:
            continue
        start = body.find("commit = git_commit()")
        if start < 0 or start > call or "commit=commit" not in body[call:]:
            late.append(script.name)
    assert not late, f"{late} read the commit when they write: read it first and pass write_results(..., commit=)"
