"""The tables of the README and of docs/*.md are generated from benchmarks/results, and stay in sync."""

import importlib.util
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def _render_module():
    spec = importlib.util.spec_from_file_location("render_readme", ROOT / "benchmarks" / "render_readme.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


RENDER = _render_module()


@pytest.mark.parametrize("path", RENDER.TARGETS, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_tables_match_the_results_files(path: Path) -> None:
    text = path.read_text()
    assert RENDER.render(text) == text, "run: python benchmarks/render_readme.py"


def test_every_table_is_shown_somewhere() -> None:
    texts = [path.read_text() for path in RENDER.TARGETS]
    missing = [name for name in RENDER.TABLES if not any(f"<!-- BEGIN {name} -->" in text for text in texts)]
    assert not missing, f"tables in no target file: {missing}"
    assert RENDER.README in RENDER.TARGETS


def test_ci_runs_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    marker = readme.index("<!-- ci-test-command -->")
    command = readme[marker:].split("```bash\n", 1)[1].split("\n", 1)[0]
    assert "pip install" in command and "pytest" in command
    assert "ci-test-command" in (ROOT / ".ci" / "run").read_text()
