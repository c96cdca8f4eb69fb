"""Export callbacks: the best checkpoint to ONNX (parity-checked) and to ``torch.export``, each with
a model card JSON beside it."""

from __future__ import annotations

from functools import partial
from pathlib import Path

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import WeightAveraging
from torch import Tensor

from edgenavmamba.data.datamodule import IMAGENET_MEAN, IMAGENET_STD
from edgenavmamba.export import export_onnx
from edgenavmamba.measure import atomic_output, git_commit, write_json_atomic
from edgenavmamba.models.profile import profile_model


def model_card(module, image_size: int, val_metrics: dict, config_path: str | None, commit: str | None = None) -> dict:
    """Everything a deployment needs to know about an exported detector (``commit``: default now)."""
    name = module.hparams.model
    profile = profile_model(module.model, name, (image_size, image_size))
    return {
        "variant": name,
        "model_kwargs": module.hparams.model_kwargs or {},
        "params": profile.params,
        "macs_no_scan": profile.macs_no_scan,
        "macs_with_scan": profile.macs_with_scan,
        "classes": list(module.class_names),
        "input": {"name": "images", "shape": [1, 3, image_size, image_size], "layout": "NCHW", "color": "RGB"},
        "normalization": {"mean": list(IMAGENET_MEAN), "std": list(IMAGENET_STD), "scale": 1 / 255},
        "output": {
            "name": "predictions",
            "layout": "(1, cells, 4 + 1 + classes): x1 y1 x2 y2 in [0, 1], objectness logit, class logits",
        },
        "decode": {"conf_threshold": module.hparams.conf_threshold, "nms_iou": module.hparams.nms_iou},
        "val_metrics": val_metrics,
        "training_config": config_path,
        "git_commit": commit or git_commit(),
    }


def export_model(
    module,
    out: Path,
    fmt: str,
    image_size: int,
    val_metrics: dict,
    config: str | None,
    weights_dtype: torch.dtype = torch.float32,
    commit: str | None = None,
) -> Path:
    """Write ``module.model`` as ONNX (parity-checked), ``.pt2`` or a weights-only ``.ckpt`` (its
    floating-point tensors stored as ``weights_dtype``), with its model card beside it. ``commit``
    (default: now) is what the card and checkpoint record, for callers that read it before they
    started."""
    out.parent.mkdir(parents=True, exist_ok=True)
    model = module.model.cpu().eval()
    commit = commit or git_commit()
    card = model_card(module, image_size, val_metrics, config, commit)
    if fmt == "onnx":
        exported = export_onnx(model, out, (image_size, image_size))
        card["onnx_nodes"] = exported.num_nodes
    elif fmt == "ckpt":
        save_weights_checkpoint(module, out, val_metrics, weights_dtype, commit)
        card["weights_dtype"] = str(weights_dtype).removeprefix("torch.")
    else:
        program = torch.export.export(model, (torch.zeros(1, 3, image_size, image_size),))
        with atomic_output(out) as tmp:  # keeps the .pt2 suffix torch.export.save wants
            torch.export.save(program, tmp)
    write_json_atomic(out.with_name(out.name + ".json"), card)
    return out


def save_weights_checkpoint(
    module, out: Path, val_metrics: dict, weights_dtype: torch.dtype = torch.float32, commit: str | None = None
) -> Path:
    """A weights-only checkpoint (no optimizer, no teacher): what ships and what ``evaluate`` loads.

    It keeps Lightning's ``state_dict`` / ``hyper_parameters`` layout, so
    :func:`~edgenavmamba.training.module.load_detector_checkpoint` reads it like a full one.
    Floating-point tensors are stored as ``weights_dtype``; ``load_state_dict`` casts them back to
    the model's float32, so float16 halves the file at a rounding of the weights only.
    """
    from edgenavmamba.training.module import detector_hparams

    def stored(tensor: torch.Tensor) -> torch.Tensor:
        tensor = tensor.detach().cpu().clone()
        return tensor.to(weights_dtype) if tensor.is_floating_point() else tensor

    payload = {
        "state_dict": {f"model.{k}": stored(v) for k, v in module.model.state_dict().items()},
        "hyper_parameters": detector_hparams(dict(module.hparams)),
        "val_metrics": val_metrics,
        "git_commit": commit or git_commit(),
    }
    with atomic_output(out) as tmp:
        torch.save(payload, tmp)
    return out


