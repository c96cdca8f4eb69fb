"""LightningModules: the detector (teacher, student, ablations) and the distilled student.

The modules hold a plain :class:`~edgenavmamba.models.EdgeNavMamba` as ``self.model``: that is what
is exported, benchmarked and handed on. Training logic stays here; the zoo knows nothing of it.
"""

from __future__ import annotations

import inspect
import logging
import math
import pathlib
import pickle
import re
from pathlib import Path
from typing import Any, Literal

import lightning.pytorch as pl
import torch
from torch import Tensor, nn
from torchmetrics.detection import MeanAveragePrecision

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.models import create_detector
from edgenavmamba.models.postprocess import CONF_THRESHOLD, NMS_IOU, decode_detections
from edgenavmamba.training.losses import DetectionLoss, feature_loss, kd_logit_loss

log = logging.getLogger(__name__)
DEFAULT_CLASSES = ("red", "blue", "black")
Optimizer = Literal["adam", "adamw", "sgd"]
LrSchedule = Literal["plateau", "cosine"]
Assigner = Literal["centre", "task_aligned"]
BoxLoss = Literal["giou", "ciou"]


class CheckpointError(EdgeNavError):
    """A checkpoint that is missing, unreadable, or of another model."""


class DetectorModule(pl.LightningModule):
    """Train and validate one detector with the YOLO-style detection loss.

    Args:
        model: a registered variant name (``edgenav info`` lists them).
        model_kwargs: constructor overrides, e.g. ``{"d_state": 4}``.
        class_names: the dataset's classes, in label order.
        lr: the peak learning rate (paper: Adam at 1e-4).
        lr_patience, lr_factor: ReduceLROnPlateau on validation mAP@0.5:0.95 (``lr_schedule="plateau"``).
        conf_threshold, nms_iou: decoding for predictions (paper: 0.25 / 0.45).
        eval_conf_threshold: decoding for mAP, which needs the whole precision-recall curve.
        box_weight, obj_weight, cls_weight: weights of the detection loss terms.
        optimizer: ``adam`` (paper), ``adamw`` or ``sgd`` (Nesterov, ``momentum``).
        weight_decay: decoupled for AdamW, L2 for the others; never on norms, biases or the S6
            ``A_log`` / ``D``.
        lr_schedule: ``plateau`` (paper) or ``cosine``: per-step cosine decay to
            ``min_lr_ratio * lr`` over the trainer's ``max_epochs``, after a linear warm-up of
            ``warmup_epochs``.
        assigner, box_loss: cell assignment and box loss (:class:`~.losses.DetectionLoss`).
        dfl_weight: the weight of the distribution focal loss, for a head with box-side bins
            (``model_kwargs={"head_box_bins": 16}``); unused otherwise.
    """

    def __init__(
        self,
        model: str = "edgenavmamba_student",
        model_kwargs: dict[str, Any] | None = None,
        class_names: list[str] = list(DEFAULT_CLASSES),  # noqa: B006 (jsonargparse needs a literal)
        lr: float = 1e-4,
        lr_patience: int = 3,
        lr_factor: float = 0.5,
        conf_threshold: float = CONF_THRESHOLD,
        nms_iou: float = NMS_IOU,
        eval_conf_threshold: float = 0.001,
        box_weight: float = 5.0,
        obj_weight: float = 1.0,
        cls_weight: float = 1.0,
        optimizer: Optimizer = "adam",
        weight_decay: float = 0.0,
        momentum: float = 0.937,
        lr_schedule: LrSchedule = "plateau",
        warmup_epochs: float = 0.0,
        min_lr_ratio: float = 0.05,
        assigner: Assigner = "centre",
        box_loss: BoxLoss = "giou",
        dfl_weight: float = 1.0,
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.class_names = list(class_names)
        self.model = create_detector(model, num_classes=len(self.class_names), **(model_kwargs or {}))
        self.criterion = DetectionLoss(box_weight, obj_weight, cls_weight, assigner, box_loss, dfl_weight=dfl_weight)
        self.val_map = MeanAveragePrecision(box_format="xyxy", class_metrics=True, backend="faster_coco_eval")

    def forward(self, images: Tensor) -> Tensor:
        return self.model(images)

    def detection_loss(
        self, predictions: Tensor, targets: list[dict[str, Tensor]], images: Tensor, box_logits: Tensor | None = None
    ) -> dict:
        return self.criterion(predictions.float(), targets, (images.shape[-2], images.shape[-1]), box_logits)

    def predict_for_loss(self, features: list[Tensor], images: Tensor) -> tuple[Tensor, Tensor | None]:
        """The predictions (float32), and the box-side bins' logits when the head has them."""
        predictions, box_logits = self.model.forward_head(features, (images.shape[-2], images.shape[-1]), True)
        return predictions.float(), box_logits

    def training_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], batch_idx: int) -> Tensor:
        images, targets = batch
        predictions, box_logits = self.predict_for_loss(self.model.forward_features(images), images)
        losses = self.detection_loss(predictions, targets, images, box_logits)
        self.log_dict({f"train/{k}": v for k, v in losses.items()}, batch_size=len(images), prog_bar=True)
        return losses["loss"]

    def validation_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], batch_idx: int) -> None:
        self._evaluation_step(batch, "val")

    def test_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], batch_idx: int) -> None:
        self._evaluation_step(batch, "test")

    def on_validation_epoch_end(self) -> None:
        self._log_map("val")

    def on_test_epoch_end(self) -> None:
        self._log_map("test")

    def _evaluation_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], split: str) -> None:
        images, targets = batch
        # bf16-mixed: decode and score in float32
        predictions, box_logits = self.predict_for_loss(self.model.forward_features(images), images)
        losses = self.detection_loss(predictions, targets, images, box_logits)
        self.log(f"{split}/loss", losses["loss"], batch_size=len(images), prog_bar=True, sync_dist=True)
        detections = decode_detections(predictions, self.hparams.eval_conf_threshold, self.hparams.nms_iou)
        self.val_map.update(detections, targets)

    def _log_map(self, split: str) -> None:
        result = self.val_map.compute()
        self.val_map.reset()
        # The metric has already gathered every rank's detections: the values agree across ranks.
        self.log(f"{split}/map50_95", result["map"], prog_bar=True, sync_dist=True)
        metrics = {f"{split}/map50": result["map_50"]}
        # torchmetrics' "classes" is a tensor of ids, not a metric: turn it into per-class keys.
        classes = result["classes"].reshape(-1).tolist()
        per_class = result["map_per_class"].reshape(-1).tolist()
        for class_id, ap in zip(classes, per_class, strict=True):
            metrics[f"{split}/ap50_95_{self.class_names[int(class_id)]}"] = torch.tensor(ap)
        self.log_dict(metrics, sync_dist=True)

    def configure_optimizers(self) -> dict:
        hp = self.hparams
        decay, no_decay = [], []
        for name, param in self.named_trainable_parameters():
            (no_decay if param.ndim <= 1 or name.endswith(("A_log", ".D")) else decay).append(param)
        groups = [{"params": decay, "weight_decay": hp.weight_decay}, {"params": no_decay, "weight_decay": 0.0}]
        if hp.optimizer == "sgd":
            optimizer = torch.optim.SGD(groups, lr=hp.lr, momentum=hp.momentum, nesterov=True)
        else:
            optimizer = (torch.optim.AdamW if hp.optimizer == "adamw" else torch.optim.Adam)(groups, lr=hp.lr)
        if hp.lr_schedule == "plateau":
            scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
                optimizer, mode="max", factor=hp.lr_factor, patience=hp.lr_patience
            )
            return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "monitor": "val/map50_95"}}
        total = self.trainer.estimated_stepping_batches
        if not math.isfinite(total):
            raise EdgeNavError("lr_schedule cosine needs a finite run: set trainer.max_epochs or trainer.max_steps")
        total = max(int(total), 1)
        per_epoch = self.trainer.num_training_batches / max(self.trainer.accumulate_grad_batches, 1)
        warmup = min(int(hp.warmup_epochs * per_epoch), total - 1)
        scheduler = torch.optim.lr_scheduler.LambdaLR(
            optimizer, lambda step: warmup_cosine(step, warmup, total, hp.min_lr_ratio)
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "interval": "step"}}

    def named_trainable_parameters(self) -> list[tuple[str, nn.Parameter]]:
        return [(n, p) for n, p in self.named_parameters() if p.requires_grad]

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for _, p in self.named_trainable_parameters()]


