"""Preview grids: images of a YOLO folder with their boxes and class names drawn on."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from edgenavmamba.data.yolo import DatasetError, open_dataset, parse_labels, read_image

# Outline colours chosen to stand out against the red, blue and black boxes themselves (RGB).
PALETTE = [(255, 230, 0), (0, 255, 255), (255, 0, 255), (0, 255, 0), (255, 128, 0), (255, 255, 255)]


def draw_boxes(image: np.ndarray, rows: np.ndarray, names: list[str], scale: int = 1) -> np.ndarray:
    """Draw ``class cx cy w h`` rows (normalised) on an RGB image, upscaled by ``scale``."""
    import cv2

    height, width = image.shape[:2]
    canvas = cv2.resize(image, (width * scale, height * scale), interpolation=cv2.INTER_NEAREST)
    for class_id, cx, cy, w, h in rows:
        colour = PALETTE[int(class_id) % len(PALETTE)]
        x1, y1 = round((cx - w / 2) * width * scale), round((cy - h / 2) * height * scale)
        x2, y2 = round((cx + w / 2) * width * scale) - 1, round((cy + h / 2) * height * scale) - 1
        cv2.rectangle(canvas, (x1, y1), (x2, y2), colour, 1)
        label = names[int(class_id)]
        (tw, th), _ = cv2.getTextSize(label, cv2.FONT_HERSHEY_SIMPLEX, 0.4, 1)
        ty = y1 - 2 if y1 - th - 4 >= 0 else y1 + th + 2
        cv2.rectangle(canvas, (x1, ty - th - 2), (x1 + tw + 2, ty + 2), (0, 0, 0), -1)
        cv2.putText(canvas, label, (x1 + 1, ty), cv2.FONT_HERSHEY_SIMPLEX, 0.4, colour, 1, cv2.LINE_AA)
    return canvas


def preview_grid(
    root: str | Path,
    out: str | Path,
    split: str = "train",
    count: int = 16,
    min_boxes: int = 0,
    seed: int = 0,
    scale: int = 1,
    augment: bool = False,
    mosaic: float = 0.0,
    copy_paste: float = 0.0,
    image_size: int = 224,
) -> Path:
    """Save a grid of ``count`` images from ``split`` with at least ``min_boxes`` boxes each.

    With ``augment``, each tile is what training shows the model (at ``image_size``): the
    augmentations, and a share ``mosaic`` of mosaics and ``copy_paste`` of pasted small boxes.
    """
    import cv2
    import torch

    from edgenavmamba.data.datamodule import Augment, YoloDetectionDataset, check_probability, xyxy_to_yolo

    check_probability("--mosaic", mosaic)
    check_probability("--copy-paste", copy_paste)
    dataset = open_dataset(root)
    samples = dataset.splits.get(split, [])
    training = YoloDetectionDataset(
        samples, len(dataset.names), image_size, Augment() if augment else None, mosaic=mosaic, copy_paste=copy_paste
    )
    order = np.random.default_rng(seed).permutation(len(samples))
    tiles = []
    for i in order:
        sample = samples[i]
        rows = parse_labels(sample.label, len(dataset.names))[0] if sample.label else np.zeros((0, 5))
        if len(rows) < min_boxes:
            continue
        if augment or mosaic or copy_paste:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed * len(samples) + int(i))
                image, boxes, labels = training.training_view(int(i))
            rows = xyxy_to_yolo(boxes, labels)
        else:
            image = read_image(sample.image)
            if image is None:
                continue
        tile = draw_boxes(image, rows, dataset.names, scale)
        cv2.putText(tile, sample.image.stem, (3, tile.shape[0] - 4), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1)
        tiles.append(tile)
        if len(tiles) == count:
            break
    if not tiles:
        raise DatasetError(f"{root}: no readable images in the {split} split with at least {min_boxes} boxes")
    columns = math.ceil(math.sqrt(len(tiles)))
    rows_of_tiles = math.ceil(len(tiles) / columns)
    th, tw = tiles[0].shape[:2]
    grid = np.zeros((rows_of_tiles * (th + 2), columns * (tw + 2), 3), np.uint8)
    for k, tile in enumerate(tiles):
        r, c = divmod(k, columns)
        grid[r * (th + 2) : r * (th + 2) + th, c * (tw + 2) : c * (tw + 2) + tw] = cv2.resize(tile, (tw, th))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(grid, cv2.COLOR_RGB2BGR))
    return out
