"""Training: the losses, the modules, the CLI on the shipped configs, the export callback."""

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
import torch.nn.functional as F
import yaml

from edgenavmamba.cli import main
from edgenavmamba.data.datamodule import YoloDataModule
from edgenavmamba.data.generate import GenerateConfig, generate_dataset
from edgenavmamba.training import DetectorModule, DistillationModule, load_detector_checkpoint
from edgenavmamba.training.losses import DetectionLoss, assign_cells, cell_centres, feature_loss, kd_logit_loss
from edgenavmamba.training.module import CheckpointError

SIZE = 64


@pytest.fixture(scope="module")
def shapes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data") / "shapes"
    generate_dataset(out, GenerateConfig(num_images=16, image_size=SIZE, seed=11), workers=1, progress=False)
    return out


def save_checkpoint(module: DetectorModule, path: Path) -> Path:
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams)}, path)
    return path


@pytest.fixture(scope="module")
def teacher_ckpt(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    teacher = DetectorModule(model="edgenavmamba_tiny", model_kwargs={"dims": [16, 16, 32, 64]})
    return save_checkpoint(teacher, tmp_path_factory.mktemp("teacher") / "teacher.ckpt")


def batch_of(shapes: Path, count: int = 4):
    module = YoloDataModule(shapes, image_size=SIZE, batch_size=count, num_workers=0, augment=False)
    module.setup("fit")
    images, targets = next(iter(module.train_dataloader()))
    assert sum(len(t["boxes"]) for t in targets) > 0, "the fixture batch needs objects"
    return images, targets


# --------------------------------------------------------------------------------------------
# Losses
# --------------------------------------------------------------------------------------------
def test_tiny_model_overfits_a_tiny_batch_of_real_images(shapes: Path) -> None:
    torch.manual_seed(0)
    images, targets = batch_of(shapes)
    module = DetectorModule(model="edgenavmamba_tiny")
    optimizer = torch.optim.Adam(module.parameters(), lr=3e-3)
    losses = []
    for _ in range(80):
        loss = module.detection_loss(module.model(images), targets, images)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        losses.append(loss.item())
    assert np.mean(losses[-5:]) < 0.4 * np.mean(losses[:5]), losses[::10]


def test_a_stride_4_head_trains_on_its_own_grid(shapes: Path) -> None:
    torch.manual_seed(0)
    images, targets = batch_of(shapes)
    module = DetectorModule(model="edgenavmamba_tiny", model_kwargs={"head_stride": 4})
    predictions = module.model(images)
    side = images.shape[-1] // 4
    assert predictions.shape[1] == side * side  # a cell per stride-4 cell
    losses = module.detection_loss(predictions, targets, images)
    losses["loss"].backward()
    assert losses["box"] > 0 and all(p.grad is not None for p in module.model.head.fine_fuse.parameters())
    with pytest.raises(ValueError, match="no stride-8 or stride-4 grid"):
        DetectionLoss()(torch.zeros(1, 50, 8), [targets[0]], (64, 64))


def test_a_box_bins_head_adds_the_distribution_focal_loss_to_training_and_validation(shapes: Path) -> None:
    torch.manual_seed(0)
    images, targets = batch_of(shapes)
    module = DetectorModule(model="edgenavmamba_tiny", model_kwargs={"head_box_bins": 8}, dfl_weight=0.5)
    predictions, box_logits = module.predict_for_loss(module.model.forward_features(images), images)
    with_dfl = module.detection_loss(predictions, targets, images, box_logits)
    without = module.detection_loss(predictions, targets, images)
    assert with_dfl["dfl"] > 0 and "dfl" not in without
    torch.testing.assert_close(with_dfl["loss"], without["loss"] + 0.5 * with_dfl["dfl"])
    logged = {}
    module.log_dict = lambda values, **kwargs: logged.update(values)  # no trainer attached
    module.training_step((images, targets), 0).backward()
    assert "train/dfl" in logged and module.model.head.predict.weight.grad.abs().sum() > 0
    # A head without bins has no box logits, and no DFL term.
    plain = DetectorModule(model="edgenavmamba_tiny")
    assert plain.predict_for_loss(plain.model.forward_features(images), images)[1] is None


def test_every_box_gets_a_cell_and_cells_take_the_smallest_box() -> None:
    centres = cell_centres(torch.zeros(1, 64, 8), (64, 64))
    cell = torch.tensor([1 / 8, 1 / 8])
    big = torch.tensor([0.0, 0.0, 1.0, 1.0])
    tiny = torch.tensor([0.51, 0.51, 0.53, 0.53])  # smaller than a cell, between centres
    assigned = assign_cells(centres, torch.stack([big, tiny]), cell)
    assert (assigned == 1).sum() == 1 and (assigned == 0).sum() > 1
    nearest = ((centres - 0.52) ** 2).sum(1).argmin()
    assert assigned[nearest] == 1


def test_detection_loss_has_gradients_even_without_objects() -> None:
    predictions = torch.randn(2, 64, 8, requires_grad=True)
    empty = {"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.long)}
    losses = DetectionLoss()(predictions, [empty, empty], (64, 64))
    losses["loss"].backward()
    assert torch.isfinite(predictions.grad).all() and losses["box"] == 0


def test_kd_term_equals_the_hand_computed_value() -> None:
    student = torch.tensor([[[1.0, 0.0, -1.0], [0.5, 0.5, 0.0]]])
    teacher = torch.tensor([[[2.0, 0.0, 0.0], [0.0, 1.0, 0.0]]])
    weights = torch.tensor([[1.0, 0.5]])
    T = 2.0
    expected = 0.0
    for cell, w in enumerate([1.0, 0.5]):
        p = np.exp(teacher[0, cell].numpy() / T) / np.exp(teacher[0, cell].numpy() / T).sum()
        q = np.exp(student[0, cell].numpy() / T) / np.exp(student[0, cell].numpy() / T).sum()
        expected += w * (p * np.log(p / q)).sum()
    expected = T**2 * expected / 1.5
    assert kd_logit_loss(student, teacher, T, weights).item() == pytest.approx(expected, rel=1e-5)


def test_feature_term_equals_the_hand_computed_value() -> None:
    adapters = torch.nn.ModuleList([torch.nn.Conv2d(1, 2, 1, bias=False)])
    adapters[0].weight.data = torch.tensor([[[[2.0]]], [[[-1.0]]]])
    student = [torch.tensor([[[[1.0, 2.0]]]])]
    teacher = [torch.tensor([[[[1.0, 1.0]], [[0.0, 0.0]]]])]
    # adapted: [[2, 4], [-1, -2]]; squared errors: (1, 9, 1, 4) -> mean 3.75
    assert feature_loss(student, teacher, adapters).item() == pytest.approx(3.75)
    assert F.mse_loss(adapters[0](student[0]), teacher[0]).item() == pytest.approx(3.75)


# --------------------------------------------------------------------------------------------
# Distillation
# --------------------------------------------------------------------------------------------
def test_teacher_is_frozen_through_a_distillation_step(shapes: Path, teacher_ckpt: Path) -> None:
    module = DistillationModule(teacher_checkpoint=str(teacher_ckpt), model="edgenavmamba_tiny")
    before = {k: v.clone() for k, v in module.teacher.state_dict().items()}
    module.train()
    assert not module.teacher.training and module.model.training
    optimizer = torch.optim.Adam(module.trainable_parameters(), lr=1e-2)
    images, targets = batch_of(shapes)
    with pytest.warns(UserWarning):  # self.log outside a Trainer
        loss = module.training_step((images, targets), 0)
    optimizer.zero_grad()
    loss.backward()
    optimizer.step()
    after = module.teacher.state_dict()
    assert all(torch.equal(before[k], after[k]) for k in before)
    assert all(p.grad is None for p in module.teacher.parameters())
    assert not any(k.startswith("teacher.") for k in module.state_dict())


def test_kd_start_epoch_trains_from_labels_alone_without_running_the_teacher(shapes: Path, teacher_ckpt: Path) -> None:
    images, targets = batch_of(shapes)
    for start in (0, 1):  # outside a Trainer the epoch is 0: KD is on from epoch 0, off before epoch 1
        module = DistillationModule(
            teacher_checkpoint=str(teacher_ckpt), model="edgenavmamba_tiny", kd_start_epoch=start
        )
        teacher_calls: list[torch.Tensor] = []
        forward_features = module.teacher.forward_features
        module.teacher.forward_features = lambda x, f=forward_features, seen=teacher_calls: seen.append(x) or f(x)
        with pytest.warns(UserWarning):  # self.log outside a Trainer
            loss = module.training_step((images, targets), 0)
        detection = module.detection_loss(module.model(images), targets, images)["loss"]
        if start == 0:
            assert len(teacher_calls) == 1 and loss.item() > detection.item()  # both KD terms are added
        else:
            assert not teacher_calls and loss.item() == pytest.approx(detection.item(), rel=1e-6)


def test_the_box_term_distils_the_teachers_box_side_bins(shapes: Path, tmp_path: Path) -> None:
    bins = {"head_box_bins": 16}
    teacher = DetectorModule(model="edgenavmamba_tiny", model_kwargs=bins)
    path = save_checkpoint(teacher, tmp_path / "dfl_teacher.ckpt")
    images, targets = batch_of(shapes)

    def step_loss(lambda_box: float, like_teacher: bool) -> tuple[float, DistillationModule]:
        torch.manual_seed(0)  # the same adapters in every module
        module = DistillationModule(
            teacher_checkpoint=str(path), model="edgenavmamba_tiny", model_kwargs=bins, lambda_box=lambda_box
        )
        if like_teacher:  # in eval mode too, so normalisation uses the teacher's statistics
            module.model.load_state_dict(module.teacher.state_dict())
            module.eval()
        with pytest.warns(UserWarning):  # self.log outside a Trainer
            loss = module.training_step((images, targets), 0)
        loss.backward()
        return loss.item(), module

    # a student with the teacher's weights: the box term adds nothing (the same distributions)
    assert step_loss(1.0, True)[0] == pytest.approx(step_loss(0.0, True)[0], rel=1e-6)
    with_box, module = step_loss(1.0, False)
    assert with_box > step_loss(0.0, False)[0]
    box_channels = module.model.head.box_channels
    assert module.model.head.predict.weight.grad[:box_channels].abs().sum() > 0


def test_the_box_term_needs_a_teacher_with_the_students_bins(tmp_path: Path) -> None:
    path = save_checkpoint(DetectorModule(model="edgenavmamba_tiny"), tmp_path / "teacher.ckpt")
    with pytest.raises(CheckpointError, match="lambda_box distils box-side bins"):
        DistillationModule(
            teacher_checkpoint=str(path), model="edgenavmamba_tiny", model_kwargs={"head_box_bins": 16}, lambda_box=1.0
        )


def test_teacher_with_other_classes_is_refused(tmp_path: Path) -> None:
    other = DetectorModule(model="edgenavmamba_tiny", class_names=["cone", "ball", "box"])
    path = save_checkpoint(other, tmp_path / "other.ckpt")
    with pytest.raises(CheckpointError, match="teacher classes"):
        DistillationModule(teacher_checkpoint=str(path), model="edgenavmamba_tiny")


def test_a_teacher_on_another_grid_is_refused(tmp_path: Path) -> None:
    path = save_checkpoint(DetectorModule(model="edgenavmamba_tiny"), tmp_path / "teacher.ckpt")
    with pytest.raises(CheckpointError, match="stride-8 grid, the student's on the stride-4"):
        DistillationModule(teacher_checkpoint=str(path), model="edgenavmamba_tiny", model_kwargs={"head_stride": 4})


def test_bad_checkpoints_are_clear_errors(tmp_path: Path, teacher_ckpt: Path) -> None:
    with pytest.raises(CheckpointError, match="no such checkpoint"):
        load_detector_checkpoint(tmp_path / "missing.ckpt")
    (tmp_path / "corrupt.ckpt").write_bytes(b"\x00not a checkpoint")
    with pytest.raises(CheckpointError, match="not a readable Lightning checkpoint"):
        load_detector_checkpoint(tmp_path / "corrupt.ckpt")
    checkpoint = torch.load(teacher_ckpt, weights_only=False)
    checkpoint["hyper_parameters"]["model"] = "edgenavmamba_student"
    torch.save(checkpoint, tmp_path / "mismatched.ckpt")
    with pytest.raises(CheckpointError, match="weights do not fit edgenavmamba_student"):
        load_detector_checkpoint(tmp_path / "mismatched.ckpt")


# --------------------------------------------------------------------------------------------
# The CLI on the shipped configs
# --------------------------------------------------------------------------------------------
TINY_KWARGS = {"dims": [8, 16, 32, 64], "depths": [2, 1, 1, 1], "head_dim": 16, "head_depth": 1}


def tiny_args(shapes: Path, model_kwargs: dict | None = None) -> list[str]:
    """Overrides that make any config tiny: the tiny variant, or (given the config's
    ``model_kwargs``) the config's variant and knobs at tiny widths."""
    model = (
        ["--model.init_args.model", "edgenavmamba_tiny"]
        if model_kwargs is None
        else ["--model.init_args.model_kwargs", json.dumps({**model_kwargs, **TINY_KWARGS})]
    )
    return [
        *model,
        "--data.init_args.data", str(shapes),
        "--data.init_args.image_size", str(SIZE),
        "--data.init_args.batch_size", "4",
        "--data.init_args.num_workers", "0",
    ]  # fmt: skip


OVERLAYS = sorted(p.name for p in (Path(__file__).parent.parent / "configs/ablations").glob("student_*.yaml"))


@pytest.mark.parametrize(
    "configs",
    [["configs/teacher.yaml"], ["configs/student.yaml"]]
    + [["configs/student.yaml", f"configs/ablations/{name}"] for name in OVERLAYS],
)
def test_fast_dev_run_of_every_config(configs, shapes: Path, teacher_ckpt: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # bare config names resolve to the shipped files from anywhere
    args = ["fit"] + [a for c in configs for a in ("--config", Path(c).name if len(configs) == 1 else c)]
    # Overlays that pick a variant or knobs keep them, at tiny widths.
    overlay = yaml.safe_load((Path(__file__).parent.parent / configs[-1]).read_text())["model"]
    init_args = overlay.get("init_args", {})
    keeps_model = len(configs) > 1 and ("model" in init_args or "model_kwargs" in init_args)
    model_kwargs = init_args.get("model_kwargs", {}) if keeps_model else None
    args += [*tiny_args(shapes, model_kwargs), "--trainer.fast_dev_run", "true"]
    # Configs that train from ground truth alone (a DetectorModule) take no teacher.
    module = overlay.get("class_path", "")
    if not configs[-1].endswith("teacher.yaml") and not module.endswith("DetectorModule"):
        args += ["--model.init_args.teacher_checkpoint", str(teacher_ckpt)]
    assert main(args) == 0


def test_cli_errors_are_one_line(shapes: Path, teacher_ckpt: Path, tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    base = ["fit", "--config", "student.yaml", *tiny_args(shapes), "--trainer.fast_dev_run", "true"]
    assert main([*base, "--model.init_args.teacher_checkpoint", "runs/other/best.ckpt"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no such checkpoint" in err and "configs/teacher.yaml" in err
    box_term = ["--model.init_args.teacher_checkpoint", str(teacher_ckpt), "--model.init_args.lambda_box", "1.0"]
    assert main([*base, *box_term]) == 2  # neither head has box-side bins to distil
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "set lambda_box: 0" in err
    assert main(["fit", "--config", "studnet.yaml"]) == 2
    assert "not found; pass a YAML path or one of" in capsys.readouterr().err
    assert main(["fit", "--config", "teacher.yaml", *tiny_args(shapes), "--model.init_args.lamda", "2"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Option 'lamda' is not accepted" in err


@pytest.mark.parametrize(
    ("model_kwargs", "shipped_teacher"),
    [(None, "edgenavmamba_teacher.ckpt"), ({"use_ssm": False, "head_stride": 4}, "edgenavmamba_teacher_dfl.ckpt")],
)
def test_a_fresh_clone_distils_from_the_shipped_teacher_on_the_students_grid(
    model_kwargs: dict | None, shipped_teacher: str, shapes: Path, tmp_path: Path, monkeypatch, caplog
) -> None:
    monkeypatch.chdir(tmp_path)  # no runs/teacher here
    args = ["fit", "--config", "student.yaml", *tiny_args(shapes, model_kwargs), "--trainer.fast_dev_run", "true"]
    with caplog.at_level("WARNING", logger="edgenavmamba.training.module"):
        assert main(args) == 0
    assert f"distilling from the shipped teacher {shipped_teacher}" in caplog.text


def test_a_missing_dataset_error_gives_the_command_that_makes_it(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["fit", "--config", "edge_student.yaml", "--trainer.fast_dev_run", "true"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "edgenav dataset generate --out data/shapes" in err


def test_export_callback_writes_files_that_load_and_agree(shapes: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["fit", "--config", "teacher.yaml", *tiny_args(shapes)]
    args += ["--trainer.max_epochs", "1", "--trainer.limit_train_batches", "2", "--trainer.limit_val_batches", "1"]
    assert main(args) == 0
    export = tmp_path / "runs/teacher/export"
    card = json.loads((export / "edgenavmamba_tiny.onnx.json").read_text())
    assert card["classes"] == ["red", "blue", "black"] and card["input"]["shape"] == [1, 3, SIZE, SIZE]
    assert {"variant", "params", "macs_no_scan", "normalization", "val_metrics", "git_commit"} <= set(card)
    module = load_detector_checkpoint(tmp_path / "runs/teacher/checkpoints/best.ckpt")
    image = torch.randn(1, 3, SIZE, SIZE)
    with torch.no_grad():
        expected = module.model(image).numpy()
    session = ort.InferenceSession(str(export / "edgenavmamba_tiny.onnx"), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(session.run(None, {"images": image.numpy()})[0], expected, atol=1e-4)
    if (export / "edgenavmamba_tiny.pt2").exists():
        program = torch.export.load(export / "edgenavmamba_tiny.pt2")
        np.testing.assert_allclose(program.module()(image).detach().numpy(), expected, atol=1e-5)


@pytest.mark.slow
def test_ddp_with_two_cpu_processes_and_gloo(shapes: Path, tmp_path: Path) -> None:
    """The same config under Lightning's DDP (how users scale out to GPU clusters)."""
    import shutil
    import subprocess

    command = [shutil.which("edgenav"), "fit", "--config", "teacher.yaml", *tiny_args(shapes)]
    command += ["--trainer.strategy", "ddp", "--trainer.devices", "2", "--trainer.accelerator", "cpu"]
    command += ["--trainer.max_epochs", "1", "--trainer.limit_train_batches", "2", "--trainer.limit_val_batches", "2"]
    result = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "distributed_backend=gloo" in result.stderr + result.stdout
    assert (tmp_path / "runs/teacher/checkpoints/best.ckpt").exists()
    assert (tmp_path / "runs/teacher/export/edgenavmamba_tiny.onnx").exists()


@pytest.mark.slow
def test_sigkill_mid_epoch_then_resume_ends_like_an_uninterrupted_run(shapes: Path, tmp_path: Path) -> None:
    """The edge recipe (EMA, per-step cosine, augmentation), killed mid-epoch and resumed from
    ``last.ckpt``: the same val loss as an uninterrupted run (EpochSeededSampler)."""
    import csv
    import shutil
    import signal
    import subprocess
    import time

    def command(*extra: str) -> list[str]:
        args = [shutil.which("edgenav"), "fit", "--config", "edge_student.yaml", *tiny_args(shapes)]
        args[args.index("--data.init_args.batch_size") + 1] = "2"
        return [*args, "--trainer.max_epochs", "4", "--trainer.limit_val_batches", "2", *extra]

    def final_val_loss(run: Path) -> tuple[float, int]:
        """The last run's last val/loss and epoch."""
        logs = sorted((run / "runs/edge_student").glob("version_*/metrics.csv"), key=lambda p: int(p.parent.name[8:]))
        rows = [r for r in csv.DictReader(logs[-1].open()) if r.get("val/loss")]
        return float(rows[-1]["val/loss"]), int(rows[-1]["epoch"])

    clean, killed = tmp_path / "clean", tmp_path / "killed"
    clean.mkdir(), killed.mkdir()
    subprocess.run(command(), cwd=clean, check=True, capture_output=True, timeout=600)

    process = subprocess.Popen(command(), cwd=killed, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    last = killed / "runs/edge_student/checkpoints/last.ckpt"
    deadline = time.time() + 300
    while not last.exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.02)
    time.sleep(0.3)  # into the next epoch
    assert process.poll() is None, "the run ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    saved = last.read_bytes()
    assert saved, "last.ckpt must be a complete file"
    resumed = subprocess.run(command("--ckpt_path", str(last)), cwd=killed, capture_output=True, text=True, timeout=600)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    (a, epoch_a), (b, epoch_b) = final_val_loss(clean), final_val_loss(killed)
    assert epoch_a == epoch_b == 3
    assert abs(a - b) <= 1e-6 * abs(a), (a, b)  # the same data stream: the same run
