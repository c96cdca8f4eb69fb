"""A LightningDataModule over any YOLO-format folder: the generated set or a user's own photos.

Images are resized to ``image_size`` (default 224) and normalised with ImageNet's mean and std
(:data:`IMAGENET_MEAN`, :data:`IMAGENET_STD`); exports carry the same values in their model card.
Training augmentations never change an object's class: horizontal flips, scale (0.5-1.5) and
translate, brightness, contrast and saturation, but no hue shift (red must stay red), and optionally
a mosaic of four images or shrunken copies of an image's own boxes pasted into it. A box cut by the
image edge after a translate or a mosaic crop keeps its visible part, as the labels do.

Before training, every file is checked (:func:`edgenavmamba.data.yolo.check_dataset`). Problems stop
the run with a message naming the first ones, unless ``skip_invalid=True``: then bad files are
left out and their number is reported.
"""

from __future__ import annotations

import logging
from pathlib import Path

import lightning.pytorch as pl
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from edgenavmamba.data.yolo import (
    OPTIONAL_SPLITS,
    SPLITS,
    DatasetError,
    Sample,
    check_dataset,
    open_dataset,
    parse_labels,
    read_image,
)
from edgenavmamba.edge.preprocess import IMAGENET_MEAN, IMAGENET_STD

log = logging.getLogger(__name__)
MAKE_TEST_SPLIT = "make one with edgenav dataset generate (--test-fraction) or add images/test and labels/test"


def to_model_input(
    image: np.ndarray, mean: tuple[float, ...] = IMAGENET_MEAN, std: tuple[float, ...] = IMAGENET_STD
) -> torch.Tensor:
    """An RGB uint8 image (already at the model's size) -> normalised ``(3, H, W)`` float tensor."""
    scaled = (image.astype(np.float32) - np.asarray(mean, np.float32) * 255) / (np.asarray(std, np.float32) * 255)
    return torch.from_numpy(scaled.transpose(2, 0, 1).copy())


def yolo_to_xyxy(rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``class cx cy w h`` rows -> normalised ``x1 y1 x2 y2`` boxes and int class ids."""
    cx, cy, w, h = rows[:, 1], rows[:, 2], rows[:, 3], rows[:, 4]
    boxes = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1).astype(np.float32)
    boxes = boxes.clip(0.0, 1.0)  # labels may overshoot the frame by rounding (yolo.EDGE_TOLERANCE)
    return boxes.reshape(-1, 4), rows[:, 0].astype(np.int64)


def xyxy_to_yolo(boxes: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Normalised ``x1 y1 x2 y2`` boxes and class ids -> ``class cx cy w h`` rows (:func:`yolo_to_xyxy`'s inverse)."""
    boxes = boxes.reshape(-1, 4)
    return np.concatenate([labels[:, None], (boxes[:, :2] + boxes[:, 2:]) / 2, boxes[:, 2:] - boxes[:, :2]], 1)


def check_probability(option: str, value: float) -> None:
    """A share of training images (``mosaic``, ``copy_paste``) must lie in [0, 1]; ``option`` names it."""
    if not 0.0 <= value <= 1.0:
        raise DatasetError(f"{option} is a probability in [0, 1], got {value}")


class Augment:
    """Box-aware, class-preserving training augmentations (``torchvision.transforms.v2``).

    Horizontal flip, scale and translate (one affine warp; the uncovered border is mid-grey),
    brightness, contrast and saturation, but no hue shift: red must stay red. Boxes travel as
    ``tv_tensors.BoundingBoxes``, are clamped to the frame (a box cut by the edge keeps its visible
    part, as the labels do) and dropped when a side falls under ``min_side_px``. The random draws
    come from torch's global generator, which :class:`YoloDetectionDataset` seeds per sample.
    """

    def __init__(
        self,
        flip: float = 0.5,
        scale: tuple[float, float] = (0.5, 1.5),
        translate: float = 0.1,
        brightness: float = 0.25,
        contrast: float = 0.25,
        saturation: float = 0.3,
        min_side_px: float = 2.0,
    ) -> None:
        from torchvision.transforms import v2

        steps = [
            v2.RandomHorizontalFlip(flip),
            v2.RandomAffine(degrees=0.0, translate=(translate, translate), scale=scale, fill=114),
            v2.ColorJitter(brightness=brightness, contrast=contrast, saturation=saturation),
            v2.ClampBoundingBoxes(),
            v2.SanitizeBoundingBoxes(min_size=min_side_px),
        ]
        self.transform = v2.Compose(steps)

    def __call__(self, image: np.ndarray, boxes: np.ndarray, labels: np.ndarray) -> tuple:
        """An RGB uint8 ``(H, W, 3)`` image, normalised xyxy boxes and labels, transformed together."""
        from torchvision import tv_tensors

        height, width = image.shape[:2]
        scale = np.array([width, height, width, height], np.float32)
        pixels = tv_tensors.Image(torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1))
        target = {
            "boxes": tv_tensors.BoundingBoxes(
                torch.from_numpy(boxes * scale), format="XYXY", canvas_size=(height, width)
            ),
            "labels": torch.from_numpy(labels),
        }
        pixels, target = self.transform(pixels, target)
        boxes_out = (target["boxes"].numpy().reshape(-1, 4) / scale).clip(0.0, 1.0)  # float rounding at the edge
        return pixels.permute(1, 2, 0).numpy(), boxes_out.astype(np.float32), target["labels"].numpy()