def warmup_cosine(step: int, warmup: int, total: int, min_ratio: float) -> float:
    """The learning-rate factor at ``step``: linear from ~0 to 1 over ``warmup`` steps, then a cosine
    down to ``min_ratio`` at ``total``."""
    if step < warmup:
        return (step + 1) / (warmup + 1)
    progress = min((step - warmup) / max(total - warmup, 1), 1.0)
    return min_ratio + (1 - min_ratio) * 0.5 * (1 + math.cos(math.pi * progress))


def detector_hparams(hparams: dict) -> dict:
    """The hyperparameters a :class:`DetectorModule` takes (a student's KD settings dropped)."""
    accepted = inspect.signature(DetectorModule.__init__).parameters
    return {k: v for k, v in hparams.items() if k in accepted and k != "self"}


#: What a checkpoint may hold besides tensors and builtin values: a fit from Python can put a
#: ``YoloDataModule(data=Path(...))`` into the datamodule's hyperparameters.
SAFE_CHECKPOINT_GLOBALS = [pathlib.PosixPath, pathlib.PurePosixPath, pathlib.WindowsPath, pathlib.PureWindowsPath]


def load_checkpoint_file(path: str | Path) -> Any:
    """``torch.load`` of tensors and plain values only (``weights_only=True``) onto the CPU.

    A file that pickles anything else (an object whose unpickling could run code) is refused
    with a :class:`CheckpointError`, never unpickled; other failures (a corrupt file) propagate.
    """
    try:
        with torch.serialization.safe_globals(SAFE_CHECKPOINT_GLOBALS):
            return torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as error:
        found = re.search(r"GLOBAL ([\w.]+)", str(error))
        if found is None:  # not a refused object: a corrupt file, which callers report their way
            raise
        raise CheckpointError(
            f"{path}: refused to unpickle {found.group(1)}: a checkpoint may hold only tensors and plain "
            "values; if you trust the file, re-save its state_dict and hyper_parameters as plain data, "
            "or pass another checkpoint"
        ) from error


