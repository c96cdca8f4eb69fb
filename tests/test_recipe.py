"""The converging recipe: box-aware augmentation, the held-out test split, the EMA, the schedule and
the task-aligned assigner."""

import itertools
import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
import yaml
from torchvision.ops import box_iou

import edgenavmamba.data.datamodule as datamodule
import edgenavmamba.data.yolo as yolo
from edgenavmamba.cli import main
from edgenavmamba.data.datamodule import Augment, Mosaic, SmallBoxCopyPaste, YoloDataModule
from edgenavmamba.data.generate import GenerateConfig, generate_dataset
from edgenavmamba.data.yolo import DatasetError, open_dataset
from edgenavmamba.models import create_detector
from edgenavmamba.models.edgenavmamba import BOX_BIN_PX
from edgenavmamba.training.callbacks import WarmupEMA, ramped_ema
from edgenavmamba.training.losses import (
    DetectionLoss,
    cell_centres,
    distribution_focal_loss,
    side_distances,
    task_aligned_assign,
)
from edgenavmamba.training.module import warmup_cosine

SIZE = 64
CONFIGS = Path(__file__).parent.parent / "configs"
TINY = ["--model.init_args.model", "edgenavmamba_tiny"]


@pytest.fixture(scope="module")
def shapes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("data") / "shapes"
    config = GenerateConfig(num_images=16, image_size=SIZE, seed=11, val_fraction=0.25, test_fraction=0.25)
    generate_dataset(out, config, workers=1, progress=False)
    return out


def data_args(shapes: Path) -> list[str]:
    return [
        "--data.init_args.data", str(shapes),
        "--data.init_args.image_size", str(SIZE),
        "--data.init_args.batch_size", "4",
        "--data.init_args.num_workers", "0",
    ]  # fmt: skip


# --------------------------------------------------------------------------------------------
# Augmentation
# --------------------------------------------------------------------------------------------
def painted(boxes_px: list[tuple[int, int, int, int]], size: int = 96) -> np.ndarray:
    image = np.full((size, size, 3), 40, np.uint8)
    for x1, y1, x2, y2 in boxes_px:
        image[y1:y2, x1:x2] = (230, 20, 20)
    return image


def red_extent(image: np.ndarray, box: np.ndarray) -> tuple[float, float]:
    """The share of the box's pixels that are red, and of the red pixels that lie in the box."""
    h, w = image.shape[:2]
    red = (image[..., 0] > 150) & (image[..., 1] < 90)
    x1, y1, x2, y2 = np.round(box * [w, h, w, h]).astype(int)
    inside = red[y1:y2, x1:x2]
    return float(inside.mean()), float(inside.sum() / max(red.sum(), 1))


@pytest.mark.parametrize("seed", range(8))
def test_flipped_and_scaled_boxes_cover_the_same_pixels(seed: int) -> None:
    torch.manual_seed(seed)
    augment = Augment(brightness=0.0, contrast=0.0, saturation=0.0)
    image = painted([(20, 30, 50, 60)])
    boxes = np.array([[20 / 96, 30 / 96, 50 / 96, 60 / 96]], np.float32)
    out, out_boxes, labels = augment(image, boxes, np.array([0]))
    assert out.shape == image.shape and out.dtype == np.uint8
    if len(out_boxes) == 0:  # moved out of the frame: its pixels went too
        assert red_extent(out, np.array([0, 0, 1, 1]))[0] < 0.01
        return
    assert labels.tolist() == [0]
    filled, captured = red_extent(out, out_boxes[0])
    assert filled > 0.9 and captured > 0.9, (filled, captured, out_boxes)


def test_a_flip_mirrors_boxes_and_pixels_alike() -> None:
    augment = Augment(flip=1.0, scale=(1.0, 1.0), translate=0.0, brightness=0.0, contrast=0.0, saturation=0.0)
    image = painted([(10, 20, 30, 40)])
    out, boxes, _ = augment(image, np.array([[10 / 96, 20 / 96, 30 / 96, 40 / 96]], np.float32), np.array([2]))
    np.testing.assert_array_equal(out, image[:, ::-1])
    np.testing.assert_allclose(boxes, [[66 / 96, 20 / 96, 86 / 96, 40 / 96]], atol=1e-6)


