"""The Shapes generator, the YOLO checker and the data module, with every bad-input case."""

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from edgenavmamba.cli import main
from edgenavmamba.data.datamodule import IMAGENET_MEAN, IMAGENET_STD, YoloDataModule
from edgenavmamba.data.generate import GenerateConfig, generate_dataset
from edgenavmamba.data.yolo import DatasetError, check_dataset, open_dataset

NAMES = ["red", "blue", "black"]


# --------------------------------------------------------------------------------------------
# Generator
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def generated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("gen") / "shapes"
    generate_dataset(out, GenerateConfig(num_images=10, image_size=96, seed=5), workers=1, progress=False)
    return out


def test_generated_set_is_a_valid_yolo_folder(generated: Path) -> None:
    report = check_dataset(open_dataset(generated))
    assert report.problems == []
    assert report.names == NAMES
    assert report.images == {"train": 8, "val": 1, "test": 1}
    summary = json.loads((generated / "generation.json").read_text())
    assert summary["config"]["seed"] == 5 and summary["images_per_s"] > 0


def test_same_seed_gives_identical_files_whatever_the_worker_count(generated: Path, tmp_path: Path) -> None:
    again = tmp_path / "again"
    generate_dataset(again, GenerateConfig(num_images=10, image_size=96, seed=5), workers=2, progress=False)
    files = sorted(p.relative_to(generated) for p in generated.rglob("*") if p.suffix in (".png", ".txt", ".yaml"))
    assert len(files) == 21
    for rel in files:
        assert (generated / rel).read_bytes() == (again / rel).read_bytes(), rel


def test_another_seed_gives_another_set(generated: Path, tmp_path: Path) -> None:
    other = tmp_path / "other"
    generate_dataset(other, GenerateConfig(num_images=10, image_size=96, seed=6), workers=1, progress=False)
    first = {p.read_bytes() for p in generated.rglob("*.png")}
    second = {p.read_bytes() for p in other.rglob("*.png")}
    assert len(first & second) < len(first)


def test_generate_refuses_to_replace_a_set(generated: Path, capsys: pytest.CaptureFixture[str]) -> None:
    before = sorted(p.name for p in generated.rglob("*"))
    assert main(["dataset", "generate", "--out", str(generated), "--num-images", "2", "--image-size", "64"]) == 2
    assert "pass --overwrite" in capsys.readouterr().err
    assert sorted(p.name for p in generated.rglob("*")) == before


def test_preview_draws_a_grid(generated: Path, tmp_path: Path) -> None:
    out = tmp_path / "grid.png"
    assert main(["dataset", "preview", str(generated), "--out", str(out), "--num", "4"]) == 0
    grid = cv2.imread(str(out))
    assert grid is not None and grid.shape[0] >= 2 * 96


