"""`edgenav ablate` on a tiny study: trains, resumes (skips what is finished), measures, tabulates."""

import json
from pathlib import Path

import pytest

from edgenavmamba.ablate import load_study, with_provenance
from edgenavmamba.cli import main
from edgenavmamba.data.generate import GenerateConfig, generate_dataset

SIZE = 64
TINY = [
    "--model.init_args.model", "edgenavmamba_tiny",
    "--data.init_args.image_size", str(SIZE),
    "--data.init_args.batch_size", "4",
    "--data.init_args.num_workers", "0",
    "--trainer.limit_train_batches", "2",
    "--trainer.limit_val_batches", "1",
]  # fmt: skip


def write_study(folder: Path, data: Path) -> Path:
    runs = [
        {"name": "teacher", "configs": ["teacher.yaml"], "args": TINY},
        {"name": "student", "configs": ["student.yaml"], "args": TINY},
    ]
    study = {
        "data": str(data),
        "max_epochs": 1,
        "precision": "32-true",
        "image_size": SIZE,
        "latency_repeats": 3,
        "navigation": {"scenario": "three_boxes", "episodes": 1, "seed": 5},
        "runs": runs,
    }
    path = folder / "study.yaml"
    path.write_text(json.dumps(study))  # JSON is YAML
    return path


@pytest.mark.slow  # about 200 s: trains, measures and resumes a whole tiny study
def test_a_tiny_study_trains_measures_and_resumes(tmp_path: Path, monkeypatch) -> None:
    data = tmp_path / "shapes"
    generate_dataset(data, GenerateConfig(num_images=12, image_size=SIZE, seed=3), workers=1, progress=False)
    study = write_study(tmp_path, data)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "ablations.json"
    assert main(["ablate", "--config", str(study), "--out", str(out), "--plot", str(tmp_path / "plot.png")]) == 0
    record = json.loads(out.read_text())
    assert record["complete"] and [r["name"] for r in record["rows"]] == ["teacher", "student"]
    for row in record["rows"]:
        assert row["epochs"] == 1 and row["params"] > 0 and row["latency_ms_p50"] > 0
        assert 0.0 <= row["map50_95"] <= row["map50"] <= 1.0
        assert set(row["per_class"]) <= {"red", "blue", "black"}
        assert row["navigation"]["episodes"] == 1 and row["train_seconds"] > 0
        assert row["precision"] == record["precision"]  # what it was trained at
    assert (tmp_path / "plot.png").read_bytes()[:4] == b"\x89PNG"
    assert {"command", "commit", "date", "machine"} <= set(record)
    assert all(row["provenance"]["commit"] == record["commit"] for row in record["rows"])
    # A second run trains nothing (every run has its epochs) and reads the cached measurements.
    best = tmp_path / "runs/teacher/checkpoints/best.ckpt"
    stamp = best.stat().st_mtime
    assert main(["ablate", "--config", str(study), "--out", str(out), "--plot", ""]) == 0
    assert best.stat().st_mtime == stamp

    def measured(rows: list[dict]) -> list[dict]:  # latencies are timed afresh on every call
        return [{k: v for k, v in row.items() if not k.startswith("latency")} for row in rows]

    assert measured(json.loads(out.read_text())["rows"]) == measured(record["rows"])

    # An epoch that does not beat the best checkpoint still counts: the cached row takes the
    # epochs and seconds of last.ckpt afresh.
    import torch

    last = tmp_path / "runs/student/checkpoints/last.ckpt"
    state = torch.load(last, weights_only=True)
    state["epoch"] += 1
    timer = next(k for k in state["callbacks"] if k.startswith("Timer"))
    state["callbacks"][timer]["time_elapsed"]["train"] += 100.0
    torch.save(state, last)
    assert main(["ablate", "--config", str(study), "--no-train", "--out", str(out), "--plot", ""]) == 0
    student = json.loads(out.read_text())["rows"][1]
    assert student["epochs"] == 2 and student["best_epoch"] == 1
    assert student["train_seconds"] == pytest.approx(record["rows"][1]["train_seconds"] + 100.0)
    state["epoch"] -= 1
    state["callbacks"][timer]["time_elapsed"]["train"] -= 100.0
    torch.save(state, last)

    # A newly trained policy (runs/nav/ here comes before the shipped one): only navigation is
    # measured again; the exported detectors are not touched.
    import shutil

    from edgenavmamba.weights import policy_zip

    exported = sorted((tmp_path / "runs/teacher/study").glob("*.onnx"))[0]
    stamp = exported.stat().st_mtime
    (tmp_path / "runs/nav/three_boxes").mkdir(parents=True)
    shutil.copy(policy_zip("three_boxes"), tmp_path / "runs/nav/three_boxes/policy.zip")
    assert main(["ablate", "--config", str(study), "--out", str(out), "--plot", ""]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["navigation"]["policy"] for r in rows] == ["runs/nav/three_boxes/policy.zip"] * 2
    assert exported.stat().st_mtime == stamp
    without_nav = [{k: v for k, v in row.items() if k != "navigation"} for row in measured(rows)]
    assert without_nav == [{k: v for k, v in row.items() if k != "navigation"} for row in measured(record["rows"])]


def test_study_errors_are_one_line(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("max_epoch: 3\nruns: [{name: a, configs: [teacher.yaml]}]\n")
    assert main(["ablate", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "unknown key(s) max_epoch" in err
    assert main(["ablate", "--only", "studnet", "--no-train"]) == 2
    assert "no run(s) named studnet" in capsys.readouterr().err


def test_the_shipped_study_names_every_ablation() -> None:
    study, _ = load_study("ablations/study.yaml")
    names = {r.name for r in study.runs}
    assert {"teacher", "student", "student_no_kd", "student_nossm", "student_unshared"} <= names
    assert {"student_no_feat", "student_no_logit_kd", "student_d4", "student_d16"} <= names


def test_a_run_without_configs_is_refused(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("runs: [{name: a}]\n")
    assert main(["ablate", "--config", str(bad)]) == 2
    assert "each run needs a name and a list of configs" in capsys.readouterr().err


def test_a_row_keeps_the_provenance_of_the_measurement_it_came_from() -> None:
    now = {"command": "edgenav ablate --only b", "commit": "new", "date": "2026-12-22", "machine": {}}
    old_table = {"command": "edgenav ablate", "commit": "old", "date": "2026-12-01", "machine": {}}
    kept = {"name": "a", "map50": 0.9, "map50_95": 0.6, "best_epoch": 3, "selected_on": None}
    earlier = {**old_table, "rows": [kept, {**kept, "name": "b"}]}
    # A row from before rows carried their own provenance: the table it was in made it.
    assert with_provenance(kept, earlier, now)["provenance"] == old_table
    # Its own provenance, when it has one, stays.
    own = {**kept, "provenance": {"commit": "older"}}
    assert with_provenance(own, {**earlier, "rows": [own]}, now)["provenance"] == {"commit": "older"}
    # A new measurement of a row the earlier table had: this invocation made it.
    remeasured = {**kept, "name": "b", "map50": 0.95}
    assert with_provenance(remeasured, earlier, now)["provenance"] == now
    assert with_provenance({**kept, "name": "c"}, earlier, now)["provenance"] == now
    assert with_provenance(kept, {}, now)["provenance"] == now
