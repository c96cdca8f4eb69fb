"""mAP of a checkpoint or an exported ONNX detector on any YOLO-format folder."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from torchmetrics.detection import MeanAveragePrecision

from edgenavmamba.data.datamodule import YoloDetectionDataset
from edgenavmamba.data.yolo import DatasetError, check_dataset, open_dataset
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.export import INPUT_NAME, onnx_session
from edgenavmamba.models.postprocess import NMS_IOU, decode_detections

EVAL_CONF_THRESHOLD = 0.001


class WeightsError(EdgeNavError):
    """Weights that cannot be used as given."""


def onnx_predictor(path: Path, image_size: int | None) -> tuple[Callable[[torch.Tensor], torch.Tensor], int]:
    """A function from an image batch to predictions, run by onnxruntime one image at a time, and
    the input side (``image_size``, or the graph's own when None)."""
    try:
        session = onnx_session(path)
    except Exception as error:  # onnxruntime raises its own types for unreadable graphs
        raise WeightsError(f"{path}: onnxruntime cannot load it ({type(error).__name__}); export again") from error
    inputs = session.get_inputs()
    shape = list(inputs[0].shape) if inputs else []
    if image_size is None and len(shape) == 4 and isinstance(shape[-1], int):
        image_size = shape[-1]
    if len(inputs) != 1 or inputs[0].name != INPUT_NAME or shape[1:] != [3, image_size, image_size]:
        raise WeightsError(
            f"{path}: expected one input {INPUT_NAME!r} of shape [1, 3, {image_size}, {image_size}], "
            f"got {[(i.name, i.shape) for i in inputs]}; export at --image-size {image_size} or evaluate at "
            f"--image-size {shape[-1] if shape else '?'}"
        )

    def predict(images: torch.Tensor) -> torch.Tensor:
        outputs = [session.run(None, {INPUT_NAME: image[None].numpy()})[0] for image in images]
        return torch.from_numpy(np.concatenate(outputs))

    return predict, image_size


def load_predictor(weights: Path, image_size: int | None) -> tuple[Callable, list[str] | None, int]:
    """``(predict, class names or None, input side)`` for a checkpoint or an ONNX file."""
    if not weights.is_file():
        raise WeightsError(f"{weights}: no such file; pass a .ckpt from edgenav fit or an exported .onnx")
    if weights.suffix == ".onnx":
        card = weights.with_name(weights.name + ".json")
        names = json.loads(card.read_text())["classes"] if card.exists() else None
        predict, image_size = onnx_predictor(weights, image_size)
        return predict, names, image_size
    from edgenavmamba.training.module import load_detector_checkpoint

    module = load_detector_checkpoint(weights)

    def predict(images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return module.model(images)

    return predict, module.class_names, image_size or 224


def evaluate(weights: str | Path, data: str | Path, image_size: int | None = None, batch_size: int = 16) -> dict:
    """``{"map50", "map50_95", "per_class": {name: {"ap50_95": ...}}, "images"}`` on the val split."""
    predict, weight_names, image_size = load_predictor(Path(weights), image_size)
    dataset = open_dataset(data, names=weight_names)
    report = check_dataset(dataset)
    problems = [p for p in report.problems if "train split" not in p.message]
    if problems:
        raise DatasetError(f"{data}: {len(problems)} problem(s), first: {problems[0]} (see edgenav dataset check)")
    if weight_names is not None and list(weight_names) != list(dataset.names):
        raise WeightsError(f"{weights}: trained on classes {weight_names}, the data has {dataset.names}")
    samples = dataset.splits["val"]
    val = YoloDetectionDataset(samples, num_classes=len(dataset.names), image_size=image_size)
    metric = MeanAveragePrecision(box_format="xyxy", class_metrics=True, backend="faster_coco_eval")
    metric50 = MeanAveragePrecision(
        box_format="xyxy", iou_thresholds=[0.5], class_metrics=True, backend="faster_coco_eval"
    )
    for start in range(0, len(val), batch_size):
        items = [val[i] for i in range(start, min(start + batch_size, len(val)))]
        images = torch.stack([image for image, _ in items])
        detections = decode_detections(predict(images), EVAL_CONF_THRESHOLD, NMS_IOU)
        targets = [target for _, target in items]
        metric.update(detections, targets)
        metric50.update(detections, targets)
    result, result50 = metric.compute(), metric50.compute()
    classes = result["classes"].reshape(-1).tolist()
    per_class = {
        dataset.names[int(c)]: {"ap50": float(ap50), "ap50_95": float(ap)}
        for c, ap, ap50 in zip(
            classes,
            result["map_per_class"].reshape(-1).tolist(),
            result50["map_per_class"].reshape(-1).tolist(),
            strict=True,
        )
    }
    return {
        "weights": str(weights),
        "data": str(data),
        "images": len(val),
        "map50": float(result["map_50"]),
        "map50_95": float(result["map"]),
        "per_class": per_class,
    }