def test_preview_shows_what_training_shows(generated: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    plain, pasted = tmp_path / "plain.png", tmp_path / "pasted.png"
    args = ["dataset", "preview", str(generated), "--num", "4", "--augment"]
    assert main([*args, "--out", str(plain)]) == 0
    assert main([*args, "--out", str(pasted), "--copy-paste", "1", "--mosaic", "1"]) == 0
    a, b = cv2.imread(str(plain)), cv2.imread(str(pasted))
    assert a.shape == b.shape and a.shape[0] >= 2 * 224  # tiles at the training size
    assert not np.array_equal(a, b)
    again = tmp_path / "again.png"
    assert main([*args, "--out", str(again)]) == 0 and np.array_equal(cv2.imread(str(again)), a)  # seeded
    assert main([*args, "--out", str(plain), "--copy-paste", "2"]) != 0
    assert "--copy-paste is a probability" in capsys.readouterr().err


# --------------------------------------------------------------------------------------------
# A hand-made YOLO folder and its problems
# --------------------------------------------------------------------------------------------
def make_folder(root: Path, train: int = 4, val: int = 2) -> Path:
    rng = np.random.default_rng(0)
    for split, count in (("train", train), ("val", val)):
        (root / "images" / split).mkdir(parents=True, exist_ok=True)
        (root / "labels" / split).mkdir(parents=True, exist_ok=True)
        for i in range(count):
            image = rng.integers(0, 255, (64, 80, 3), dtype=np.uint8)
            cv2.imwrite(str(root / "images" / split / f"{i}.png"), image)
            (root / "labels" / split / f"{i}.txt").write_text(f"{i % 3} 0.5 0.5 0.25 0.5\n1 0.2 0.3 0.1 0.1\n")
    (root / "data.yaml").write_text("path: .\ntrain: images/train\nval: images/val\nnames: [red, blue, black]\n")
    return root


BAD_CASES = {
    "corrupt image": (lambda r: (r / "images/train/0.png").write_bytes(b"not a png"), "0.png: corrupt or unreadable"),
    "wrong field count": (lambda r: (r / "labels/train/1.txt").write_text("0 0.5 0.5 0.2\n"), "1.txt:1: expected 5"),
    "non-number": (lambda r: (r / "labels/train/1.txt").write_text("0 0.5 0.5\n0 a 0.5 0.2 0.2\n"), "1.txt:2:"),
    "class out of range": (
        lambda r: (r / "labels/train/2.txt").write_text("3 0.5 0.5 0.2 0.2\n"),
        "2.txt:1: class id 3",
    ),
    "outside [0, 1]": (lambda r: (r / "labels/val/0.txt").write_text("0 0.95 0.5 0.2 0.2\n"), "0.txt:1: coordinates"),
    "zero-size box": (lambda r: (r / "labels/val/1.txt").write_text("1 0.5 0.5 0 0.2\n"), "1.txt:1: zero-size box"),
    "orphan label": (
        lambda r: (r / "labels/train/9.txt").write_text("0 0.5 0.5 0.2 0.2\n"),
        "9.txt: label file has no",
    ),
    "empty split": (lambda r: [p.unlink() for p in (r / "images/val").glob("*.png")], "the val split has no images"),
}


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_check_names_each_problem_with_file_and_line(tmp_path: Path, case: str, capsys) -> None:
    root = make_folder(tmp_path / "d")
    corrupt, expected = BAD_CASES[case]
    corrupt(root)
    assert main(["dataset", "check", str(root)]) == 1
    assert expected in capsys.readouterr().out


@pytest.mark.parametrize("case", list(BAD_CASES))
def test_training_refuses_bad_data_with_a_clear_message(tmp_path: Path, case: str) -> None:
    root = make_folder(tmp_path / "d")
    corrupt, expected = BAD_CASES[case]
    corrupt(root)
    with pytest.raises(DatasetError, match="skip_invalid") as error:
        YoloDataModule(root, image_size=64, num_workers=0).setup("fit")
    assert expected.split(":")[0] in str(error.value)


def test_skip_invalid_leaves_bad_files_out_and_counts_them(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "d")
    (root / "images/train/0.png").write_bytes(b"not a png")
    (root / "labels/train/1.txt").write_text("7 0.5 0.5 0.2 0.2\n")
    module = YoloDataModule(root, image_size=64, num_workers=0, skip_invalid=True)
    module.setup("fit")
    assert module.skipped == 2
    assert len(module.train_set) == 2


def test_image_without_label_file_is_background(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "d")
    (root / "labels/train/3.txt").unlink()
    (root / "labels/train/2.txt").write_text("")
    report = check_dataset(open_dataset(root))
    assert report.problems == [] and report.backgrounds["train"] == 2
    module = YoloDataModule(root, image_size=64, num_workers=0, augment=False)
    module.setup("fit")
    _, target = module.train_set[3]
    assert target["boxes"].shape == (0, 4)


def test_missing_dataset_and_missing_names_are_clear(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="no such file or folder"):
        open_dataset(tmp_path / "nowhere")
    root = make_folder(tmp_path / "d")
    (root / "data.yaml").write_text("train: images/train\n")
    with pytest.raises(DatasetError, match="needs 'names'"):
        open_dataset(root)


def test_cli_check_of_missing_folder_is_one_line(tmp_path: Path, capsys) -> None:
    assert main(["dataset", "check", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "nowhere" in err


# --------------------------------------------------------------------------------------------
# Data module
# --------------------------------------------------------------------------------------------
def test_batches_are_normalised_and_boxes_vary_in_number(generated: Path) -> None:
    module = YoloDataModule(generated, image_size=64, batch_size=4, num_workers=0, augment=False)
    module.setup("fit")
    images, targets = next(iter(module.train_dataloader()))
    assert images.shape == (4, 3, 64, 64) and len(targets) == 4
    for target in targets:
        boxes = target["boxes"]
        assert boxes.ndim == 2 and boxes.shape[1] == 4 and len(boxes) == len(target["labels"])
        assert ((boxes >= 0) & (boxes <= 1)).all() and (boxes[:, 2:] > boxes[:, :2]).all()
    raw = cv2.cvtColor(cv2.imread(str(module.train_set.samples[0].image)), cv2.COLOR_BGR2RGB)
    raw = cv2.resize(raw, (64, 64), interpolation=cv2.INTER_AREA).astype(np.float32) / 255
    expected = (raw - np.array(IMAGENET_MEAN, np.float32)) / np.array(IMAGENET_STD, np.float32)
    first, _ = module.train_set[0]
    torch.testing.assert_close(first, torch.from_numpy(expected.transpose(2, 0, 1)))


def test_augmentations_keep_classes_and_boxes_in_the_image(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "d", train=6)
    module = YoloDataModule(root, image_size=64, num_workers=0, augment=True)
    module.setup("fit")
    torch.manual_seed(0)
    for i in range(6):
        _, target = module.train_set[i]
        assert set(target["labels"].tolist()) <= {0, 1, 2}
        boxes = target["boxes"]
        assert ((boxes >= 0) & (boxes <= 1)).all()


def test_same_seed_gives_the_same_augmented_batches(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "d", train=6)

    def first_batch():
        torch.manual_seed(3)
        module = YoloDataModule(root, image_size=64, batch_size=3, num_workers=0, seed=1)
        module.setup("fit")
        return next(iter(module.train_dataloader()))

    (a, ta), (b, tb) = first_batch(), first_batch()
    torch.testing.assert_close(a, b)
    for x, y in zip(ta, tb, strict=True):
        torch.testing.assert_close(x["boxes"], y["boxes"])


def test_user_folder_without_generation_metadata_works(tmp_path: Path) -> None:
    root = make_folder(tmp_path / "photos")
    shutil.copy(root / "data.yaml", tmp_path / "elsewhere.yaml")
    module = YoloDataModule(root / "data.yaml", image_size=64, num_workers=0)
    module.setup("fit")
    assert module.names == NAMES and len(module.val_set) == 2