class Mosaic:
    """Four images in a 2x2 grid, cropped back to one image's size at a random offset (YOLOv4's
    mosaic, as Ultralytics trains with).

    The crop's corner is drawn from the grid's middle half, so every tile shows at least a quarter
    of its width and height. Boxes are cut to the crop (the visible part stays, as the labels do)
    and dropped when a side falls under ``min_side_px``. Objects keep their scale: the mosaic puts
    more boxes, and more boxes cut by a frame edge, in one training image.
    """

    def __init__(self, min_side_px: float = 2.0) -> None:
        self.min_side_px = min_side_px

    def __call__(self, tiles: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple:
        """Four ``(image, normalised xyxy boxes, labels)`` of one size -> one of the same size."""
        if len(tiles) != 4:
            raise ValueError(f"a mosaic takes 4 images, got {len(tiles)}")
        height, width = tiles[0][0].shape[:2]
        canvas = np.full((2 * height, 2 * width, 3), 114, np.uint8)
        boxes, labels = [], []
        for tile, (image, tile_boxes, tile_labels) in enumerate(tiles):
            row, col = divmod(tile, 2)
            canvas[row * height : (row + 1) * height, col * width : (col + 1) * width] = image
            boxes.append(tile_boxes * [width, height, width, height] + [col * width, row * height] * 2)
            labels.append(tile_labels)
        left = int(torch.randint(width // 4, 3 * width // 4 + 1, ()).item())
        top = int(torch.randint(height // 4, 3 * height // 4 + 1, ()).item())
        crop = canvas[top : top + height, left : left + width]
        boxes_px = (np.concatenate(boxes) - [left, top] * 2).clip(0, [width, height] * 2)
        keep = ((boxes_px[:, 2] - boxes_px[:, 0]) >= self.min_side_px) & (
            (boxes_px[:, 3] - boxes_px[:, 1]) >= self.min_side_px
        )
        boxes_out = (boxes_px[keep] / [width, height, width, height]).astype(np.float32).reshape(-1, 4)
        return np.ascontiguousarray(crop), boxes_out, np.concatenate(labels)[keep]


class SmallBoxCopyPaste:
    """Pastes shrunken copies of an image's own boxes at free spots in it: more small boxes to learn.

    Far boxes are the rarest in the generated data and the ones the edge student misses. Each paste
    takes a labelled box's pixels (its rectangle, as labelled), shrinks them so the longer side is
    drawn from ``side_px`` (boxes are only ever shrunk; a box cut by the frame is never copied, as
    a cut box inside the frame is no object's shape), and puts them where they overlap no box,
    labelled or pasted (``tries`` random spots, else the paste is left out). The copies come from
    the same image, so their lighting fits it. Draws come from torch's global generator.
    """

    def __init__(self, side_px: tuple[float, float] = (8.0, 24.0), max_pastes: int = 3, tries: int = 10) -> None:
        self.side_px, self.max_pastes, self.tries = side_px, max_pastes, tries

    def __call__(self, image: np.ndarray, boxes: np.ndarray, labels: np.ndarray) -> tuple:
        """An RGB uint8 ``(H, W, 3)`` image, normalised xyxy boxes and labels -> the same with pastes."""
        import cv2
        from torchvision.ops import box_iou

        height, width = image.shape[:2]
        scale = np.array([width, height, width, height], np.float32)
        boxes_px = boxes.reshape(-1, 4) * scale
        longer = np.maximum(boxes_px[:, 2] - boxes_px[:, 0], boxes_px[:, 3] - boxes_px[:, 1])
        inside = (boxes_px[:, :2] > 0.5).all(1) & (boxes_px[:, 2:] < scale[:2] - 0.5).all(1)
        sources = np.flatnonzero((longer > self.side_px[0]) & inside)
        if len(sources) == 0:
            return image, boxes, labels
        out, placed, new_labels = image.copy(), [torch.from_numpy(boxes_px)], [labels]
        for _ in range(int(torch.randint(1, self.max_pastes + 1, ()).item())):
            source = int(sources[int(torch.randint(len(sources), ()).item())])
            x1, y1, x2, y2 = boxes_px[source]
            left, top = int(np.floor(x1)), int(np.floor(y1))
            crop = image[top : int(np.ceil(y2)), left : int(np.ceil(x2))]
            low, high = self.side_px[0], min(self.side_px[1], float(longer[source]))
            factor = (low + torch.rand(()).item() * (high - low)) / max(crop.shape[:2])
            new_w, new_h = max(2, round(crop.shape[1] * factor)), max(2, round(crop.shape[0] * factor))
            fx, fy = new_w / crop.shape[1], new_h / crop.shape[0]
            for _ in range(self.tries):
                at_x = int(torch.randint(0, width - new_w + 1, ()).item())
                at_y = int(torch.randint(0, height - new_h + 1, ()).item())
                pasted = torch.tensor(
                    [[at_x + (x1 - left) * fx, at_y + (y1 - top) * fy, at_x + (x2 - left) * fx, at_y + (y2 - top) * fy]]
                )
                spot = torch.tensor([[at_x, at_y, at_x + new_w, at_y + new_h]], dtype=torch.float32)
                if (box_iou(spot, torch.cat(placed)) > 0).any():
                    continue
                out[at_y : at_y + new_h, at_x : at_x + new_w] = cv2.resize(
                    crop, (new_w, new_h), interpolation=cv2.INTER_AREA
                )
                placed.append(pasted.float())
                new_labels.append(labels[source : source + 1])
                break
        boxes_out = (torch.cat(placed).numpy() / scale).clip(0.0, 1.0).astype(np.float32)
        return out, boxes_out, np.concatenate(new_labels)


class EpochSeededSampler(Sampler[tuple[int, int]]):
    """Shuffles ``num_samples`` indices and gives each a seed for its augmentations, both drawn from
    ``(seed, epoch)`` alone.

    So a run resumed at epoch ``k`` sees the images, in the order and with the augmentations, that
    an uninterrupted run sees there, and the number of loader workers changes nothing. Lightning
    calls :meth:`set_epoch` at the start of each training epoch. Yields ``(index, sample_seed)``
    keys for :meth:`YoloDetectionDataset.__getitem__`.
    """

    def __init__(self, num_samples: int, seed: int = 0) -> None:
        self.num_samples, self.seed, self.epoch = num_samples, seed, 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self):
        state = np.random.SeedSequence([self.seed, self.epoch]).generate_state(1, np.uint64)[0]
        generator = torch.Generator().manual_seed(int(state))
        order = torch.randperm(self.num_samples, generator=generator).tolist()
        seeds = torch.randint(0, 2**62, (self.num_samples,), generator=generator).tolist()
        return iter(zip(order, seeds, strict=True))


class YoloDetectionDataset(Dataset):
    """Images as normalised ``(3, S, S)`` tensors; targets ``{"boxes": (n, 4) xyxy in [0, 1], "labels": (n,)}``.

    Indexed by an int, or by an ``(index, sample_seed)`` key from :class:`EpochSeededSampler`: the
    sample's mosaic and augmentation draws then come from that seed, whichever worker loads it.
    """

    def __init__(
        self,
        samples: list[Sample],
        num_classes: int,
        image_size: int = 224,
        augment: Augment | None = None,
        mean: tuple[float, float, float] = IMAGENET_MEAN,
        std: tuple[float, float, float] = IMAGENET_STD,
        mosaic: float = 0.0,
        copy_paste: float = 0.0,
    ) -> None:
        self.samples, self.num_classes, self.image_size = samples, num_classes, image_size
        self.augment, self.mean, self.std = augment, mean, std
        self.mosaic_probability, self.mosaic = mosaic, Mosaic()
        self.copy_paste_probability, self.copy_paste = copy_paste, SmallBoxCopyPaste()

    def __len__(self) -> int:
        return len(self.samples)

    def __getitem__(self, key: int | tuple[int, int]) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        if isinstance(key, tuple):
            index, sample_seed = key
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(sample_seed)
                return self.sample(index)
        return self.sample(key)

    def sample(self, index: int) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Sample ``index``, augmented (when the set augments) with torch's global generator."""
        image, boxes, labels = self.training_view(index)
        return to_model_input(image, self.mean, self.std), {
            "boxes": torch.from_numpy(boxes).reshape(-1, 4),
            "labels": torch.from_numpy(labels),
        }

    def training_view(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """What the model is shown for sample ``index``: the RGB image (mosaic, copy-paste and
        augmentations applied, as the set is configured), normalised xyxy boxes and labels."""
        if self.mosaic_probability > 0 and torch.rand(()).item() < self.mosaic_probability:
            others = torch.randint(len(self.samples), (3,)).tolist()
            image, boxes, labels = self.mosaic([self.load(i) for i in (index, *others)])
        else:
            image, boxes, labels = self.load(index)
        if self.copy_paste_probability > 0 and torch.rand(()).item() < self.copy_paste_probability:
            image, boxes, labels = self.copy_paste(image, boxes, labels)
        if self.augment is not None:
            image, boxes, labels = self.augment(image, boxes, labels)
        return image, boxes, labels

    def load(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sample ``index`` unaugmented: the RGB image at ``image_size``, normalised xyxy boxes, labels."""
        import cv2

        sample = self.samples[index]
        image = read_image(sample.image)
        if image is None:
            raise DatasetError(f"{sample.image}: corrupt or unreadable image (run: edgenav dataset check)")
        rows = np.zeros((0, 5), np.float32)
        if sample.label is not None:
            rows, problems = parse_labels(sample.label, self.num_classes)
            if problems:
                raise DatasetError(f"{problems[0]} (run: edgenav dataset check)")
        boxes, labels = yolo_to_xyxy(rows)
        image = cv2.resize(image, (self.image_size, self.image_size), interpolation=cv2.INTER_AREA)
        return image, boxes, labels


def collate_detections(batch: list) -> tuple[torch.Tensor, list[dict[str, torch.Tensor]]]:
    """Stack images; keep the per-image targets (their box counts differ) as a list."""
    images, targets = zip(*batch, strict=True)
    return torch.stack(images), list(targets)


class YoloDataModule(pl.LightningDataModule):
    """Train / val / test loaders over a YOLO folder.

    ``fit`` reads train and val only (val selects the checkpoint and the learning rate); the
    ``test`` split, when the folder has one, is read by ``edgenav test`` alone.

    Args:
        data: the dataset folder or its ``data.yaml``.
        image_size: square side the images are resized to.
        batch_size: images per batch.
        num_workers: loader processes.
        augment: class-preserving training augmentations.
        mosaic: the share of training images that are a mosaic of four (0 for none), with
            ``augment`` only.
        copy_paste: the share of training images given shrunken copies of their own boxes
            (:class:`SmallBoxCopyPaste`; 0 for none), with ``augment`` only.
        skip_invalid: leave out files with problems (and report how many) instead of stopping.
        seed: seeds the training order and augmentations (:class:`EpochSeededSampler`), so a
            resumed run repeats an uninterrupted one. Under DDP, Lightning's distributed sampler
            shuffles instead.
    """

    def __init__(
        self,
        data: str | Path,
        image_size: int = 224,
        batch_size: int = 32,
        num_workers: int = 2,
        augment: bool = True,
        mosaic: float = 0.0,
        copy_paste: float = 0.0,
        skip_invalid: bool = False,
        seed: int = 0,
    ) -> None:
        super().__init__()
        check_probability("data.init_args.mosaic", mosaic)
        check_probability("data.init_args.copy_paste", copy_paste)
        self.save_hyperparameters()
        self.mosaic, self.copy_paste = mosaic, copy_paste
        self.data, self.image_size, self.batch_size = Path(data), image_size, batch_size
        self.num_workers, self.augment, self.skip_invalid, self.seed = num_workers, augment, skip_invalid, seed
        self.names: list[str] = []
        self.skipped = 0
        self.train_set: YoloDetectionDataset | None = None
        self.val_set: YoloDetectionDataset | None = None
        self.test_set: YoloDetectionDataset | None = None

    def setup(self, stage: str | None = None) -> None:
        # fit / validate open train and val only: the test split is not even checked then.
        wanted = {"fit": ("train", "val"), "validate": ("val",), "test": ("test",)}.get(stage or "")
        if self.names and all(self._set(split) is not None for split in wanted or ()):
            return
        dataset = open_dataset(self.data)
        if wanted is not None:
            if "test" in wanted and "test" not in dataset.splits:
                raise DatasetError(f"{self.data}: no test split; {MAKE_TEST_SPLIT}")
            dataset.splits = {k: v for k, v in dataset.splits.items() if k in wanted}
            # Problems of the splits left out (an orphan label, an empty folder) are not this stage's.
            others = [f"/{kind}/{split}/" for split in SPLITS + OPTIONAL_SPLITS if split not in wanted
                      for kind in ("images", "labels")]  # fmt: skip
            dataset.problems = [p for p in dataset.problems if not any(o in f"{p.path}/" for o in others)]
        report = check_dataset(dataset)
        bad = {p.path for p in report.problems}
        if report.problems and not self.skip_invalid:
            first = "; ".join(str(p) for p in report.problems[:3])
            more = f" (and {len(report.problems) - 3} more)" if len(report.problems) > 3 else ""
            raise DatasetError(
                f"{self.data}: {len(report.problems)} problem(s): {first}{more}. "
                "Fix them (edgenav dataset check lists all) or set data.init_args.skip_invalid: true"
            )
        splits = {}
        self.skipped = 0
        for split, samples in dataset.splits.items():
            kept = [s for s in samples if s.image not in bad and s.label not in bad]
            self.skipped += len(samples) - len(kept)
            splits[split] = kept
        if self.skipped:
            log.warning("skipped %d image(s) with problems in %s (skip_invalid=True)", self.skipped, self.data)
        for split, samples in splits.items():
            if not samples:
                raise DatasetError(f"{self.data}: the {split} split has no usable images")
        self.names = dataset.names
        common = dict(num_classes=len(self.names), image_size=self.image_size)
        if "train" in splits:
            augment = Augment() if self.augment else None
            mosaic, copy_paste = (self.mosaic, self.copy_paste) if self.augment else (0.0, 0.0)
            self.train_set = YoloDetectionDataset(
                splits["train"], augment=augment, mosaic=mosaic, copy_paste=copy_paste, **common
            )
        if "val" in splits:
            self.val_set = YoloDetectionDataset(splits["val"], **common)
        if "test" in splits:
            self.test_set = YoloDetectionDataset(splits["test"], **common)

    def _set(self, split: str) -> YoloDetectionDataset | None:
        return {"train": self.train_set, "val": self.val_set, "test": self.test_set}[split]

    def _loader(self, dataset: Dataset, shuffle: bool) -> DataLoader:
        sampler = None
        # Lightning swaps a custom sampler for a wrapper under DDP that never calls its set_epoch.
        distributed = self.trainer is not None and self.trainer.world_size > 1
        if shuffle and not distributed:
            sampler, shuffle = EpochSeededSampler(len(dataset), self.seed), False
        return DataLoader(
            dataset,
            batch_size=self.batch_size,
            shuffle=shuffle,
            sampler=sampler,
            num_workers=self.num_workers,
            collate_fn=collate_detections,
            generator=torch.Generator().manual_seed(self.seed),
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        return self._loader(self.train_set, shuffle=True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.val_set, shuffle=False)

    def test_dataloader(self) -> DataLoader:
        if self.test_set is None:
            raise DatasetError(f"{self.data}: no test split; {MAKE_TEST_SPLIT}")
        return self._loader(self.test_set, shuffle=False)