def test_photometric_jitter_never_changes_a_red_box_into_another_colour() -> None:
    torch.manual_seed(0)
    augment = Augment(flip=0.0, scale=(1.0, 1.0), translate=0.0)
    image = painted([(0, 0, 96, 96)])
    for _ in range(20):
        out, _, _ = augment(image, np.zeros((0, 4), np.float32), np.zeros(0, np.int64))
        r, g, b = out[48, 48].astype(int)
        assert r > g + 60 and r > b + 60


@pytest.mark.parametrize("seed", range(6))
def test_a_mosaic_keeps_every_box_on_its_pixels(seed: int) -> None:
    torch.manual_seed(seed)
    box = (20, 20, 76, 76)  # wide enough that the crop, from the grid's middle half, cuts into all four
    tiles = [(painted([box]), np.array([box], np.float32) / 96, np.array([k])) for k in range(4)]
    image, boxes, labels = Mosaic()(tiles)
    assert image.shape == (96, 96, 3) and labels.tolist() == [0, 1, 2, 3]
    for box in boxes:
        filled, _ = red_extent(image, box)
        assert filled > 0.9, (filled, box)
    # Every red pixel lies in a box: no object lost its label in the crop.
    red = (image[..., 0] > 150) & (image[..., 1] < 90)
    covered = np.zeros_like(red)
    for x1, y1, x2, y2 in np.round(boxes * 96).astype(int):
        covered[y1:y2, x1:x2] = True
    assert not (red & ~covered).any()


def test_mosaic_training_samples_repeat_with_the_seed(shapes: Path) -> None:
    module = YoloDataModule(shapes, image_size=SIZE, mosaic=1.0, num_workers=0)
    module.setup("fit")
    draws = []
    for _ in range(2):
        torch.manual_seed(3)
        draws.append([module.train_set[i] for i in range(4)])
    for (a, ta), (b, tb) in zip(*draws, strict=True):
        assert torch.equal(a, b) and torch.equal(ta["boxes"], tb["boxes"])
    with pytest.raises(DatasetError, match="mosaic is a probability"):
        YoloDataModule(shapes, mosaic=1.5)


@pytest.mark.parametrize("seed", range(6))
def test_copy_paste_adds_small_copies_on_their_pixels_and_clear_of_every_box(seed: int) -> None:
    torch.manual_seed(seed)
    sources = [(10, 10, 40, 50), (0, 60, 6, 90)]  # the second is cut by the frame: never copied
    image = painted(sources)
    boxes = np.array(sources, np.float32) / 96
    out, out_boxes, out_labels = SmallBoxCopyPaste(max_pastes=3)(image, boxes, np.array([1, 2]))
    assert np.array_equal(out_boxes[:2], boxes) and out_labels[:2].tolist() == [1, 2]
    pasted = out_boxes[2:] * 96
    assert len(pasted) >= 1 and out_labels[2:].tolist() == [1] * len(pasted)
    sides = np.maximum(pasted[:, 2] - pasted[:, 0], pasted[:, 3] - pasted[:, 1])
    assert ((sides >= 8 - 1) & (sides <= 24 + 1)).all(), sides
    overlaps = box_iou(torch.from_numpy(pasted), torch.from_numpy(out_boxes * 96))
    overlaps[range(len(pasted)), range(2, len(out_boxes))] = 0.0  # each paste with itself
    assert (overlaps == 0).all()
    for box in out_boxes[2:]:
        filled, _ = red_extent(out, box)
        assert filled > 0.85, (filled, box)
    red = (out[..., 0] > 150) & (out[..., 1] < 90)  # every red pixel lies in a box: no paste unlabelled
    covered = np.zeros_like(red)
    for x1, y1, x2, y2 in np.round(out_boxes * 96).astype(int):
        covered[max(y1 - 1, 0) : y2 + 1, max(x1 - 1, 0) : x2 + 1] = True
    assert not (red & ~covered).any()


