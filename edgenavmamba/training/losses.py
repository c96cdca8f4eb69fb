"""Losses: the YOLO-style detection loss for the dense head, and the two distillation terms.

Predictions are the detector's output, ``(batch, cells, 4 + 1 + classes)``: boxes as normalised
``x1, y1, x2, y2``, an objectness logit, class logits. Targets are per image
``{"boxes": (n, 4) normalised xyxy, "labels": (n,)}``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torchvision.ops import box_iou, complete_box_iou_loss, generalized_box_iou_loss

from edgenavmamba.models.edgenavmamba import BOX_BIN_PX, HEAD_STRIDES

#: How cells are matched to ground-truth boxes (see :class:`DetectionLoss`).
ASSIGNERS = ("centre", "task_aligned")
#: The least weight of a task-aligned positive's box and class terms.
MIN_ALIGNED_WEIGHT = 0.1
#: The box regression losses.
BOX_LOSSES = {"giou": generalized_box_iou_loss, "ciou": complete_box_iou_loss}


def grid_stride(predictions: Tensor, image_size: tuple[int, int]) -> int:
    """The stride of the head's grid, from its cell count: 8, or 4 for a stride-4 head."""
    cells = predictions.shape[-2]
    for stride in HEAD_STRIDES:
        if (image_size[0] // stride) * (image_size[1] // stride) == cells:
            return stride
    raise ValueError(f"{cells} cells fit no stride-8 or stride-4 grid of a {image_size[0]}x{image_size[1]} image")


def cell_centres(predictions: Tensor, image_size: tuple[int, int], stride: int = 8) -> Tensor:
    """Normalised ``(cx, cy)`` of each cell, ``(cells, 2)``, in the head's row-major order."""
    rows, cols = image_size[0] // stride, image_size[1] // stride
    ys = (torch.arange(rows, device=predictions.device, dtype=predictions.dtype) + 0.5) / rows
    xs = (torch.arange(cols, device=predictions.device, dtype=predictions.dtype) + 0.5) / cols
    return torch.stack(torch.meshgrid(xs, ys, indexing="xy"), dim=-1).reshape(-1, 2)


def candidate_cells(centres: Tensor, boxes: Tensor, region: Tensor | None = None) -> Tensor:
    """``(cells, boxes)``: the cell's centre lies inside the box (and inside ``region``, when given),
    or it is the box's nearest cell.

    The head regresses distances from the cell centre to the four sides, so only a cell inside a box
    can draw it exactly; the nearest cell keeps a box smaller than a cell from having none.
    """
    cx, cy = centres[:, :1], centres[:, 1:]
    inside = (cx > boxes[:, 0]) & (cx < boxes[:, 2]) & (cy > boxes[:, 1]) & (cy < boxes[:, 3])
    if region is not None:
        inside &= region
    box_centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    nearest = ((centres[:, None, :] - box_centres[None]) ** 2).sum(-1).argmin(0)
    inside[nearest, torch.arange(len(boxes), device=boxes.device)] = True
    return inside


def assign_cells(centres: Tensor, boxes: Tensor, cell_size: Tensor, radius: float = 2.5) -> Tensor:
    """For each cell the index of the ground-truth box it learns from, or -1.

    A cell is positive for a box when its centre lies inside the box and within ``radius`` cells of
    the box centre (FCOS centre sampling); a cell inside several boxes takes the smallest. Every box
    gets at least the cell nearest its centre, so tiny boxes are never left without one.
    """
    assigned = torch.full((len(centres),), -1, dtype=torch.long, device=centres.device)
    if len(boxes) == 0:
        return assigned
    box_centres = (boxes[:, :2] + boxes[:, 2:]) / 2
    near = ((centres[:, :1] - box_centres[:, 0]).abs() < radius * cell_size[0]) & (
        (centres[:, 1:] - box_centres[:, 1]).abs() < radius * cell_size[1]
    )
    candidates = candidate_cells(centres, boxes, near)  # (cells, boxes)
    area = ((boxes[:, 2] - boxes[:, 0]) * (boxes[:, 3] - boxes[:, 1])).expand(len(centres), -1)
    area = torch.where(candidates, area, torch.full_like(area, float("inf")))
    smallest = area.argmin(1)
    has_box = candidates.any(1)
    assigned[has_box] = smallest[has_box]
    return assigned


def task_aligned_assign(
    pred_boxes: Tensor,
    pred_scores: Tensor,
    centres: Tensor,
    boxes: Tensor,
    labels: Tensor,
    topk: int = 10,
    alpha: float = 1.0,
    beta: float = 6.0,
) -> tuple[Tensor, Tensor]:
    """Task-aligned assignment (TOOD, as in YOLOv8): each box takes the ``topk`` candidate cells
    with the highest ``score ** alpha * IoU ** beta``.

    ``pred_scores`` are the cells' class probabilities ``(cells, classes)`` and ``pred_boxes`` their
    boxes; both are read without gradient. A cell chosen by several boxes keeps the one it overlaps
    most. Returns the assigned box per cell (-1: background) and its soft target: the alignment
    normalised so that each box's best cell gets that cell's IoU.
    """
    cells = len(centres)
    assigned = torch.full((cells,), -1, dtype=torch.long, device=centres.device)
    quality = torch.zeros(cells, dtype=pred_boxes.dtype, device=centres.device)
    if len(boxes) == 0:
        return assigned, quality
    candidates = candidate_cells(centres, boxes)
    iou = box_iou(pred_boxes, boxes).clamp(min=0.0)  # (cells, boxes)
    score = pred_scores[:, labels]  # (cells, boxes)
    alignment = torch.where(candidates, score.pow(alpha) * iou.pow(beta), torch.full_like(iou, -1.0))
    k = min(topk, cells)
    top = alignment.topk(k, dim=0).indices  # (k, boxes)
    chosen = torch.zeros_like(candidates)
    chosen.scatter_(0, top, True)
    chosen &= candidates
    overlap = torch.where(chosen, iou, torch.full_like(iou, -1.0))
    best_box = overlap.argmax(1)
    positive = chosen.any(1)
    assigned[positive] = best_box[positive]
    # Normalise per box: its best-aligned cell gets the best IoU among its cells.
    aligned = torch.where(chosen, alignment.clamp(min=0.0), torch.zeros_like(iou))
    max_align = aligned.amax(0).clamp(min=1e-9)
    max_iou = torch.where(chosen, iou, torch.zeros_like(iou)).amax(0)
    normalised = aligned * (max_iou / max_align)
    rows = torch.arange(cells, device=centres.device)
    quality[positive] = normalised[rows[positive], best_box[positive]]
    return assigned, quality


def side_distances(centres: Tensor, boxes: Tensor, image_size: tuple[int, int]) -> Tensor:
    """``(n, 4)``: pixels from each cell centre to its box's left, top, right and bottom sides."""
    img_h, img_w = image_size
    ltrb = torch.cat([centres - boxes[:, :2], boxes[:, 2:] - centres], dim=1)
    return ltrb * ltrb.new_tensor([img_w, img_h, img_w, img_h])


def distribution_focal_loss(logits: Tensor, target_bins: Tensor) -> Tensor:
    """Distribution focal loss (GFL, Li et al. 2020): ``logits`` ``(n, 4, bins)``, ``target_bins``
    ``(n, 4)`` continuous bin positions. Cross-entropy with the two bins around each target,
    weighted by nearness, so the distribution's expectation learns the target; ``(n,)``, the mean
    over the four sides."""
    bins = logits.shape[-1]
    target = target_bins.clamp(0.0, bins - 1 - 1e-3)  # the last bin's right neighbour does not exist
    left = target.floor().long()
    right_weight = target - left
    log_probs = logits.log_softmax(-1)
    left_term = log_probs.gather(-1, left.unsqueeze(-1)).squeeze(-1) * (1.0 - right_weight)
    right_term = log_probs.gather(-1, (left + 1).unsqueeze(-1)).squeeze(-1) * right_weight
    return -(left_term + right_term).mean(-1)


class DetectionLoss(nn.Module):
    """Box loss and cross-entropy class loss on positive cells, BCE objectness on all cells.

    ``assigner="centre"`` (the first release): a cell is positive for the smallest box whose centre
    region holds it (:func:`assign_cells`); the objectness target is the IoU of its predicted box
    with the ground truth (detached), so the confidence ranks boxes by quality, which
    mAP@0.5:0.95 rewards. ``"task_aligned"``: cells are chosen by :func:`task_aligned_assign`, and
    the objectness target and the weight of each positive's box and class terms are its
    normalised alignment. ``box_loss`` is GIoU or CIoU (torchvision.ops). With a head that
    predicts box-side bins, ``forward``'s ``box_logits`` add the distribution focal loss, weighted
    by ``dfl_weight``, on the same positives and weights as the box term.
    """

    def __init__(
        self,
        box_weight: float = 5.0,
        obj_weight: float = 1.0,
        cls_weight: float = 1.0,
        assigner: str = "centre",
        box_loss: str = "giou",
        topk: int = 10,
        dfl_weight: float = 1.0,
    ) -> None:
        super().__init__()
        if assigner not in ASSIGNERS:
            raise ValueError(f"unknown assigner {assigner!r}; choose one of {ASSIGNERS}")
        if box_loss not in BOX_LOSSES:
            raise ValueError(f"unknown box loss {box_loss!r}; choose one of {tuple(BOX_LOSSES)}")
        self.box_weight, self.obj_weight, self.cls_weight = box_weight, obj_weight, cls_weight
        self.assigner, self.box_loss, self.topk = assigner, BOX_LOSSES[box_loss], topk
        self.dfl_weight = dfl_weight

    def assign(
        self, predictions: Tensor, target: dict[str, Tensor], centres: Tensor, cell_size: Tensor
    ) -> tuple[Tensor, Tensor | None]:
        """Per cell: the index of its ground-truth box (-1: none), and its soft target (None: the IoU)."""
        if self.assigner == "centre":
            return assign_cells(centres, target["boxes"], cell_size), None
        with torch.no_grad():
            scores = predictions[:, 4:5].sigmoid() * predictions[:, 5:].softmax(-1)
            return task_aligned_assign(
                predictions[:, :4], scores, centres, target["boxes"], target["labels"], self.topk
            )

    def forward(
        self,
        predictions: Tensor,
        targets: list[dict[str, Tensor]],
        image_size: tuple[int, int],
        box_logits: Tensor | None = None,
    ) -> dict[str, Tensor]:
        stride = grid_stride(predictions, image_size)
        centres = cell_centres(predictions, image_size, stride)
        cell_size = predictions.new_tensor([stride / image_size[1], stride / image_size[0]])
        boxes, obj_logits, cls_logits = predictions[..., :4], predictions[..., 4], predictions[..., 5:]
        obj_target = torch.zeros_like(obj_logits)
        box_losses, cls_losses, weights, dfl_losses = [], [], [], []
        for i, target in enumerate(targets):
            assigned, quality = self.assign(predictions[i], target, centres, cell_size)
            positive = assigned >= 0
            if not positive.any():
                continue
            gt_boxes = target["boxes"][assigned[positive]]
            pred_boxes = boxes[i, positive]
            box_losses.append(self.box_loss(pred_boxes, gt_boxes, reduction="none"))
            if box_logits is not None:
                target_bins = side_distances(centres[positive], gt_boxes, image_size) / BOX_BIN_PX
                dfl_losses.append(distribution_focal_loss(box_logits[i, positive].float(), target_bins))
            cls_losses.append(
                F.cross_entropy(cls_logits[i, positive], target["labels"][assigned[positive]], reduction="none")
            )
            if quality is None:
                with torch.no_grad():
                    quality = torch.zeros_like(obj_logits[i])
                    quality[positive] = box_iou(pred_boxes, gt_boxes).diagonal().clamp(min=0.0)
                weights.append(torch.ones_like(box_losses[-1]))
            else:
                # A floor: a tiny box whose cells all miss it (alignment 0) still teaches its cells.
                weights.append(quality[positive].clamp(min=MIN_ALIGNED_WEIGHT))
            obj_target[i, positive] = quality[positive]
        # Box and class terms: weighted means over positives. Objectness: a sum over all cells per
        # positive, as in the first release, for either assigner.
        num_positive = max(sum(len(b) for b in box_losses), 1)
        if box_losses:
            weight = torch.cat(weights)
            box_loss = (torch.cat(box_losses) * weight).sum() / weight.sum()
            cls_loss = (torch.cat(cls_losses) * weight).sum() / weight.sum()
        else:
            box_loss = cls_loss = predictions.sum() * 0.0
        obj_loss = F.binary_cross_entropy_with_logits(obj_logits, obj_target, reduction="sum") / num_positive
        total = self.box_weight * box_loss + self.obj_weight * obj_loss + self.cls_weight * cls_loss
        losses = {"box": box_loss.detach(), "obj": obj_loss.detach(), "cls": cls_loss.detach()}
        if box_logits is not None:
            if dfl_losses:
                dfl_loss = (torch.cat(dfl_losses) * weight).sum() / weight.sum()
            else:
                dfl_loss = box_logits.sum() * 0.0
            total = total + self.dfl_weight * dfl_loss
            losses["dfl"] = dfl_loss.detach()
        return {"loss": total, **losses}


def kd_logit_loss(student_logits: Tensor, teacher_logits: Tensor, temperature: float, weights: Tensor) -> Tensor:
    """``T^2 * KL(teacher || student)`` of the distributions over the last axis at temperature
    ``T``: the class logits, or a box side's bins (then ``weights`` has one entry per side).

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
