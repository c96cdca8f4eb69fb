"""The tables of the README and of docs/*.md are generated from benchmarks/results, and stay in sync."""

import importlib.util
import json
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


def test_the_models_table_takes_each_file_from_its_newest_ship(tmp_path: Path, monkeypatch) -> None:
    def ship(name: str, date: str, **entries: float) -> None:
        record = {"date": date}
        for key, map50 in entries.items():
            suffix = ".onnx" if key.endswith("_onnx") else ".ckpt"
            record[key] = {"weights": f"edgenavmamba/weights/{key.rsplit('_', 1)[0]}{suffix}", "map50": map50}
        (tmp_path / f"shipped_{name}weights.json").write_text(json.dumps(record))

    ship("", "2026-12-01", student_ckpt=0.84, teacher_ckpt=0.97, teacher_stored=0.96)
    ship("aa_", "2026-11-01", student_ckpt=0.50)  # sorts first, the oldest ship
    ship("student_", "2026-12-18", student_ckpt=0.97)
    ship("zz_", "2026-11-15", student_ckpt=0.99)  # sorts last, older than student_
    ship("hybrid_", "2026-12-10", hybrid_ckpt=0.90, hybrid_onnx=0.91)
    monkeypatch.setattr(RENDER, "RESULTS", tmp_path)
    accuracy = {name: result["map50"] for name, result in RENDER._shipped_accuracy().items()}
    # the newest ship of each file; within one, the shipped copy over its source and ONNX over both
    assert accuracy == {"student.onnx": 0.97, "teacher.onnx": 0.96, "hybrid.onnx": 0.91}


def test_the_train_speed_table_takes_its_epoch_from_the_record(tmp_path: Path, monkeypatch) -> None:
    rows = [
        {"run": "teacher", "seconds_per_step": 3.0, "minutes_per_epoch": 0.0},
        {"run": "student (no KD)", "seconds_per_step": 1.0, "minutes_per_epoch": 0.0},
        {"run": "student (KD)", "seconds_per_step": 2.5, "minutes_per_epoch": 0.0},
    ]
    record = {
        "command": "python benchmarks/train_speed.py", "commit": "0" * 40, "date": "2026-12-21",
        "machine": {"cpu": "a CPU", "cores": 2}, "batch_size": 16, "image_size": 160, "train_images": 800, "rows": rows,
    }  # fmt: skip
    (tmp_path / "train_speed.json").write_text(json.dumps(record))
    monkeypatch.setattr(RENDER, "RESULTS", tmp_path)
    table = RENDER.train_speed_table()
    assert "batch 16, 160 px" in table and "(50 steps)" in table  # 800 images at batch 16
    assert "| student (KD) | 2.50 | 2.1 | 2.50x |" in table  # 2.5 s x 50 steps; against its no-KD row
    assert "| teacher | 3.00 | 2.5 |  |" in table


def test_not_trained_follows_the_study_file(tmp_path: Path) -> None:
    study = tmp_path / "study.yaml"
    study.write_text("runs:\n  - {name: a, configs: [x.yaml]}\n  - {name: b, configs: [x.yaml], seeds: [0, 1]}\n")
    record = {"study": str(study), "rows": [{"name": "a"}], "not_trained": []}  # written before b was added
    assert RENDER._not_trained_note(record) == "\nNot trained yet: `b`, `b_seed1`.\n"
    record["rows"] += [{"name": "b"}, {"name": "b_seed1"}]
    assert RENDER._not_trained_note(record) == ""
    gone = {"study": str(tmp_path / "removed.yaml"), "rows": [], "not_trained": ["c"]}
    assert RENDER._not_trained_note(gone, quote=False) == "\nNot trained yet: c.\n"


def test_a_study_table_names_the_runs_that_made_its_earlier_rows() -> None:
    machine = {"cpu": "AMD EPYC", "cores": 2}
    last = {"command": "edgenav ablate --only b", "commit": "b" * 40, "date": "2026-12-22T00:00:00", "machine": machine}
    older = {**last, "command": "edgenav ablate --only a", "commit": "a" * 40 + "-dirty", "date": "2026-12-13T00:00:00"}
    record = {**last, "rows": [{"name": "a", "provenance": older}, {"name": "b", "provenance": last}]}
    text = RENDER._study_provenance(record)
    assert "timed every row's latency side by side" in text
    record["rows"][0]["latency_timing"] = "an earlier run: round-robin over 2 runs, 50 rounds"
    assert "timed the latency of `b`; the other rows keep an earlier run's" in RENDER._study_provenance(record)
    assert "`a` at `aaaaaaaaaaaa-dirty` (2026-12-13)" in text and "`b` at" not in text
    # A row trained at another precision than the table's says so.
    record["precision"] = "32-true"
    record["rows"][0]["precision"] = "bf16-mixed"
    assert "`a` at `aaaaaaaaaaaa-dirty` (2026-12-13, bf16-mixed)" in RENDER._study_provenance(record)
    # Rows all made by the file's own run: the plain footer.
    record["rows"] = record["rows"][1:]
    assert RENDER._study_provenance(record) == RENDER._provenance(record)


def test_a_study_table_marks_rows_that_navigated_with_another_policy() -> None:
    last = {"command": "edgenav ablate --only b", "commit": "b" * 40, "date": "2026-12-22", "machine": {}}
    rows = [{"name": "a", "provenance": {**last, "commit": "a" * 40}, "navigation": {"policy": "runs/old.zip"}}]
    rows += [{"name": "b", "provenance": last, "navigation": {"policy": "weights/new.zip"}}]
    note, marked = RENDER._other_policies({**last, "rows": rows})
    assert marked == {"a"} and "`runs/old.zip`, an earlier policy; the other rows with `weights/new.zip`" in note
    rows[0]["navigation"]["policy"] = "weights/new.zip"
    assert RENDER._other_policies({**last, "rows": rows}) == ("", set())


def test_the_kd_table_says_when_the_kd_terms_switch_on(tmp_path: Path, monkeypatch) -> None:
    record = json.loads((RENDER.RESULTS / "kd.json").read_text())
    row = next(r for r in record["rows"] if r["name"] == "edge_student_stride4_kd_logits")
    start = "model.init_args.kd_start_epoch"
    late = {**row, "name": "late", "epochs": 24, "overrides": {**row["overrides"], start: 20}}
    never = {**late, "name": "never", "overrides": {**late["overrides"], start: 24}}
    (tmp_path / "kd.json").write_text(json.dumps({**record, "rows": [row, late, never]}))
    monkeypatch.setattr(RENDER, "RESULTS", tmp_path)
    cells = [line.split(" | ") for line in RENDER.kd_table().splitlines() if line.startswith("| ")]
    lines = {cell[0]: cell[2] for cell in cells}
    assert lines["| edge_student_stride4_kd_logits"] == "KL"
    assert lines["| late"] == "KL from epoch 20"
    assert lines["| never"] == "none"  # a KD module whose terms never switch on trains from labels alone


def test_the_accuracy_table_names_a_checkpoint_without_a_card_by_its_path() -> None:
    row = {"label": "lead", "variant": None, "weights": "runs/lead/checkpoints/best.ckpt", "split": "test",
           "images": 3, "map50": 0.9, "map50_95": 0.8, "recall_by_side": {}}  # fmt: skip
    record = {**json.loads((ROOT / "benchmarks/results/detector_accuracy_seed7.json").read_text()), "rows": [row]}
    table = RENDER._detector_accuracy_rows(record)
    assert "lead (`runs/lead/checkpoints/best.ckpt`)" in table and "None" not in table