def test_copy_paste_leaves_an_image_without_a_box_to_copy_as_it_was() -> None:
    image = painted([(0, 0, 30, 30)])  # touching the frame
    boxes = np.array([[0, 0, 30 / 96, 30 / 96]], np.float32)
    out, out_boxes, _ = SmallBoxCopyPaste()(image, boxes, np.array([0]))
    assert out is image and np.array_equal(out_boxes, boxes)
    empty = np.zeros((0, 4), np.float32)
    assert SmallBoxCopyPaste()(image, empty, np.zeros(0, np.int64))[1].shape == (0, 4)


def test_copy_paste_training_samples_repeat_with_the_seed(shapes: Path) -> None:
    module = YoloDataModule(shapes, image_size=SIZE, copy_paste=1.0, num_workers=0)
    module.setup("fit")
    plain = YoloDataModule(shapes, image_size=SIZE, num_workers=0)
    plain.setup("fit")
    draws = []
    for m in (module, module, plain):
        torch.manual_seed(3)
        draws.append([m.train_set[i] for i in range(len(m.train_set))])
    for (a, ta), (b, tb) in zip(draws[0], draws[1], strict=True):
        assert torch.equal(a, b) and torch.equal(ta["boxes"], tb["boxes"])
    assert sum(len(t["boxes"]) for _, t in draws[0]) > sum(len(t["boxes"]) for _, t in draws[2])
    with pytest.raises(DatasetError, match="copy_paste is a probability"):
        YoloDataModule(shapes, copy_paste=-0.1)


def epoch_batches(shapes: Path, epoch: int, num_workers: int) -> list:
    """The training loader's batches at ``epoch``, from a fresh data module (as a resumed run has)."""
    module = YoloDataModule(shapes, image_size=SIZE, batch_size=3, mosaic=0.5, num_workers=num_workers, seed=5)
    module.setup("fit")
    loader = module.train_dataloader()
    loader.sampler.set_epoch(epoch)  # what Lightning's fit loop calls at each epoch's start
    torch.manual_seed(epoch + 100)  # the main process's generator must not matter
    return list(loader)


def test_the_training_stream_depends_on_seed_and_epoch_alone(shapes: Path) -> None:
    first = epoch_batches(shapes, 1, num_workers=0)
    assert len(first) == 3  # 8 train images in batches of 3
    again, with_workers, other_epoch = (
        epoch_batches(shapes, 1, 0),
        epoch_batches(shapes, 1, 2),
        epoch_batches(shapes, 2, 0),
    )
    for batches in (again, with_workers):  # a resumed run, and one with other loader processes
        for (images_a, targets_a), (images_b, targets_b) in zip(first, batches, strict=True):
            assert torch.equal(images_a, images_b)
            for a, b in zip(targets_a, targets_b, strict=True):
                assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["labels"], b["labels"])
    assert not torch.equal(first[0][0], other_epoch[0][0])  # a new epoch: a new order and new draws
    keys = list(datamodule.EpochSeededSampler(8, seed=5))
    assert sorted(index for index, _ in keys) == list(range(8))


# --------------------------------------------------------------------------------------------
# The held-out test split
# --------------------------------------------------------------------------------------------
def test_generator_writes_a_test_split_and_keeps_val_as_it_was(shapes: Path, tmp_path: Path) -> None:
    dataset = open_dataset(shapes)
    assert {k: len(v) for k, v in dataset.splits.items()} == {"train": 8, "val": 4, "test": 4}
    assert "test: images/test" in (shapes / "data.yaml").read_text()
    without = tmp_path / "no_test"
    config = GenerateConfig(num_images=16, image_size=SIZE, seed=11, val_fraction=0.25, test_fraction=0.0)
    generate_dataset(without, config, workers=1, progress=False)
    assert sorted(p.name for p in (without / "images/val").iterdir()) == sorted(
        p.name for p in (shapes / "images/val").iterdir()
    )
    assert not (without / "images/test").exists()


