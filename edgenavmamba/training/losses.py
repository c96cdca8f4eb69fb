"""Losses: the YOLO-style detection loss for the dense head, and the two distillation terms.

Predictions are the detector's output, ``(batch, cells, 4 + 1 + classes)``: boxes as normalised
``x1, y1, x2, y2``, an objectness logit, class logits. Targets are per image
``{"boxes": (n, 4) normalised xyxy, "labels": (n,)}``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import box_iou, generalized_box_iou_loss


def cell_centres(predictions: Tensor, image_size: tuple[int, int], stride: int = 8) -> Tensor:
    """Normalised ``(cx, cy)`` of each cell, ``(cells, 2)``, in the head's row-major order."""
    rows, cols = image_size[0] // stride, image_size[1] // stride
    ys = (torch.arange(rows, device=predictions.device, dtype=predictions.dtype) + 0.5) / rows
    xs = (torch.arange(cols, device=predictions.device, dtype=predictions.dtype) + 0.5) / cols
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).reshape(-1, 2)


def assign_cells(centres: Tensor, boxes: Tensor, cell_size: Tensor, radius: float = 2.5) -> Tensor:
    """For each cell the index of the ground-truth box it learns from, or -1.

    A cell is positive for a box when its centre lies inside the box and within ``radius`` cells of
    the box centre (FCOS centre sampling); a cell inside several boxes takes the smallest. Every box
    gets at least the cell nearest its centre, so tiny boxes are never left without one.
    """
    assigned = torch.full((len(centres),), -1, dtype=torch.long, device=centres.device)
    if len(boxes) == 0:
        return assigned
    cx, cy = centres[:, :1], centres[:, 1:]
    box_centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    inside = (cx > boxes[:, 0]) & (cx < boxes[:, 2]) & (cy > boxes[:, 1]) & (cy < boxes[:, 3])
    near = ((cx - box_centres[:, 0]).abs() < radius * cell_size[0]) & (
        (cy - box_centres[:, 1]).abs() < radius * cell_size[1]
    )
    candidates = inside & near  # (cells, boxes)
    nearest = ((centres[:, None, :] - box_centres[None]) ** 2).sum(-1).argmin(0)  # (boxes,)
    candidates[nearest, torch.arange(len(boxes), device=boxes.device)] = True
    area = ((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])).expand(len(centres), -1)
    area = torch.where(candidates, area, torch.full_like(area, float("inf")))
    smallest = area.argmin(1)
    has_box = candidates.any(1)
    assigned[has_box] = smallest[has_box]
    return assigned


class DetectionLoss(nn.Module):
    """GIoU box loss and cross-entropy class loss on positive cells, BCE objectness on all cells.

    The objectness target of a positive cell is the IoU of its predicted box with its ground
    truth (detached), so the confidence ranks boxes by quality, which mAP@0.5:0.95 rewards.
    """

    def __init__(self, box_weight: float = 5.0, obj_weight: float = 1.0, cls_weight: float = 1.0) -> None:
        super().__init__()
        self.box_weight, self.obj_weight, self.cls_weight = box_weight, obj_weight, cls_weight

    def forward(
        self, predictions: Tensor, targets: list[dict[str, Tensor]], image_size: tuple[int, int]
    ) -> dict[str, Tensor]:
        centres = cell_centres(predictions, image_size)
        cell_size = predictions.new_tensor([8 / image_size[1], 8 / image_size[0]])
        boxes, obj_logits, cls_logits = predictions[..., :4], predictions[..., 4], predictions[..., 5:]
        obj_target = torch.zeros_like(obj_logits)
        box_losses, cls_losses = [], []
        for i, target in enumerate(targets):
            assigned = assign_cells(centres, target["boxes"], cell_size)
            positive = assigned >= 0
            if not positive.any():
                continue
            gt_boxes = target["boxes"][assigned[positive]]
            pred_boxes = boxes[i, positive]
            box_losses.append(generalized_box_iou_loss(pred_boxes, gt_boxes, reduction="none"))
            cls_losses.append(
                F.cross_entropy(cls_logits[i, positive], target["labels"][assigned[positive]], reduction="none")
            )
            with torch.no_grad():
                iou = box_iou(pred_boxes, gt_boxes).diagonal().clamp(min=0.0)
            obj_target[i, positive] = iou
        num_positive = max(sum(len(b) for b in box_losses), 1)
        zero = predictions.sum() * 0.0
        box_loss = torch.cat(box_losses).sum() / num_positive if box_losses else zero
        cls_loss = torch.cat(cls_losses).sum() / num_positive if cls_losses else zero
        obj_loss = F.binary_cross_entropy_with_logits(obj_logits, obj_target, reduction="sum") / num_positive
        total = self.box_weight * box_loss + self.obj_weight * obj_loss + self.cls_weight * cls_loss
        return {"loss": total, "box": box_loss.detach(), "obj": obj_loss.detach(), "cls": cls_loss.detach()}


def kd_logit_loss(student_logits: Tensor, teacher_logits: Tensor, temperature: float, weights: Tensor) -> Tensor:
    """``T^2 * KL(teacher || student)`` of the class distributions at temperature ``T``.

    Averaged over cells with ``weights`` (the teacher's objectness probability): the class
    logits of background cells carry no knowledge worth copying.
    """
    log_student = F.log_softmax(student_logits / temperature, dim=-1)
    log_teacher = F.log_softmax(teacher_logits / temperature, dim=-1)
    kl = (log_teacher.exp() * (log_teacher - log_student)).sum(-1)
    return temperature**2 * (kl * weights).sum() / weights.sum().clamp(min=1e-6)


def feature_loss(student_features: list[Tensor], teacher_features: list[Tensor], adapters: nn.ModuleList) -> Tensor:
    """Mean over stages of the MSE between adapted student maps and teacher maps."""
    terms = [
        F.mse_loss(adapter(s), t) for adapter, s, t in zip(adapters, student_features, teacher_features, strict=True)
    ]
    return torch.stack(terms).mean()
