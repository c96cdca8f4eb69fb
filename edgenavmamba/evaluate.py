"""mAP of a checkpoint or an exported ONNX detector on any YOLO-format folder."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import torch
from torchmetrics.detection import MeanAveragePrecision
from tqdm import tqdm

from edgenavmamba.data.datamodule import YoloDetectionDataset
from edgenavmamba.data.yolo import DatasetError, check_dataset, open_dataset
from edgenavmamba.edge.detector import check_output_layout
from edgenavmamba.edge.session import describe
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.export import INPUT_NAME, onnx_session
from edgenavmamba.models.postprocess import CONF_THRESHOLD, NMS_IOU, decode_detections

EVAL_CONF_THRESHOLD = 0.001
#: Box-side bins for recall, in input pixels (side = sqrt(w * h)): where small, far boxes are lost.
SIDE_BINS = ((0, 16), (16, 32), (32, 64), (64, 10_000))


class WeightsError(EdgeNavError):
    """Weights that cannot be used as given."""


def onnx_predictor(
    path: Path, image_size: int | None, num_classes: int | None = None
) -> tuple[Callable[[torch.Tensor], torch.Tensor], int]:
    """A function from an image batch to predictions, run by onnxruntime one image at a time, and
    the input side (``image_size``, or the graph's own when None).

    The graph's output must be the project's layout, for ``num_classes`` (default: as many as its
    width says) on the stride-8 grid; anything else is a one-line error naming the file.
    """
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
    outputs = session.get_outputs()
    out_shape = list(outputs[0].shape) if len(outputs) == 1 else []
    width = out_shape[-1] if len(out_shape) == 3 else None
    if num_classes is None:  # no card: the width's count here; evaluate checks it against the data
        num_classes = width - 5 if isinstance(width, int) and width > 5 else 1
    check_output_layout(path, out_shape, (image_size, image_size), num_classes, got=describe(outputs))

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
        predict, image_size = onnx_predictor(weights, image_size, len(names) if names else None)
        return predict, names, image_size
    from edgenavmamba.training.module import load_detector_checkpoint

    module = load_detector_checkpoint(weights)

    def predict(images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return module.model(images)

    return predict, module.class_names, image_size or 224


def recall_hits(detections: dict[str, torch.Tensor], target: dict[str, torch.Tensor], iou: float = 0.5) -> torch.Tensor:
    """Per ground-truth box: whether a detection of its class overlaps it by at least ``iou``."""
    from torchvision.ops import box_iou

    if len(target["boxes"]) == 0 or len(detections["boxes"]) == 0:
        return torch.zeros(len(target["boxes"]), dtype=torch.bool)
    overlap = box_iou(target["boxes"], detections["boxes"])
    same_class = target["labels"][:, None] == detections["labels"][None, :]
    return ((overlap >= iou) & same_class).any(1)


def side_bin_name(low: int, high: int) -> str:
    """A :data:`SIDE_BINS` bin's name: ``16-32px``, or ``>64px`` for the open-ended last one."""
    return f"{low}-{high}px" if high < 10_000 else f">{low}px"


def recall_by_side(hits: list[torch.Tensor], targets: list[dict], image_size: int) -> dict[str, dict]:
    """Recall and box count per :data:`SIDE_BINS` bin."""
    hit = torch.cat(hits) if hits else torch.zeros(0, dtype=torch.bool)
    boxes = torch.cat([t["boxes"] for t in targets]) if targets else torch.zeros(0, 4)
    side = ((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])).clamp(min=0).sqrt() * image_size
    out = {}
    for low, high in SIDE_BINS:
        inside = (side >= low) & (side < high)
        name = side_bin_name(low, high)
        count = int(inside.sum())
        out[name] = {"boxes": count, "recall": float(hit[inside].float().mean()) if count else None}
    return out


def pr_curves(result50: dict, names: list[str]) -> dict:
    """Per class, COCO's interpolated precision at 101 recall points at IoU 0.5, and the confidence
    at each point, from torchmetrics' ``extended_summary`` (all areas, 100 detections an image)."""
    precision, scores = result50["precision"][0, :, :, 0, -1], result50["scores"][0, :, :, 0, -1]
    curves = {}
    for column, label in enumerate(result50["classes"].reshape(-1).tolist()):
        if precision[:, column].min() < 0:  # -1: no box of this class in the split
            continue
        curves[names[int(label)]] = {
            "precision": [round(float(v), 4) for v in precision[:, column]],
            "scores": [round(float(v), 4) for v in scores[:, column]],
        }
    return {"iou": 0.5, "recall": [round(r / 100, 2) for r in range(101)], "per_class": curves}


