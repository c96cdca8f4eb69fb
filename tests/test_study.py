"""Study files: runs as overrides with seeds; the runner writes each run's names and folders."""

from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
import yaml

from edgenavmamba.ablate import check_run_folder, fit_arguments, load_study, run_overlay, selection_score
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.weights import TEACHER_CKPT, TEACHER_DFL_CKPT, TEACHER_STRIDE4_CKPT

ROOT = Path(__file__).resolve().parent.parent


def write_study(path: Path, runs: list[dict], **top) -> Path:
    path.write_text(yaml.safe_dump({"data": "data/shapes", "max_epochs": 3, **top, "runs": runs}))
    return path


def test_seeds_expand_into_named_runs_that_seed_trainer_and_loader(tmp_path: Path) -> None:
    study, _ = load_study(
        write_study(tmp_path / "s.yaml", [{"name": "a", "configs": ["edge_student.yaml"], "seeds": [0, 1, 2]}])
    )
    assert [r.name for r in study.runs] == ["a", "a_seed1", "a_seed2"]
    assert study.runs[2].overrides == {"seed_everything": 2, "data.init_args.seed": 2}


def test_the_runner_names_loggers_and_folders_after_the_run(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    run = {"name": "fast", "configs": ["edge_student.yaml"], "overrides": {"model.init_args.lr": 5e-4}}
    study, _ = load_study(write_study(tmp_path / "s.yaml", [run]))
    args = fit_arguments(study, study.runs[0])
    assert args[args.index("--model.init_args.lr") + 1] == "0.0005"
    overlay = yaml.safe_load((tmp_path / "runs/fast/run.yaml").read_text())
    assert "runs/fast/run.yaml" in args
    loggers = overlay["trainer"]["logger"]
    assert {(entry["init_args"]["save_dir"], entry["init_args"]["name"]) for entry in loggers} == {("runs", "fast")}
    dirpaths = [
        c["init_args"]["dirpath"] for c in overlay["trainer"]["callbacks"] if "dirpath" in c.get("init_args", {})
    ]
    assert sorted(dirpaths) == ["runs/fast/checkpoints", "runs/fast/checkpoints", "runs/fast/export"]  # best, last


def test_a_row_never_resumes_a_folder_that_another_command_or_other_settings_trained(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    row = {"name": "edge_student", "configs": ["edge_student.yaml"], "overrides": {"model.init_args.lr": 1e-3}}
    study, _ = load_study(write_study(tmp_path / "s.yaml", [row]))
    (tmp_path / "runs/edge_student/checkpoints").mkdir(parents=True)
    (tmp_path / "runs/edge_student/checkpoints/last.ckpt").touch()  # a plain `edgenav fit` left it
    with pytest.raises(EdgeNavError, match="not trained by study row edge_student"):
        check_run_folder(study, study.runs[0])
    (tmp_path / "runs/edge_student/checkpoints/last.ckpt").unlink()
    check_run_folder(study, study.runs[0])  # a fresh start records the row's settings
    fit_arguments(study, study.runs[0])
    (tmp_path / "runs/edge_student/checkpoints/last.ckpt").touch()
    check_run_folder(study, study.runs[0])  # the same settings resume
    study.runs[0].overrides["model.init_args.lr"] = 2e-3
    with pytest.raises(EdgeNavError, match="trained with other settings than row edge_student"):
        check_run_folder(study, study.runs[0])


def test_without_callbacks_drops_one_callback_and_rejects_an_unknown_one(tmp_path: Path) -> None:
    study, _ = load_study(
        write_study(
            tmp_path / "s.yaml",
            [{"name": "x", "configs": ["edge_student.yaml"], "without_callbacks": ["WarmupEMA"]}],
        )
    )
    names = [c["class_path"].rsplit(".", 1)[-1] for c in run_overlay(study.runs[0])["trainer"]["callbacks"]]
    assert "WarmupEMA" not in names and "ModelCheckpoint" in names
    study.runs[0].without_callbacks = ["EMA"]
    with pytest.raises(EdgeNavError, match="are not among its callbacks"):
        run_overlay(study.runs[0])


def test_the_shipped_recipe_study_loads_and_differs_row_by_row() -> None:
    study, _ = load_study("recipes/study.yaml")
    assert study.split == "test" and not study.navigate
    names = [r.name for r in study.runs]
    assert names[:2] == ["recipe_new", "recipe_paper"] and len(set(names)) == len(names)
    changes = [(yaml.safe_dump(r.overrides, sort_keys=True), tuple(r.without_callbacks)) for r in study.runs]
    assert len(set(changes)) == len(changes)


def test_the_seeds_study_repeats_the_shipped_recipe_at_three_seeds() -> None:
    study, _ = load_study("recipes/edge_student_seeds.yaml")
    assert [r.name for r in study.runs] == ["edge_student", "edge_student_seed1", "edge_student_seed2"]
    assert study.max_epochs == 24 and study.split == "test" and not study.navigate
    assert [r.overrides.get("seed_everything", 0) for r in study.runs] == [0, 1, 2]
    assert all(r.configs == ["edge_student.yaml"] for r in study.runs)


def test_the_leads_study_runs_the_shipped_budget_with_one_change_a_row() -> None:
    study, _ = load_study("recipes/leads.yaml")
    runs = study.runs
    names = ["lead_lr_2e-3", "lead_lr_2e-3_seed1", "lead_lr_2e-3_seed2"]
    names += ["lead_no_ssm", "lead_no_ssm_seed1", "lead_no_ssm_seed2", "lead_anchor_shift", "lead_head_stride_4"]
    names += ["lead_no_ssm_head_stride_4", "lead_no_ssm_head_stride_4_seed1", "lead_no_ssm_head_stride_4_seed2"]
    names += ["lead_head_stride_4_seed1", "lead_head_stride_4_seed2"]
    names += ["lead_copy_paste", "lead_copy_paste_seed1", "lead_copy_paste_seed2", "lead_dfl_seed1",
              "lead_dfl_seed2", "lead_dfl", "lead_dfl_narrow", "lead_dfl_task_aligned"]  # fmt: skip
    names += ["lead_dfl_narrow_32_epochs", "lead_dfl_narrow_32_epochs_seed1", "lead_dfl_narrow_32_epochs_seed2"]
    assert [r.name for r in runs] == names
    assert study.max_epochs == 24 and study.split == "test" and not study.navigate
    assert all(r.configs == ["edge_student.yaml"] for r in runs)
    assert [r.overrides.get("seed_everything", 0) for r in runs[:6]] == [0, 1, 2, 0, 1, 2]
    assert all(r.overrides["model.init_args.lr"] == 2.0e-3 for r in runs)
    stride_4 = [r for r in runs if r.name in ("lead_head_stride_4_seed1", "lead_head_stride_4_seed2")]
    assert [r.overrides.get("seed_everything", 0) for r in stride_4] == [1, 2]
    assert all(r.overrides["model.init_args.model_kwargs"] == {"head_stride": 4} for r in stride_4)
    copy_paste = [r.overrides["data.init_args.copy_paste"] for r in runs]
    assert copy_paste == [0.5 if r.name.startswith(("lead_copy_paste", "lead_dfl")) else 0.0 for r in runs]
    # Copy-paste is one change on the edge student's own row.
    by_name = {r.name: r for r in runs}
    edge_student = by_name["lead_no_ssm_head_stride_4"].overrides
    for seed, name in enumerate(["lead_copy_paste", "lead_copy_paste_seed1", "lead_copy_paste_seed2"]):
        seeds = {"seed_everything": seed, "data.init_args.seed": seed} if seed else {}
        seeded = {**edge_student, "data.init_args.copy_paste": 0.5, **seeds}
        assert by_name[name].overrides == seeded
    # DFL is one change on the shipped seed's row: the head's box-side bins.
    kwargs = {**edge_student["model.init_args.model_kwargs"], "head_box_bins": 16}
    for suffix in ("", "_seed1", "_seed2"):
        dfl = by_name[f"lead_dfl{suffix}"].overrides
        assert dfl == {**by_name[f"lead_copy_paste{suffix}"].overrides, "model.init_args.model_kwargs": kwargs}
    # The narrow row is one change on the shipped DFL row: stage 4's width.
    narrow = {**kwargs, "dims": [32, 64, 128, 192]}
    shipped_dfl = by_name["lead_dfl"].overrides
    assert by_name["lead_dfl_narrow"].overrides == {**shipped_dfl, "model.init_args.model_kwargs": narrow}
    longer = by_name["lead_dfl_narrow_32_epochs"]  # the narrow row for the most epochs the 90-min budget holds
    assert longer.overrides == by_name["lead_dfl_narrow"].overrides and longer.max_epochs == 32
    assert [r.name for r in runs if r.max_epochs is not None] == names[-3:]
    for seed in (1, 2):
        seeded = {"seed_everything": seed, "data.init_args.seed": seed}
        assert by_name[f"lead_dfl_narrow_32_epochs_seed{seed}"].overrides == {**longer.overrides, **seeded}
    aligned = {"model.init_args.assigner": "task_aligned", "model.init_args.box_loss": "ciou"}
    assert by_name["lead_dfl_task_aligned"].overrides == {**shipped_dfl, **aligned}


@pytest.mark.parametrize("name", ["study", "leads", "edge_student_seeds", "kd"])
def test_recipe_rows_on_the_edge_students_config_pin_its_copy_paste_share(name: str) -> None:
    """edge_student.yaml's copy-paste share and variant came after these studies ran: each row on it
    pins the share and the variant it trained with, so a re-run repeats its record."""
    study, _ = load_study(f"recipes/{name}.yaml")
    on_edge_config = [r for r in study.runs if "edge_student.yaml" in r.configs]
    assert on_edge_config and all("data.init_args.copy_paste" in r.overrides for r in on_edge_config)
    # and the variant: edge_student.yaml's has moved twice since (to the no-SSM stride-4 student, then DFL)
    assert all("model.init_args.model" in r.overrides for r in on_edge_config)


def test_the_kd_study_pairs_each_distilled_student_with_the_shipped_teacher_on_its_grid() -> None:
    study, _ = load_study("recipes/kd.yaml")
    runs = {r.name: r for r in study.runs}
    assert [r.name for r in study.runs[:2]] == ["teacher_converging", "teacher_edge_recipe"]
    teacher, teacher_stride_4 = runs["teacher_edge_recipe"], runs["teacher_head_stride_4"]
    assert teacher_stride_4.configs == teacher.configs
    assert teacher_stride_4.overrides == {**teacher.overrides, "model.init_args.model_kwargs": {"head_stride": 4}}
    assert study.split == "test" and not study.navigate
    assert teacher.overrides == {"model.init_args.lr": 2.0e-3} and teacher.max_epochs is None  # edge_student.yaml's
    students = [r for r in study.runs if not r.name.startswith("teacher")]
    distilled = [s for s in students if "model.init_args.teacher_checkpoint" in s.overrides]
    assert [s.name for s in students if s not in distilled] == [
        "paper_student_no_kd",
        "edge_student_stride4_no_kd_10_epochs",
    ]
    # Each distils from its grid's shipped teacher: teacher_edge_recipe's or teacher_head_stride_4's best.
    on_its_grid = {
        "edgenavmamba_student_nossm_stride4": TEACHER_STRIDE4_CKPT,
        "edgenavmamba_student_dfl_narrow": TEACHER_DFL_CKPT,  # the box-side term needs the teacher's bins
    }
    for student in distilled:
        shipped = on_its_grid.get(student.overrides.get("model.init_args.model"), TEACHER_CKPT)
        assert (ROOT / student.overrides["model.init_args.teacher_checkpoint"]).resolve() == shipped.resolve()
        assert student.overrides["model.init_args.lr"] == 2.0e-3
        assert student.configs == ["student.yaml", "recipes/converging.yaml"] and student.max_epochs in (None, 10)
    assert "edge_student_stride4_kd" in {s.name for s in distilled}  # the edge student, from the teacher on its grid
    late = [s for s in distilled if "model.init_args.kd_start_epoch" in s.overrides]
    assert [s.name for s in late] == [
        "edge_student_stride4_late_kl",
        "edge_student_stride4_late_kl_control",
        "edge_student_narrow_late_ld",
    ]
    assert late[0].max_epochs is None and late[0].overrides["model.init_args.kd_start_epoch"] == 20
    # The control never switches KD on (24 epochs), and is otherwise late_kl's seed 0.
    control = late[1].overrides
    assert control["model.init_args.kd_start_epoch"] == study.max_epochs
    assert {**control, "model.init_args.kd_start_epoch": 20} == late[0].overrides
    # LD: the box-side term alone, in the last 6 epochs, on lead_dfl_narrow's recipe (its control)
    ld = late[2].overrides
    assert ld["model.init_args.kd_start_epoch"] == 18 and late[2].max_epochs is None
    assert [ld[f"model.init_args.{term}"] for term in ("lambda_box", "lambda_kd", "lambda_feat")] == [1.0, 0.0, 0.0]
    assert ld["data.init_args.copy_paste"] == 0.5  # lead_dfl_narrow's, as edge_student.yaml's
    # The 10-epoch rows (KD within the student budget, and which term) share one budget with a no-KD row.
    short = [s for s in students if s.max_epochs == 10]
    assert {s.name for s in short} == {
        "edge_student_stride4_kd_10_epochs", "edge_student_stride4_kd_logits",
        "edge_student_stride4_kd_features", "edge_student_stride4_no_kd_10_epochs",
    }  # fmt: skip
    assert runs["edge_student_stride4_no_kd_10_epochs"].configs == ["edge_student.yaml"]
    no_kd = runs["paper_student_no_kd"]  # the paper's student at the edge recipe, from labels
    assert no_kd.configs == ["edge_student.yaml"] and no_kd.max_epochs is None
    assert no_kd.overrides == {"model.init_args.model": "edgenavmamba_student", "model.init_args.lr": 2.0e-3,
                               "data.init_args.copy_paste": 0.0}  # fmt: skip
    assert study.max_epochs == 24  # the edge student's budget (recipes/leads.yaml)


def test_a_row_names_the_val_score_its_checkpoint_was_chosen_on() -> None:
    state = {"monitor": "val/map50_95", "best_model_score": torch.tensor(0.861), "mode": "max"}
    checkpoint = {"callbacks": {"LearningRateMonitor": {}, "ModelCheckpoint{'monitor': 'val/map50_95'}": state}}
    assert selection_score(checkpoint) == {"monitor": "val/map50_95", "value": pytest.approx(0.861)}
    assert selection_score({"callbacks": {}}) is None


@pytest.mark.parametrize(
    ("study_file", "name", "expected"),
    [
        ("recipes/study.yaml", "recipe_paper", {"optimizer": "adam", "lr": 1e-4, "lr_schedule": "plateau"}),
        ("recipes/study.yaml", "recipe_no_ssm", {"model_kwargs": {"use_ssm": False}}),
        ("ablations/study.yaml", "student_hybrid_seed2", {"model": "edgenavmamba_student_hybrid"}),
        ("ablations/study.yaml", "student_d4", {"model_kwargs": {"d_state": 4, "scan_backend": "fused"}}),
        ("recipes/study.yaml", "recipe_paper", {"model": "edgenavmamba_student_hybrid"}),  # the variant it ran
        ("recipes/leads.yaml", "lead_lr_2e-3_seed1", {"model": "edgenavmamba_student_hybrid", "lr": 2e-3}),
        ("recipes/edge_student_seeds.yaml", "edge_student", {"model": "edgenavmamba_student_hybrid", "lr": 1e-3}),
        ("recipes/leads.yaml", "lead_anchor_shift", {"model_kwargs": {"head_anchor_shift": True}, "lr": 2e-3}),
        ("recipes/leads.yaml", "lead_head_stride_4", {"model_kwargs": {"head_stride": 4}, "lr": 2e-3}),
        ("recipes/leads.yaml", "lead_no_ssm_head_stride_4", {"model_kwargs": {"use_ssm": False, "head_stride": 4}}),
        (
            "recipes/leads.yaml",
            "lead_dfl_seed1",
            {"model_kwargs": {"use_ssm": False, "head_stride": 4, "head_box_bins": 16}, "lr": 2e-3},
        ),
        ("recipes/kd.yaml", "teacher_converging", {"model": "edgenavmamba_teacher", "lr": 1e-3}),
        ("recipes/kd.yaml", "teacher_edge_recipe", {"model": "edgenavmamba_teacher", "lr": 2e-3}),
        ("recipes/kd.yaml", "edge_student_kd_logits", {"model": "edgenavmamba_student_hybrid", "lambda_feat": 0.0}),
        ("recipes/kd.yaml", "paper_student_kd", {"model": "edgenavmamba_student", "lambda_feat": 0.25, "lr": 2e-3}),
        (
            "recipes/kd.yaml",
            "edge_student_stride4_kd_features",
            {"model": "edgenavmamba_student_nossm_stride4", "lambda_kd": 0.0},
        ),
        (
            "recipes/kd.yaml",
            "edge_student_stride4_late_kl_control",
            {"model": "edgenavmamba_student_nossm_stride4", "kd_start_epoch": 24, "lambda_feat": 0.0},
        ),
        (
            "recipes/kd.yaml",
            "edge_student_narrow_late_ld",
            {
                "model": "edgenavmamba_student_dfl_narrow",
                "lambda_box": 1.0,
                "box_temperature": 10.0,
                "kd_start_epoch": 18,
            },
        ),
        (
            "recipes/kd.yaml",
            "edge_student_stride4_no_kd_10_epochs",
            {"model": "edgenavmamba_student_nossm_stride4", "lr": 2e-3},
        ),
    ],
)
def test_shipped_study_rows_parse_into_the_config_they_name(study_file, name, expected, tmp_path, monkeypatch, capsys):
    from edgenavmamba.cli import main

    monkeypatch.chdir(tmp_path)
    study, _ = load_study(study_file)
    run = next(r for r in study.runs if r.name == name)
    with pytest.raises(SystemExit):
        main([*fit_arguments(study, run), "--print_config"])
    config = yaml.safe_load(capsys.readouterr().out)
    assert expected.items() <= config["model"]["init_args"].items()
    assert config["trainer"]["logger"][0]["init_args"]["name"] == name
    if study_file == "recipes/kd.yaml":  # the converging recipe, the edge student's, on any base config
        recipe = {"optimizer": "adamw", "weight_decay": 0.05, "lr_schedule": "cosine"}
        assert recipe.items() <= config["model"]["init_args"].items()
        callbacks = {c["class_path"].rsplit(".", 1)[-1]: c.get("init_args", {}) for c in config["trainer"]["callbacks"]}
        assert list(callbacks) == ["WarmupEMA", "ModelCheckpoint", "LearningRateMonitor", "Timer", "ExportCallback"]
        assert callbacks["ModelCheckpoint"]["dirpath"] == f"runs/{name}/checkpoints"
        assert callbacks["ExportCallback"]["dirpath"] == f"runs/{name}/export"
    if name.endswith("seed2"):
        assert config["seed_everything"] == 2 and config["data"]["init_args"]["seed"] == 2


def test_last_ckpt_is_written_every_epoch_even_when_val_does_not_improve(tmp_path: Path) -> None:
    """Lightning writes ``save_last`` only beside a new best; the configs' second ModelCheckpoint
    keeps ``last.ckpt`` at the latest epoch, so a resumed run never repeats epochs."""
    import lightning.pytorch as pl
    from lightning.pytorch.demos.boring_classes import BoringModel

    from edgenavmamba.strict_yaml import CONFIG_DIR

    class Worsening(BoringModel):
        def on_validation_epoch_end(self) -> None:
            self.log("val/map50_95", 1.0 - self.current_epoch)  # best at epoch 0 only

    for path in sorted(CONFIG_DIR.rglob("*.yaml")):
        callbacks = (yaml.safe_load(path.read_text()).get("trainer") or {}).get("callbacks") or []
        checkpoints = [c.get("init_args", {}) for c in callbacks if c["class_path"].endswith("ModelCheckpoint")]
        if checkpoints:
            assert [c.get("filename") for c in checkpoints] == ["best", "last"], path
            assert "monitor" not in checkpoints[1] and not any(c.get("save_last") for c in checkpoints), path
    config = yaml.safe_load((CONFIG_DIR / "edge_student.yaml").read_text())["trainer"]["callbacks"]
    checkpoint_args = [c["init_args"] for c in config if c["class_path"].endswith("ModelCheckpoint")]
    callbacks = [pl.callbacks.ModelCheckpoint(**{**a, "dirpath": tmp_path}) for a in checkpoint_args]
    trainer = pl.Trainer(max_epochs=3, callbacks=callbacks, limit_train_batches=2, limit_val_batches=1,
                         logger=False, enable_progress_bar=False, enable_model_summary=False)  # fmt: skip
    trainer.fit(Worsening())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["best.ckpt", "last.ckpt"]
    assert torch.load(tmp_path / "best.ckpt", weights_only=False)["epoch"] == 0
    assert torch.load(tmp_path / "last.ckpt", weights_only=False)["epoch"] == 2


def test_a_runs_epochs_and_seconds_are_read_from_its_last_checkpoint(tmp_path: Path) -> None:
    from edgenavmamba.ablate import training_record

    assert training_record(tmp_path) == {"epochs": 0, "train_seconds": None}
    (tmp_path / "checkpoints").mkdir()
    timer = {"time_elapsed": {"train": 30.0, "validate": 6.0, "test": 0.0}}
    for epoch in (4, 5):  # an epoch that did not beat best.ckpt still counts
        torch.save({"epoch": epoch, "callbacks": {"Timer": timer}}, tmp_path / "checkpoints/last.ckpt")
        assert training_record(tmp_path) == {"epochs": epoch + 1, "train_seconds": 36.0}


def test_side_by_side_timing_keeps_the_latency_of_runs_trained_elsewhere(tmp_path, monkeypatch) -> None:
    import onnx
    from onnx import TensorProto, helper

    from edgenavmamba.ablate import time_side_by_side
    from edgenavmamba.export import INPUT_NAME

    monkeypatch.chdir(tmp_path)  # runs/ here holds only the run trained on this machine
    spec = helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, [1, 3, 8, 8])
    out = helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3, 8, 8])
    graph = helper.make_graph([helper.make_node("Identity", [INPUT_NAME], ["y"])], "g", [spec], [out])
    (tmp_path / "runs" / "here" / "study").mkdir(parents=True)
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), "runs/here/study/tiny.onnx")
    rows = [
        {"name": "here", "variant": "tiny"},
        {"name": "elsewhere", "variant": "tiny", "latency_ms_p50": 12.5, "latency_ms_p90": 14.0,
         "latency_timing": "round-robin over 5 runs, 50 rounds"},
    ]  # fmt: skip
    time_side_by_side(SimpleNamespace(image_size=8, latency_repeats=3), rows)
    assert rows[0]["latency_ms_p50"] > 0 and rows[0]["latency_timing"] == "round-robin over 1 runs, 3 rounds"
    assert (rows[1]["latency_ms_p50"], rows[1]["latency_ms_p90"]) == (12.5, 14.0)
    assert rows[1]["latency_timing"] == "an earlier run: round-robin over 5 runs, 50 rounds"
