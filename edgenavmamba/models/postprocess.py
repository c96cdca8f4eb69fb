"""Turn the detector's dense predictions into boxes: score, threshold, class-wise NMS."""

from __future__ import annotations

from torch import Tensor
from torchvision.ops import batched_nms

#: The paper's decoding thresholds.
CONF_THRESHOLD = 0.25
NMS_IOU = 0.45


def decode_detections(
    predictions: Tensor,
    conf_threshold: float = CONF_THRESHOLD,
    nms_iou: float = NMS_IOU,
    max_detections: int = 100,
) -> list[dict[str, Tensor]]:
    """Per image ``{"boxes": (k, 4) normalised xyxy, "scores": (k,), "labels": (k,)}``.

    The score of a cell is ``sigmoid(objectness) * softmax(class logits)`` of its best class.
    """
    results = []
    obj = predictions[..., 4].sigmoid()
    class_prob, labels = predictions[..., 5:].softmax(-1).max(-1)
    scores = obj * class_prob
    for boxes_i, scores_i, labels_i in zip(predictions[..., :4], scores, labels, strict=True):
        keep = scores_i >= conf_threshold
        boxes_i, scores_i, labels_i = boxes_i[keep].clamp(0.0, 1.0), scores_i[keep], labels_i[keep]
        keep = batched_nms(boxes_i, scores_i, labels_i, nms_iou)[:max_detections]
        results.append({"boxes": boxes_i[keep], "scores": scores_i[keep], "labels": labels_i[keep]})
    return results
