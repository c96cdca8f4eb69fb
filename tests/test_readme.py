"""The README's tables are generated from benchmarks/results, and stay in sync with them."""

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_tables_match_the_results_files() -> None:
    spec = importlib.util.spec_from_file_location("render_readme", ROOT / "benchmarks" / "render_readme.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    readme = (ROOT / "README.md").read_text()
    assert module.render(readme) == readme, "run: python benchmarks/render_readme.py"
    for name in module.TABLES:
        assert f"<!-- BEGIN {name} -->" in readme


def test_ci_runs_the_readme_test_command() -> None:
    readme = (ROOT / "README.md").read_text()
    marker = readme.index("<!-- ci-test-command -->")
    command = readme[marker:].split("```bash\n", 1)[1].split("\n", 1)[0]
    assert "pip install" in command and "pytest" in command
    assert "ci-test-command" in (ROOT / ".ci" / "run").read_text()