def test_fit_never_reads_the_test_split(shapes: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    opened: list[str] = []
    for module, name in ((datamodule, "read_image"), (yolo, "read_image"), (datamodule, "parse_labels")):
        original = getattr(module, name)

        def spy(path, *args, _original=original, **kwargs):
            opened.append(str(path))
            return _original(path, *args, **kwargs)

        monkeypatch.setattr(module, name, spy)
    args = ["fit", "--config", "edge_student.yaml", *TINY, *data_args(shapes)]
    assert main([*args, "--trainer.max_epochs", "1", "--trainer.limit_train_batches", "2"]) == 0
    assert opened and not [p for p in opened if "/test/" in p]
    assert any("/val/" in p for p in opened)
    # edgenav test is what reads it.
    opened.clear()
    best = tmp_path / "runs/edge_student/checkpoints/best.ckpt"
    assert main(["test", "--config", "edge_student.yaml", *TINY, *data_args(shapes), "--ckpt_path", str(best)]) == 0
    assert opened and all("/test/" in p for p in opened)


def test_testing_a_folder_without_a_test_split_is_a_one_line_error(tmp_path: Path) -> None:
    root = tmp_path / "d"
    generate_dataset(root, GenerateConfig(num_images=6, image_size=SIZE, seed=2, test_fraction=0.0), progress=False)
    module = YoloDataModule(root, image_size=SIZE, num_workers=0)
    with pytest.raises(DatasetError, match="no test split; make one with edgenav dataset generate"):
        module.setup("test")


# --------------------------------------------------------------------------------------------
# EMA, schedule, optimizer
# --------------------------------------------------------------------------------------------
def test_the_ema_weights_are_what_is_checkpointed_and_exported(shapes: Path, tmp_path: Path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    config = yaml.safe_load((CONFIGS / "edge_student.yaml").read_text())
    ema = next(c for c in config["trainer"]["callbacks"] if c["class_path"].endswith("WarmupEMA"))
    ema["init_args"]["warmup_steps"] = 1  # a few steps already leave the average apart from the weights
    (tmp_path / "edge_student.yaml").write_text(yaml.safe_dump(config))
    args = ["fit", "--config", "edge_student.yaml", *TINY, *data_args(shapes), "--trainer.max_epochs", "1"]
    assert main(args) == 0
    checkpoint = torch.load(tmp_path / "runs/edge_student/checkpoints/best.ckpt", map_location="cpu")
    ema, raw = checkpoint["state_dict"], checkpoint["current_model_state"]
    weight = "model.head.predict.weight"
    assert not torch.equal(ema[weight], raw[weight])
    export = tmp_path / "runs/edge_student/export/edgenavmamba_tiny.onnx"
    image = torch.randn(1, 3, SIZE, SIZE)
    session = ort.InferenceSession(str(export), providers=["CPUExecutionProvider"])
    exported = session.run(None, {"images": image.numpy()})[0]
    outputs = {}
    for name, state in (("ema", ema), ("raw", raw)):
        model = create_detector("edgenavmamba_tiny", num_classes=3).eval()
        model.load_state_dict({k[6:]: v for k, v in state.items() if k.startswith("model.")})
        with torch.no_grad():
            outputs[name] = model(image).numpy()
    np.testing.assert_allclose(exported, outputs["ema"], atol=1e-4)
    assert np.abs(exported - outputs["raw"]).max() > 1e-3
    card = json.loads(export.with_name(export.name + ".json").read_text())
    assert card["training_config"].endswith("config.yaml")


def test_the_ema_decay_ramps_up_from_a_plain_copy() -> None:
    averaged, current = torch.zeros(3), torch.ones(3)
    first = ramped_ema(averaged, current, torch.tensor(1), decay=0.998, warmup_steps=300)
    late = ramped_ema(averaged, current, torch.tensor(100_000), decay=0.998, warmup_steps=300)
    assert float(first[0]) > 0.99 and float(late[0]) == pytest.approx(0.002, abs=1e-6)
    with pytest.raises(ValueError, match="decay must be in"):
        WarmupEMA(decay=1.0)


def test_warmup_then_cosine_reaches_the_floor() -> None:
    factors = [warmup_cosine(step, 10, 100, 0.05) for step in range(101)]
    assert factors[0] < 0.1 and factors[9] == pytest.approx(10 / 11)
    assert max(factors) == pytest.approx(1.0, abs=1e-3) and factors[-1] == pytest.approx(0.05)
    assert all(a >= b for a, b in itertools.pairwise(factors[10:]))


def test_weight_decay_spares_norms_biases_and_the_s6_parameters() -> None:
    from edgenavmamba.training import DetectorModule

    # The plateau schedule needs no trainer.
    module = DetectorModule(model="edgenavmamba_tiny", optimizer="adamw", weight_decay=0.05, lr_schedule="plateau")
    optimizer = module.configure_optimizers()["optimizer"]
    assert isinstance(optimizer, torch.optim.AdamW)
    names = {id(p): n for n, p in module.named_parameters()}
    groups = {g["weight_decay"]: {names[id(p)] for p in g["params"]} for g in optimizer.param_groups}
    spared, decayed = groups[0.0], groups[0.05]
    assert not spared & decayed and len(spared | decayed) == len(names)
    for suffix in ("A_log", ".D", "head.predict.bias", "patch_embed.1.weight"):  # S6, bias, the stem's norm
        assert any(n.endswith(suffix) for n in spared) and not any(n.endswith(suffix) for n in decayed), suffix
    assert any(n.endswith("head.predict.weight") for n in decayed) and any("x_proj" in n for n in decayed)


# --------------------------------------------------------------------------------------------
# Task-aligned assignment
# --------------------------------------------------------------------------------------------
def test_task_aligned_assignment_picks_the_best_aligned_cells_inside_each_box() -> None:
    predictions = torch.zeros(1, 64, 5 + 3)
    centres = cell_centres(predictions, (64, 64))
    boxes = torch.tensor([[0.0, 0.0, 0.5, 0.5], [0.6, 0.6, 0.64, 0.64]])  # the second is smaller than a cell
    labels = torch.tensor([1, 2])
    pred_boxes = boxes[0].expand(64, 4).clone()
    scores = torch.full((64, 3), 0.5)
    assigned, quality = task_aligned_assign(pred_boxes, scores, centres, boxes, labels, topk=4)
    inside = (centres[:, 0] < 0.5) & (centres[:, 1] < 0.5)
    assert (assigned == 0).sum() == 4 and inside[assigned == 0].all()
    assert (assigned == 1).sum() == 1  # the tiny box still gets its nearest cell
    assert quality[assigned == 0].max() == pytest.approx(1.0)
    assert (quality[assigned < 0] == 0).all()


@pytest.mark.parametrize("assigner", ["centre", "task_aligned"])
@pytest.mark.parametrize("box_loss", ["giou", "ciou"])
@pytest.mark.parametrize("box_bins", [None, 16])  # one distance per side, or the DFL head
def test_every_assigner_and_box_loss_trains(assigner: str, box_loss: str, box_bins: int | None) -> None:
    torch.manual_seed(0)
    model = create_detector("edgenavmamba_tiny", num_classes=3, **({"head_box_bins": box_bins} if box_bins else {}))
    criterion = DetectionLoss(assigner=assigner, box_loss=box_loss)
    images = torch.randn(2, 3, SIZE, SIZE)
    targets = [
        {"boxes": torch.tensor([[0.1, 0.1, 0.5, 0.6]]), "labels": torch.tensor([0])},
        {"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.long)},
    ]
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(15):
        predictions, box_logits = model.forward_head(model.forward_features(images), (SIZE, SIZE), True)
        terms = criterion(predictions, targets, (SIZE, SIZE), box_logits)
        assert ("dfl" in terms) == (box_bins is not None)
        optimizer.zero_grad()
        terms["loss"].backward()
        optimizer.step()
        losses.append(float(terms["loss"]))
    assert all(np.isfinite(losses)) and losses[-1] < losses[0]


def test_the_distribution_focal_loss_is_least_at_the_two_bins_around_its_target() -> None:
    target = torch.tensor([[2.25, 0.0, 5.0, 3.5]])
    best = torch.full((1, 4, 8), -30.0)  # the target's two bins, in the proportion it sits between them
    for side, (bin_, near) in enumerate([(2, 0.75), (0, 1.0), (5, 1.0), (3, 0.5)]):
        best[0, side, bin_] = np.log(near)
        best[0, side, bin_ + 1] = np.log(max(1 - near, 1e-13))
    expected = -(0.75 * np.log(0.75) + 0.25 * np.log(0.25) + np.log(0.5)) / 4  # its entropy
    assert float(distribution_focal_loss(best, target)) == pytest.approx(expected, abs=1e-4)
    for _ in range(5):  # any other distribution costs more
        assert float(distribution_focal_loss(torch.randn(1, 4, 8), target)) > expected
    # Past the last bin the target is clamped to it: no index outside the distribution.
    assert torch.isfinite(distribution_focal_loss(torch.zeros(1, 4, 8), torch.full((1, 4), 40.0))).all()


def test_side_distances_are_pixels_from_the_cell_centre() -> None:
    centres = torch.tensor([[0.5, 0.25]])
    boxes = torch.tensor([[0.25, 0.0, 1.0, 0.5]])
    distances = side_distances(centres, boxes, (64, 128))  # height 64, width 128
    torch.testing.assert_close(distances, torch.tensor([[32.0, 16.0, 64.0, 16.0]]))


def test_a_head_with_box_bins_trains_its_distributions_and_keeps_the_output_layout() -> None:
    torch.manual_seed(0)
    model = create_detector("edgenavmamba_tiny", num_classes=3, head_box_bins=16, head_stride=4)
    images = torch.randn(2, 3, SIZE, SIZE)
    features = model.forward_features(images)
    predictions, box_logits = model.forward_head(features, (SIZE, SIZE), with_box_logits=True)
    cells = (SIZE // 4) ** 2
    assert predictions.shape == (2, cells, 4 + 1 + 3) and box_logits.shape == (2, cells, 4, 16)
    torch.testing.assert_close(model(images), predictions)
    # Each side is the softmax's expectation over the bins, from the cell centre.
    expected = (box_logits.softmax(-1) * torch.arange(16.0) * BOX_BIN_PX).sum(-1) / SIZE  # (batch, cells, 4)
    centres = cell_centres(predictions[0], (SIZE, SIZE), stride=4)
    drawn = torch.cat([centres - predictions[..., :2], predictions[..., 2:4] - centres], dim=-1)
    torch.testing.assert_close(drawn, expected, atol=1e-5, rtol=1e-4)
    assert create_detector("edgenavmamba_tiny").forward_head(features, (SIZE, SIZE), True)[1] is None
    targets = [
        {"boxes": torch.tensor([[0.1, 0.1, 0.5, 0.6]]), "labels": torch.tensor([0])},
        {"boxes": torch.zeros(0, 4), "labels": torch.zeros(0, dtype=torch.long)},
    ]
    criterion = DetectionLoss()
    optimizer = torch.optim.Adam(model.parameters(), lr=3e-3)
    dfl = []
    for _ in range(15):
        predictions, box_logits = model.forward_head(model.forward_features(images), (SIZE, SIZE), True)
        losses = criterion(predictions, targets, (SIZE, SIZE), box_logits)
        optimizer.zero_grad()
        losses["loss"].backward()
        optimizer.step()
        dfl.append(float(losses["dfl"]))
    assert all(np.isfinite(dfl)) and dfl[-1] < dfl[0]
    with pytest.raises(ValueError, match="box_bins must be"):
        create_detector("edgenavmamba_tiny", head_box_bins=1)
    with pytest.raises(ValueError, match="do not combine"):
        create_detector("edgenavmamba_tiny", head_box_bins=16, head_anchor_shift=True)


def test_unknown_assigner_or_box_loss_is_an_error() -> None:
    with pytest.raises(ValueError, match="unknown assigner"):
        DetectionLoss(assigner="simota")
    with pytest.raises(ValueError, match="unknown box loss"):
        DetectionLoss(box_loss="diou")