def load_detector_checkpoint(path: str | Path) -> DetectorModule:
    """A trained :class:`DetectorModule` from a Lightning checkpoint, with a clear error otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(
            f"{path}: no such checkpoint; train one (the teacher: edgenav fit --config configs/teacher.yaml) "
            "or pass another path"
        )
    try:
        checkpoint = load_checkpoint_file(path)
        hparams = checkpoint["hyper_parameters"]
        state = checkpoint["state_dict"]
    except CheckpointError:
        raise
    except Exception as error:  # a corrupt file fails in many ways inside torch.load
        raise CheckpointError(f"{path}: not a readable Lightning checkpoint ({type(error).__name__})") from error
    module = DetectorModule(**detector_hparams(hparams))
    model_state = {k[len("model.") :]: v for k, v in state.items() if k.startswith("model.")}
    try:
        module.model.load_state_dict(model_state)
    except RuntimeError as error:
        raise CheckpointError(
            f"{path}: weights do not fit {hparams.get('model')} with {hparams.get('model_kwargs') or {}}"
        ) from error
    return module.eval()


#: Where ``configs/teacher.yaml`` writes its best checkpoint, which ``configs/student.yaml`` distils from.
TRAINED_TEACHER = Path("runs/teacher/checkpoints/best.ckpt")


def resolve_teacher(path: str | Path, grid_stride: int = 8) -> Path:
    """The teacher checkpoint to distil from: ``path``, or the shipped teacher on the student's
    head grid (``grid_stride``) when ``path`` is the default trained-teacher path and no teacher
    was trained there (a fresh clone)."""
    from edgenavmamba.weights import SHIPPED_TEACHERS

    path = Path(path)
    shipped = SHIPPED_TEACHERS.get(grid_stride, SHIPPED_TEACHERS[8])
    if path == TRAINED_TEACHER and not path.is_file() and shipped.is_file():
        log.warning("no teacher trained at %s: distilling from the shipped teacher %s", path, shipped.name)
        return shipped
    return path


class DistillationModule(DetectorModule):
    """The student trained from ground truth and a frozen teacher.

    ``L = L_det + lambda_kd * T^2 * KL(teacher || student at T) + lambda_feat * MSE(adapter(s), t)``
    ``+ lambda_box * T_box^2 * KL(teacher || student)`` of each box side's bins (localisation
    distillation, Zheng et al. 2022), when both heads predict box sides as distributions.

    The teacher comes from a checkpoint and stays frozen: ``eval()`` whatever the trainer does,
    no gradients. 1x1 adapters map the student's stage maps to the teacher's widths; they are
    training-only and never exported (exports take ``self.model``).

    Args:
        teacher_checkpoint: a DetectorModule checkpoint of the teacher.
        lambda_kd, temperature, lambda_feat: the distillation weights (paper: 1.0, 2.0, 0.25).
        feature_stages: which stages' maps to match (0-3, strides 4 to 32).
        lambda_box, box_temperature: the weight and temperature of the box-side term (LD's 10);
            0 leaves it off. It needs a teacher with the student's ``head_box_bins``.
        kd_start_epoch: epochs trained from labels alone before the KD terms switch on. The
            teacher's forward pass, most of a KD step's cost, is skipped in them.
        **kwargs: DetectorModule's arguments for the student.
    """

    def __init__(
        self,
        teacher_checkpoint: str,
        lambda_kd: float = 1.0,
        temperature: float = 2.0,
        lambda_feat: float = 0.25,
        feature_stages: list[int] = [1, 2, 3],  # noqa: B006 (jsonargparse needs a literal)
        kd_start_epoch: int = 0,
        lambda_box: float = 0.0,
        box_temperature: float = 10.0,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)  # jsonargparse reads the student's arguments from DetectorModule
        self.save_hyperparameters()
        resolved = resolve_teacher(teacher_checkpoint, self.model.head.stride)
        self.hparams["teacher_checkpoint"] = str(resolved)  # the checkpoint records the teacher it used
        teacher = load_detector_checkpoint(resolved)
        if list(teacher.class_names) != self.class_names:
            raise CheckpointError(
                f"{teacher_checkpoint}: teacher classes {teacher.class_names} "
                f"differ from the student's {self.class_names}"
            )
        if teacher.model.head.stride != self.model.head.stride:  # the logit term matches cell for cell
            raise CheckpointError(
                f"{teacher_checkpoint}: the teacher's head predicts on the stride-{teacher.model.head.stride} grid, "
                f"the student's on the stride-{self.model.head.stride} one; distil from a teacher with the same grid"
            )
        bins, teacher_bins = self.model.head.box_bins, teacher.model.head.box_bins
        if lambda_box and (not bins or bins != teacher_bins):
            raise CheckpointError(
                f"{teacher_checkpoint}: lambda_box distils box-side bins, but the teacher's head has "
                f"{teacher_bins or 'no'} bins and the student's {bins or 'none'}; set lambda_box: 0 "
                "or distil a head_box_bins student from a teacher with the same bins"
            )
        self.teacher = teacher.model.requires_grad_(False).eval()
        self.feature_stages = list(feature_stages)
        self.adapters = nn.ModuleList(
            nn.Conv2d(self.model.dims[s], self.teacher.dims[s], 1) for s in self.feature_stages
        )

    def train(self, mode: bool = True) -> DistillationModule:
        super().train(mode)
        self.teacher.eval()  # BatchNorm statistics and the like stay the teacher's
        return self

    def training_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], batch_idx: int) -> Tensor:
        if self.current_epoch < self.hparams.kd_start_epoch:
            return super().training_step(batch, batch_idx)  # from labels alone: no teacher pass
        images, targets = batch
        image_size = (images.shape[-2], images.shape[-1])
        features = self.model.forward_features(images)
        predictions, box_logits = self.predict_for_loss(features, images)
        losses = self.detection_loss(predictions, targets, images, box_logits)
        lambda_box = self.hparams.lambda_box
        with torch.no_grad():
            teacher_features = self.teacher.forward_features(images)
            teacher_predictions, teacher_box_logits = self.teacher.forward_head(teacher_features, image_size, True)
            teacher_predictions = teacher_predictions.float()
        weights = teacher_predictions[..., 4].sigmoid()
        kd = kd_logit_loss(predictions[..., 5:], teacher_predictions[..., 5:], self.hparams.temperature, weights)
        feat = feature_loss(
            [features[s] for s in self.feature_stages],
            [teacher_features[s] for s in self.feature_stages],
            self.adapters,
        )
        total = losses["loss"] + self.hparams.lambda_kd * kd + self.hparams.lambda_feat * feat
        logs = {**{f"train/{k}": v for k, v in losses.items()}, "train/kd": kd.detach(), "train/feat": feat.detach()}
        if lambda_box:  # each of a cell's four sides weighs as its objectness, as the class term's cells
            side_weights = weights.unsqueeze(-1).expand(*weights.shape, 4)
            box_kd = kd_logit_loss(
                box_logits.float(), teacher_box_logits.float(), self.hparams.box_temperature, side_weights
            )
            total = total + lambda_box * box_kd
            logs["train/box_kd"] = box_kd.detach()
        logs["train/loss"] = total.detach()
        self.log_dict(logs, batch_size=len(images), prog_bar=True)
        return total

    def named_trainable_parameters(self) -> list[tuple[str, nn.Parameter]]:
        return [(n, p) for n, p in super().named_trainable_parameters() if not n.startswith("teacher.")]

    def state_dict(self, *args, **kwargs) -> dict:
        # The teacher is loaded from its own checkpoint; do not copy it into every student checkpoint.
        state = super().state_dict(*args, **kwargs)
        return {k: v for k, v in state.items() if not k.startswith("teacher.")}

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        teacher = {f"teacher.{k}": v for k, v in self.teacher.state_dict().items()}
        return super().load_state_dict({**state_dict, **teacher}, strict=strict, assign=assign)
