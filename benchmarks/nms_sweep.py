"""mAP of detectors at several NMS IoU thresholds: is the decoding's 0.45 (the paper's) the one val picks?

    python benchmarks/nms_sweep.py --data data/shapes \\
        --weights edgenavmamba/weights/edgenavmamba_student_dfl.onnx ... \\
        --out benchmarks/results/nms_sweep.json

Each detector runs once per split; its predictions are decoded at each threshold (confidence
0.001, as for mAP) and scored with torchmetrics. The threshold is chosen on val (the best
mAP@0.5, then mAP@0.5:0.95); test is reported beside it, never used to choose.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch
from torchmetrics.detection import MeanAveragePrecision

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.evaluate import EVAL_CONF_THRESHOLD, open_split, predict_batches
from edgenavmamba.measure import git_commit, repo_relative, write_results
from edgenavmamba.models.postprocess import NMS_IOU, decode_detections
from edgenavmamba.weights import DEFAULT_DETECTOR

THRESHOLDS = (0.35, 0.45, 0.55, 0.65, 0.75)


def predictions_on(weights: Path, data: str, split: str, batch_size: int = 32) -> tuple[torch.Tensor, list[dict]]:
    """The detector's raw outputs on every image of ``split``, and the targets."""
    predict, _, images = open_split(weights, data, None, split)
    outputs, targets = [], []
    for predictions, batch_targets in predict_batches(weights, predict, images, batch_size, f"{weights.name} {split}"):
        outputs.append(predictions)
        targets.extend(batch_targets)
    return torch.cat(outputs), targets


def score(outputs: torch.Tensor, targets: list[dict], nms_iou: float) -> dict[str, float]:
    """mAP@0.5 and mAP@0.5:0.95 of ``outputs`` decoded at ``nms_iou``."""
    detections = decode_detections(outputs, EVAL_CONF_THRESHOLD, nms_iou)
    coco = MeanAveragePrecision(box_format="xyxy", backend="faster_coco_eval")
    at_50 = MeanAveragePrecision(box_format="xyxy", iou_thresholds=[0.5], backend="faster_coco_eval")
    coco.update(detections, targets)
    at_50.update(detections, targets)
    return {"map50": round(float(at_50.compute()["map"]), 4), "map50_95": round(float(coco.compute()["map"]), 4)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=Path, nargs="+", default=[DEFAULT_DETECTOR], help=".onnx or .ckpt files")
    parser.add_argument("--data", required=True)
    parser.add_argument("--thresholds", type=float, nargs="+", default=list(THRESHOLDS))
    parser.add_argument("--out", type=Path, default=Path("runs/nms_sweep.json"))
    args = parser.parse_args()
    commit = git_commit()
    rows = []
    try:
        for weights in args.weights:
            row = {"weights": repo_relative(str(weights))}
            for split in ("val", "test"):
                outputs, targets = predictions_on(weights, args.data, split)
                row[split] = {f"{t:.2f}": score(outputs, targets, t) for t in args.thresholds}
            row["chosen_on_val"] = max(row["val"], key=lambda t: (row["val"][t]["map50"], row["val"][t]["map50_95"]))
            rows.append(row)
            chosen = row["chosen_on_val"]
            print(f"{weights.name}: val picks NMS IoU {chosen}; test there {row['test'][chosen]}, "
                  f"at {NMS_IOU:.2f} {row['test'][f'{NMS_IOU:.2f}']}")  # fmt: skip
    except EdgeNavError as error:
        print(f"nms_sweep: error: {error}", file=sys.stderr)
        return 2
    payload = {"benchmark": "nms_sweep", "data": args.data, "conf_threshold": EVAL_CONF_THRESHOLD,
               "deployed_nms_iou": NMS_IOU, "thresholds": args.thresholds, "rows": rows}  # fmt: skip
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
