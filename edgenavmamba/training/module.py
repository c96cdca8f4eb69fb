"""LightningModules: the detector (teacher, student, ablations) and the distilled student.

The modules hold a plain :class:`~edgenavmamba.models.EdgeNavMamba` as ``self.model``: that is what
is exported, benchmarked and handed on. Training logic stays here; the zoo knows nothing of it.
"""

from __future__ import annotations

import inspect
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from torch import Tensor, nn
from torchmetrics.detection import MeanAveragePrecision

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.models import create_detector
from edgenavmamba.models.postprocess import CONF_THRESHOLD, NMS_IOU, decode_detections
from edgenavmamba.training.losses import DetectionLoss, feature_loss, kd_logit_loss

DEFAULT_CLASSES = ("red", "blue", "black")


class CheckpointError(EdgeNavError):
    """A checkpoint that is missing, unreadable, or of another model."""


class DetectorModule(pl.LightningModule):
    """Train and validate one detector with the YOLO-style detection loss.

    Args:
        model: a registered variant name (``edgenav info`` lists them).
        model_kwargs: constructor overrides, e.g. ``{"d_state": 4}``.
        class_names: the dataset's classes, in label order.
        lr: Adam's learning rate (paper: 1e-4).
        lr_patience, lr_factor: ReduceLROnPlateau on validation mAP@0.5:0.95.
        conf_threshold, nms_iou: decoding for predictions (paper: 0.25 / 0.45).
        eval_conf_threshold: decoding for mAP, which needs the whole precision-recall curve.
        box_weight, obj_weight, cls_weight: weights of the detection loss terms.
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
    ) -> None:
        super().__init__()
        self.save_hyperparameters()
        self.class_names = list(class_names)
        self.model = create_detector(model, num_classes=len(self.class_names), **(model_kwargs or {}))
        self.criterion = DetectionLoss(box_weight, obj_weight, cls_weight)
        self.val_map = MeanAveragePrecision(box_format="xyxy", class_metrics=True, backend="faster_coco_eval")

    def forward(self, images: Tensor) -> Tensor:
        return self.model(images)

    def detection_loss(self, predictions: Tensor, targets: list[dict[str, Tensor]], images: Tensor) -> dict:
        return self.criterion(predictions.float(), targets, (images.shape[-2], images.shape[-1]))

    def training_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], batch_idx: int) -> Tensor:
        images, targets = batch
        losses = self.detection_loss(self.model(images), targets, images)
        self.log_dict({f"train/{k}": v for k, v in losses.items()}, batch_size=len(images), prog_bar=True)
        return losses["loss"]

    def validation_step(self, batch: tuple[Tensor, list[dict[str, Tensor]]], batch_idx: int) -> None:
        images, targets = batch
        predictions = self.model(images).float()  # bf16-mixed: decode and score in float32
        losses = self.detection_loss(predictions, targets, images)
        self.log("val/loss", losses["loss"], batch_size=len(images), prog_bar=True, sync_dist=True)
        detections = decode_detections(predictions, self.hparams.eval_conf_threshold, self.hparams.nms_iou)
        self.val_map.update(detections, targets)

    def on_validation_epoch_end(self) -> None:
        result = self.val_map.compute()
        self.val_map.reset()
        # The metric has already gathered every rank's detections: the values agree across ranks.
        self.log("val/map50_95", result["map"], prog_bar=True, sync_dist=True)
        metrics = {"val/map50": result["map_50"]}
        # torchmetrics' "classes" is a tensor of ids, not a metric: turn it into per-class keys.
        classes = result["classes"].reshape(-1).tolist()
        per_class = result["map_per_class"].reshape(-1).tolist()
        for class_id, ap in zip(classes, per_class, strict=True):
            metrics[f"val/ap50_95_{self.class_names[int(class_id)]}"] = torch.tensor(ap)
        self.log_dict(metrics, sync_dist=True)

    def configure_optimizers(self) -> dict:
        optimizer = torch.optim.Adam(self.trainable_parameters(), lr=self.hparams.lr)
        scheduler = torch.optim.lr_scheduler.ReduceLROnPlateau(
            optimizer, mode="max", factor=self.hparams.lr_factor, patience=self.hparams.lr_patience
        )
        return {"optimizer": optimizer, "lr_scheduler": {"scheduler": scheduler, "monitor": "val/map50_95"}}

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for p in self.parameters() if p.requires_grad]


def detector_hparams(hparams: dict) -> dict:
    """The hyperparameters a :class:`DetectorModule` takes (a student's KD settings dropped)."""
    accepted = inspect.signature(DetectorModule.__init__).parameters
    return {k: v for k, v in hparams.items() if k in accepted and k != "self"}


def load_detector_checkpoint(path: str | Path) -> DetectorModule:
    """A trained :class:`DetectorModule` from a Lightning checkpoint, with a clear error otherwise."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(
            f"{path}: no such checkpoint; train one (the teacher: edgenav fit --config configs/teacher.yaml) "
            "or pass another path"
        )
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=False)
        hparams = checkpoint["hyper_parameters"]
        state = checkpoint["state_dict"]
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


class DistillationModule(DetectorModule):
    """The student trained from ground truth and a frozen teacher.

    ``L = L_det + lambda_kd * T^2 * KL(teacher || student at T) + lambda_feat * MSE(adapter(s), t)``

    The teacher comes from a checkpoint and stays frozen: ``eval()`` whatever the trainer does,
    no gradients. 1x1 adapters map the student's stage maps to the teacher's widths; they are
    training-only and never exported (exports take ``self.model``).

    Args:
        teacher_checkpoint: a DetectorModule checkpoint of the teacher.
        lambda_kd, temperature, lambda_feat: the distillation weights (paper: 1.0, 2.0, 0.25).
        feature_stages: which stages' maps to match (0-3, strides 4 to 32).
        **kwargs: DetectorModule's arguments for the student.
    """

    def __init__(
        self,
        teacher_checkpoint: str,
        lambda_kd: float = 1.0,
        temperature: float = 2.0,
        lambda_feat: float = 0.25,
        feature_stages: list[int] = [1, 2, 3],  # noqa: B006 (jsonargparse needs a literal)
        model: str = "edgenavmamba_student",
        model_kwargs: dict[str, Any] | None = None,
        class_names: list[str] = list(DEFAULT_CLASSES),  # noqa: B006
        lr: float = 1e-4,
        lr_patience: int = 3,
        lr_factor: float = 0.5,
        conf_threshold: float = CONF_THRESHOLD,
        nms_iou: float = NMS_IOU,
        eval_conf_threshold: float = 0.001,
        box_weight: float = 5.0,
        obj_weight: float = 1.0,
        cls_weight: float = 1.0,
    ) -> None:
        super().__init__(
            model, model_kwargs, class_names, lr, lr_patience, lr_factor, conf_threshold, nms_iou,
            eval_conf_threshold, box_weight, obj_weight, cls_weight,
        )  # fmt: skip
        self.save_hyperparameters()
        teacher = load_detector_checkpoint(teacher_checkpoint)
        if list(teacher.class_names) != self.class_names:
            raise CheckpointError(
                f"{teacher_checkpoint}: teacher classes {teacher.class_names} "
                f"differ from the student's {self.class_names}"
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
        images, targets = batch
        image_size = (images.shape[-2], images.shape[-1])
        features = self.model.forward_features(images)
        predictions = self.model.forward_head(features, image_size).float()
        with torch.no_grad():
            teacher_features = self.teacher.forward_features(images)
            teacher_predictions = self.teacher.forward_head(teacher_features, image_size).float()
        losses = self.detection_loss(predictions, targets, images)
        weights = teacher_predictions[..., 4].sigmoid()
        kd = kd_logit_loss(predictions[..., 5:], teacher_predictions[..., 5:], self.hparams.temperature, weights)
        feat = feature_loss(
            [features[s] for s in self.feature_stages],
            [teacher_features[s] for s in self.feature_stages],
            self.adapters,
        )
        total = losses["loss"] + self.hparams.lambda_kd * kd + self.hparams.lambda_feat * feat
        logs = {**{f"train/{k}": v for k, v in losses.items()}, "train/kd": kd.detach(), "train/feat": feat.detach()}
        logs["train/loss"] = total.detach()
        self.log_dict(logs, batch_size=len(images), prog_bar=True)
        return total

    def trainable_parameters(self) -> list[nn.Parameter]:
        return [p for n, p in self.named_parameters() if p.requires_grad and not n.startswith("teacher.")]

    def state_dict(self, *args, **kwargs) -> dict:
        # The teacher is loaded from its own checkpoint; do not copy it into every student checkpoint.
        state = super().state_dict(*args, **kwargs)
        return {k: v for k, v in state.items() if not k.startswith("teacher.")}

    def load_state_dict(self, state_dict, strict: bool = True, assign: bool = False):
        teacher = {f"teacher.{k}": v for k, v in self.teacher.state_dict().items()}
        return super().load_state_dict({**state_dict, **teacher}, strict=strict, assign=assign)
