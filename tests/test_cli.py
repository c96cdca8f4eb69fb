"""The edgenav command, run in-process (and once through the installed console script)."""

import json
import shutil
import subprocess

import pytest

from edgenavmamba.cli import main


def test_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for command in ("fit", "validate", "test", "predict", "info"):
        assert command in out


def test_no_command_prints_help(capsys: pytest.CaptureFixture[str]) -> None:
    assert main([]) == 0
    assert "usage: edgenav" in capsys.readouterr().out


def test_info_json_has_the_documented_keys(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "edgenavmamba_tiny", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert {"params", "size_mb", "macs_no_scan", "macs_with_scan"} <= set(info)
    assert info["macs_with_scan"] > info["macs_no_scan"] > 0


def test_info_table_lists_every_variant(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "--img-size", "64"]) == 0
    out = capsys.readouterr().out
    assert "edgenavmamba_student_unshared" in out and "edgenavmamba_teacher" in out
    header, *rows = out.splitlines()[:-1]
    assert len({len(row) for row in [header, *rows]}) == 1  # the columns line up, the longest name too


def test_unknown_model_is_a_one_line_error(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["info", "yolo11n"]) == 2
    captured = capsys.readouterr()
    assert captured.err.count("\n") == 1
    assert captured.err.startswith("edgenav: error: unknown model 'yolo11n'; registered models:")
    assert "Traceback" not in captured.err


def test_lightning_subcommands_are_lightning_cli(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["fit", "--help"])
    assert exit_info.value.code == 0
    assert "--trainer" in capsys.readouterr().out


def test_console_script_is_installed() -> None:
    executable = shutil.which("edgenav")
    assert executable, "edgenav is not on PATH: install the package (pip install -e .)"
    result = subprocess.run([executable, "--help"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and "info" in result.stdout
