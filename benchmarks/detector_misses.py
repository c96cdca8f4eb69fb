"""The ground-truth boxes a detector misses on one split, why they might be hard, and a picture.

    python benchmarks/detector_misses.py --data data/shapes --split test \\
        --out benchmarks/results/detector_misses.json --grid docs/detector_misses.png

A box is missed when no detection of its class overlaps it by IoU 0.5: at the mAP's confidence
floor (0.001; these misses cap AP@0.5) or at the deployed threshold (0.25; the robot's recall).
Each miss is tagged by what makes it hard: cut by the frame (a side on the image border),
overlapping another labelled box, or neither. The grid shows every miss at any confidence,
4x zoomed: the label in green, the best detection of its class in red.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import torch

from edgenavmamba.data.datamodule import YoloDetectionDataset
from edgenavmamba.data.yolo import open_dataset
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.evaluate import EVAL_CONF_THRESHOLD, SIDE_BINS, load_predictor, recall_hits, side_bin_name
from edgenavmamba.measure import atomic_output, git_commit, repo_relative, write_results
from edgenavmamba.models.postprocess import CONF_THRESHOLD, NMS_IOU, decode_detections
from edgenavmamba.weights import DEFAULT_DETECTOR

CAUSES = ("cut by the frame", "overlaps another box", "neither")
CROP = 48  # input pixels around a missed box in the grid


def cause_of(boxes: torch.Tensor, index: int) -> str:
    """What makes box ``index`` (normalised xyxy among ``boxes``) hard to draw."""
    box = boxes[index]
    if (box[:2] <= 1e-3).any() or (box[2:] >= 1 - 1e-3).any():
        return CAUSES[0]
    others = torch.cat([boxes[:index], boxes[index + 1 :]])
    width = (torch.minimum(others[:, 2], box[2]) - torch.maximum(others[:, 0], box[0])).clamp(min=0)
    height = (torch.minimum(others[:, 3], box[3]) - torch.maximum(others[:, 1], box[1])).clamp(min=0)
    return CAUSES[1] if (width * height > 0).any() else CAUSES[2]


def side_bin(side: float) -> str:
    return side_bin_name(*next((low, high) for low, high in SIDE_BINS if low <= side < high))


def find_misses(weights: Path, data: str, split: str) -> tuple[list[dict], int, list[str], int]:
    """Every box missed at the confidence floor or the deployed threshold, the box count, the
    class names and the input side."""
    from torchvision.ops import box_iou

    predict, names, size = load_predictor(weights, None)
    dataset = open_dataset(data, names=names)
    if split not in dataset.splits:
        raise EdgeNavError(f"{data}: no {split} split (it has {', '.join(dataset.splits)})")
    samples = dataset.splits[split]
    images = YoloDetectionDataset(samples, num_classes=len(dataset.names), image_size=size)
    misses, total = [], 0
    for number in range(len(images)):
        image, target = images[number]
        total += len(target["boxes"])
        predictions = predict(image[None])
        floor = decode_detections(predictions, EVAL_CONF_THRESHOLD, NMS_IOU)[0]
        found_floor = recall_hits(floor, target)
        found_deployed = recall_hits(decode_detections(predictions, CONF_THRESHOLD, NMS_IOU)[0], target)
        for index in torch.nonzero(~found_deployed | ~found_floor).flatten().tolist():
            box, label = target["boxes"][index], int(target["labels"][index])
            same = floor["labels"] == label
            overlap = box_iou(box[None], floor["boxes"][same])[0] if same.any() else torch.zeros(0)
            best = floor["boxes"][same][int(overlap.argmax())] if len(overlap) else None
            misses.append(
                {
                    "image": repo_relative(str(samples[number].image)),
                    "class": dataset.names[label],
                    "box_px": [round(float(v) * size, 1) for v in box],
                    "side_px": round(float(((box[2] - box[0]) * (box[3] - box[1])).sqrt()) * size, 1),
                    "cause": cause_of(target["boxes"], index),
                    "missed_at_any_confidence": not bool(found_floor[index]),
                    "best_iou": round(float(overlap.max()), 3) if len(overlap) else 0.0,
                    "best_box_px": None if best is None else [round(float(v) * size, 1) for v in best],
                }
            )
    return misses, total, list(dataset.names), size


def draw_grid(misses: list[dict], size: int, out: Path, columns: int = 6) -> Path:
    """Zoomed crops of the misses at any confidence: label green, best same-class detection red."""
    import cv2

    zoom, tiles = 4, []
    for miss in sorted((m for m in misses if m["missed_at_any_confidence"]), key=lambda m: m["side_px"]):
        image = cv2.resize(cv2.imread(miss["image"]), (size, size), interpolation=cv2.INTER_AREA)
        x1, y1, x2, y2 = miss["box_px"]
        left = int(np.clip((x1 + x2) / 2 - CROP / 2, 0, size - CROP))
        top = int(np.clip((y1 + y2) / 2 - CROP / 2, 0, size - CROP))
        tile = cv2.resize(image[top : top + CROP, left : left + CROP], None, fx=zoom, fy=zoom,
                          interpolation=cv2.INTER_NEAREST)  # fmt: skip
        for box, colour in ((miss["best_box_px"], (0, 0, 255)), (miss["box_px"], (0, 255, 0))):
            if box is not None:
                corner = (int((box[0] - left) * zoom), int((box[1] - top) * zoom))
                cv2.rectangle(tile, corner, (int((box[2] - left) * zoom), int((box[3] - top) * zoom)), colour, 1)
        caption = f"{miss['class']} {miss['side_px']:.0f}px IoU {miss['best_iou']:.2f}"
        cv2.rectangle(tile, (0, 0), (CROP * zoom, 26), (0, 0, 0), -1)
        cv2.putText(tile, caption, (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (255, 255, 255), 1)
        cv2.putText(tile, miss["cause"], (3, 23), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (200, 200, 200), 1)
        tiles.append(tile)
    if not tiles:
        raise EdgeNavError("no box is missed at any confidence: there is no grid to draw")
    blank = np.zeros_like(tiles[0])
    tiles += [blank] * (-len(tiles) % columns)
    grid = np.vstack([np.hstack(tiles[row : row + columns]) for row in range(0, len(tiles), columns)])
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_output(out) as tmp:
        if not cv2.imwrite(str(tmp), grid, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
            raise EdgeNavError(f"{out}: cannot write the grid there")
    return out


def summarise(misses: list[dict], total: int) -> dict:
    """Miss counts by cause and by side bin, at the confidence floor and at the deployed threshold."""
    summary = {"boxes": total}
    for name, keep in (("any_confidence", lambda m: m["missed_at_any_confidence"]), ("deployed", lambda m: True)):
        chosen = [m for m in misses if keep(m)]
        summary[name] = {
            "missed": len(chosen),
            "recall": round(1 - len(chosen) / total, 4) if total else None,
            "by_cause": {cause: Counter(m["cause"] for m in chosen)[cause] for cause in CAUSES},
            "by_side": dict(sorted(Counter(side_bin(m["side_px"]) for m in chosen).items())),
        }
    return summary


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, default=DEFAULT_DETECTOR)
    parser.add_argument("--data", required=True)
    parser.add_argument("--split", default="test")
    parser.add_argument("--out", type=Path, default=Path("runs/detector_misses.json"))
    parser.add_argument("--grid", type=Path, default=None, help="a PNG of the misses at any confidence")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    try:
        misses, total, _, size = find_misses(args.weights, args.data, args.split)
        if args.grid:
            print(f"wrote {draw_grid(misses, size, args.grid)}")
    except EdgeNavError as error:
        print(f"detector_misses: error: {error}", file=sys.stderr)
        return 2
    summary = summarise(misses, total)
    payload = {"benchmark": "detector_misses", "weights": repo_relative(str(args.weights)), "data": args.data,
               "split": args.split, **summary, "misses": misses}  # fmt: skip
    write_results(args.out, payload, commit=commit)
    for name in ("any_confidence", "deployed"):
        part = summary[name]
        print(f"{name}: {part['missed']} of {total} boxes missed; by cause {part['by_cause']}", end="")
        print(f"; by side {part['by_side']}")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