def export_checkpoint(
    checkpoint: str | Path,
    out: str | Path,
    fmt: str = "onnx",
    image_size: int = 224,
    val_metrics: dict | None = None,
    config: str | None = None,
    weights_dtype: torch.dtype = torch.float32,
    commit: str | None = None,
) -> Path:
    """Export a DetectorModule checkpoint (``edgenav export``); the card records ``val_metrics`` and
    the training ``config`` when given."""
    from edgenavmamba.training.module import load_detector_checkpoint

    module = load_detector_checkpoint(checkpoint)
    return export_model(module, Path(out), fmt, image_size, val_metrics or {}, config, weights_dtype, commit)


def ramped_ema(averaged: Tensor, current: Tensor, num_averaged: Tensor, decay: float, warmup_steps: int) -> Tensor:
    """One EMA step whose decay ramps up with the number of updates (as Ultralytics' ModelEMA)."""
    ramp = decay * (1 - torch.exp(-num_averaged.to(averaged.dtype) / warmup_steps))  # no host sync on a GPU
    return averaged + (current - averaged) * (1 - ramp)


class WarmupEMA(WeightAveraging):
    """An EMA of the weights, updated every optimizer step, whose decay ramps up:
    ``decay * (1 - exp(-n / warmup_steps))`` after ``n`` updates.

    Lightning's ``EMAWeightAveraging`` uses a fixed decay, so early in a run its average is mostly the
    random init (at 0.998, 76% of it after 138 steps): it validates at mAP 0 for epochs and makes
    early checkpoint selection meaningless. The ramp lets the average follow the fast early weights.
    Lightning's ``WeightAveraging`` does the rest: validation and checkpoints use the average (the
    raw weights are kept as ``current_model_state``), and fit ends with the average in the model.

    Args:
        decay: the decay once warmed up.
        warmup_steps: updates over which the decay ramps up (to 63% of ``decay`` at this many).
    """

    def __init__(self, decay: float = 0.998, warmup_steps: int = 300, use_buffers: bool = True) -> None:
        if not 0 < decay < 1 or warmup_steps < 1:
            raise ValueError(f"decay must be in (0, 1) and warmup_steps at least 1, got {decay}, {warmup_steps}")
        super().__init__(use_buffers=use_buffers, avg_fn=partial(ramped_ema, decay=decay, warmup_steps=warmup_steps))


class ExportCallback(pl.Callback):
    """At the end of fit, export the best checkpoint's model to ONNX and ``torch.export`` (.pt2).

    ONNX parity with onnxruntime is checked; a failure raises and writes nothing.

    Args:
        dirpath: where to write; default: the trainer's log dir, ``export/``.
        image_size: the square input side; default: the data module's.
        formats: any of ``onnx`` and ``pt2``.
    """

    def __init__(
        self,
        dirpath: str | None = None,
        image_size: int | None = None,
        formats: list[str] = ["onnx", "pt2"],  # noqa: B006 (jsonargparse needs a literal)
    ) -> None:
        self.dirpath, self.image_size, self.formats = dirpath, image_size, list(formats)

    def on_fit_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        log_dir = trainer.log_dir  # a collective under DDP: every rank must ask
        if trainer.fast_dev_run or not trainer.is_global_zero:
            return
        out = Path(self.dirpath or Path(log_dir or ".") / "export")
        out.mkdir(parents=True, exist_ok=True)
        best = getattr(trainer.checkpoint_callback, "best_model_path", "") if trainer.checkpoint_callback else ""
        if best:
            from edgenavmamba.training.module import load_checkpoint_file

            state = load_checkpoint_file(best)["state_dict"]
            pl_module.model.load_state_dict({k[6:]: v for k, v in state.items() if k.startswith("model.")})
        size = self.image_size or getattr(trainer.datamodule, "image_size", 224)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
        if trainer.checkpoint_callback is not None and trainer.checkpoint_callback.best_model_score is not None:
            metrics["best/" + str(trainer.checkpoint_callback.monitor)] = float(
                trainer.checkpoint_callback.best_model_score
            )
        config = str(Path(log_dir or ".") / "config.yaml")
        for fmt in self.formats:
            export_model(pl_module, out / f"{pl_module.hparams.model}.{fmt}", fmt, size, metrics, config)