def plot_pr_curves(result: dict, out: str | Path) -> Path:
    """Precision against recall per class at IoU 0.5, each with its AP and a dot where a
    deployment's confidence threshold (0.25) puts it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from edgenavmamba.measure import save_figure

    curves = result["pr_curve"]
    figure, axes = plt.subplots(figsize=(5.5, 4.5), dpi=120)
    for name, curve in curves["per_class"].items():
        ap50 = result["per_class"][name]["ap50"]
        color = name if matplotlib.colors.is_color_like(name) else None  # a class "red" is drawn red
        label = f"{name} (AP@0.5 {ap50:.3f})"
        line = axes.plot(curves["recall"], curve["precision"], color=color, label=label)[0]
        kept = [i for i, score in enumerate(curve["scores"]) if score >= CONF_THRESHOLD]
        if kept:
            axes.scatter([curves["recall"][kept[-1]]], [curve["precision"][kept[-1]]], color=line.get_color(), zorder=3)
    axes.set_xlabel("recall")
    axes.set_ylabel("precision")
    axes.set_xlim(0, 1.01)
    axes.set_ylim(0, 1.01)
    axes.grid(alpha=0.3)
    title = f"{Path(result['weights']).name}, {result['split']} split: mAP@0.5 {result['map50']:.3f}"
    axes.set_title(title, fontsize=9)
    axes.legend(title=f"IoU 0.5; dot: confidence {CONF_THRESHOLD}", fontsize=8, title_fontsize=8, loc="lower left")
    figure.tight_layout()
    return save_figure(figure, out)


def open_split(
    weights: str | Path, data: str | Path, image_size: int | None, split: str
) -> tuple[Callable[[torch.Tensor], torch.Tensor], list[str], YoloDetectionDataset]:
    """The detector's predict function, the data's class names and one split's images, after the
    checks that make a wrong pairing a one-line error: the folder is sound, has ``split``, and
    has the classes the weights were trained on."""
    predict, weight_names, image_size = load_predictor(Path(weights), image_size)
    dataset = open_dataset(data, names=weight_names)
    report = check_dataset(dataset)
    problems = [p for p in report.problems if "train split" not in p.message]
    if problems:
        raise DatasetError(f"{data}: {len(problems)} problem(s), first: {problems[0]} (see edgenav dataset check)")
    if weight_names is not None and list(weight_names) != list(dataset.names):
        raise WeightsError(f"{weights}: trained on classes {weight_names}, the data has {dataset.names}")
    if split not in dataset.splits:
        raise DatasetError(f"{data}: no {split} split (it has {', '.join(dataset.splits)})")
    images = YoloDetectionDataset(dataset.splits[split], num_classes=len(dataset.names), image_size=image_size)
    return predict, list(dataset.names), images


def predict_batches(
    weights: str | Path,
    predict: Callable[[torch.Tensor], torch.Tensor],
    images: YoloDetectionDataset,
    batch_size: int = 16,
    progress: str | None = None,
) -> Iterator[tuple[torch.Tensor, list[dict]]]:
    """The raw predictions and the targets of ``images``, a batch at a time (with a tqdm bar
    titled ``progress``, when given)."""
    starts = range(0, len(images), batch_size)
    for start in tqdm(starts, desc=progress, leave=False, disable=progress is None):
        items = [images[i] for i in range(start, min(start + batch_size, len(images)))]
        predictions = predict(torch.stack([image for image, _ in items]))
        if start == 0:  # a detector of other classes than the data's would fail deep in the metric
            size = (images.image_size, images.image_size)
            check_output_layout(weights, [1, *predictions.shape[1:]], size, images.num_classes)
        yield predictions, [target for _, target in items]


def evaluate(
    weights: str | Path,
    data: str | Path,
    image_size: int | None = None,
    batch_size: int = 16,
    split: str = "val",
    with_pr_curve: bool = False,
) -> dict:
    """mAP@0.5, mAP@0.5:0.95, per-class AP and recall by box side on one split of a YOLO folder
    (and, ``with_pr_curve``, each class's precision-recall curve at IoU 0.5: :func:`pr_curves`).

    Recall is counted at the decoding thresholds a deployment uses (confidence 0.25, NMS IoU 0.45):
    a box is found when a detection of its class overlaps it by IoU 0.5.
    """
    predict, names, images = open_split(weights, data, image_size, split)
    image_size = images.image_size
    metric = MeanAveragePrecision(box_format="xyxy", class_metrics=True, backend="faster_coco_eval")
    metric50 = MeanAveragePrecision(
        box_format="xyxy",
        iou_thresholds=[0.5],
        class_metrics=True,
        backend="faster_coco_eval",
        extended_summary=with_pr_curve,
    )
    hits: list[torch.Tensor] = []
    all_targets: list[dict] = []
    for predictions, targets in predict_batches(weights, predict, images, batch_size):
        detections = decode_detections(predictions, EVAL_CONF_THRESHOLD, NMS_IOU)
        metric.update(detections, targets)
        metric50.update(detections, targets)
        deployed = decode_detections(predictions, CONF_THRESHOLD, NMS_IOU)
        hits.extend(recall_hits(d, t) for d, t in zip(deployed, targets, strict=True))
        all_targets.extend(targets)
    result, result50 = metric.compute(), metric50.compute()
    classes = result["classes"].reshape(-1).tolist()
    per_class = {
        names[int(c)]: {"ap50": float(ap50), "ap50_95": float(ap)}
        for c, ap, ap50 in zip(
            classes,
            result["map_per_class"].reshape(-1).tolist(),
            result50["map_per_class"].reshape(-1).tolist(),
            strict=True,
        )
    }
    report = {
        "weights": str(weights),
        "data": str(data),
        "split": split,
        "images": len(images),
        "map50": float(result["map_50"]),
        "map50_95": float(result["map"]),
        "per_class": per_class,
        "recall_by_side": recall_by_side(hits, all_targets, image_size),
    }
    if with_pr_curve:
        report["pr_curve"] = pr_curves(result50, names)
    return report
