"""Run a detector over an image, an image folder or a video: annotated images and a JSON of boxes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from edgenavmamba.data.datamodule import to_model_input
from edgenavmamba.data.preview import PALETTE
from edgenavmamba.edge.sources import VIDEO_SUFFIXES, frames
from edgenavmamba.evaluate import load_predictor
from edgenavmamba.models.postprocess import CONF_THRESHOLD, NMS_IOU, decode_detections

__all__ = ["VIDEO_SUFFIXES", "draw", "frames", "predict"]  # frames: edgenavmamba.edge.sources


def draw(image: np.ndarray, boxes: np.ndarray, scores: np.ndarray, labels: np.ndarray, names: list[str]) -> np.ndarray:
    import cv2

    canvas = image.copy()
    for (x1, y1, x2, y2), score, label in zip(boxes.round().astype(int), scores, labels, strict=True):
        colour = PALETTE[int(label) % len(PALETTE)]
        cv2.rectangle(canvas, (x1, y1), (x2, y2), colour, 2)
        cv2.putText(
            canvas, f"{names[int(label)]} {score:.2f}", (x1, max(y1 - 4, 10)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, colour, 1
        )
    return canvas


def predict(
    weights: str | Path,
    source: str | Path,
    out: str | Path,
    image_size: int | None = None,
    conf_threshold: float = CONF_THRESHOLD,
    nms_iou: float = NMS_IOU,
    progress: bool = True,
) -> Path:
    """Write ``out/annotated/*.png`` and ``out/predictions.json`` (boxes in source pixels)."""
    import cv2
    from tqdm import tqdm

    predictor, names, image_size = load_predictor(Path(weights), image_size)
    names = names or [str(i) for i in range(100)]
    out = Path(out)
    (out / "annotated").mkdir(parents=True, exist_ok=True)
    records = []
    for name, image in tqdm(frames(source), desc="predicting", unit="img", disable=not progress):
        height, width = image.shape[:2]
        resized = cv2.resize(image, (image_size, image_size), interpolation=cv2.INTER_AREA)
        with torch.no_grad():
            detections = decode_detections(predictor(to_model_input(resized)[None]), conf_threshold, nms_iou)[0]
        boxes = detections["boxes"].numpy() * np.array([width, height, width, height], np.float32)
        scores, labels = detections["scores"].numpy(), detections["labels"].numpy()
        stem = Path(name).stem
        cv2.imwrite(
            str(out / "annotated" / f"{stem}.png"),
            cv2.cvtColor(draw(image, boxes, scores, labels, names), cv2.COLOR_RGB2BGR),
        )
        records.append(
            {
                "source": name,
                "width": width,
                "height": height,
                "detections": [
                    {"box_xyxy": [round(float(v), 2) for v in box], "score": round(float(s), 4), "class": names[int(c)]}
                    for box, s, c in zip(boxes, scores, labels, strict=True)
                ],
            }
        )
    path = out / "predictions.json"
    path.write_text(json.dumps({"weights": str(weights), "source": str(source), "frames": records}, indent=2) + "\n")
    return path
