"""Box providers for the state wrapper: a detector turns each frame into the best box per class."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from edgenavmamba.edge.detector import OnnxDetector, best_box_per_class
from edgenavmamba.errors import EdgeNavError

#: The exported detector through onnxruntime (no torch): the edge runtime's detector, which is
#: also a box provider. It reads input size, normalisation and thresholds from the model card.
OnnxBoxes = OnnxDetector

__all__ = ["CheckpointBoxes", "OnnxBoxes", "best_box_per_class", "make_provider"]


class CheckpointBoxes:
    """A detector checkpoint from ``edgenav fit`` in torch: the same decoding as :class:`OnnxBoxes`."""

    def __init__(self, path: str | Path, image_size: int = 224, conf_threshold: float = 0.25) -> None:
        from edgenavmamba.training.module import load_detector_checkpoint

        self.module = load_detector_checkpoint(path)
        self.size, self.conf = image_size, conf_threshold

    def __call__(self, image: np.ndarray, info: dict) -> np.ndarray:
        import cv2
        import torch

        from edgenavmamba.data.datamodule import to_model_input

        if image.shape[:2] != (self.size, self.size):
            image = cv2.resize(image, (self.size, self.size), interpolation=cv2.INTER_AREA)
        with torch.no_grad():
            predictions = self.module.model(to_model_input(image)[None])[0].numpy()
        return best_box_per_class(predictions, len(self.module.class_names), self.conf)


def make_provider(spec: str, noise_std: float = 0.0, dropout: float = 0.0):
    """``oracle``, ``onnx:PATH`` or ``ckpt:PATH``."""
    from edgenavmamba.envs.navigation import OracleBoxes

    if spec == "oracle":
        return OracleBoxes(noise_std=noise_std, dropout=dropout)
    if spec.startswith("onnx:"):
        detector = OnnxBoxes(spec[5:])
        return _check_classes(detector, spec[5:], detector.classes)
    if spec.startswith("ckpt:"):
        detector = CheckpointBoxes(spec[5:])
        return _check_classes(detector, spec[5:], detector.module.class_names)
    raise EdgeNavError(f"unknown detector {spec!r}; use oracle, onnx:PATH (from edgenav export) or ckpt:PATH")


def _check_classes(detector, path: str, classes) -> object:
    """The state has one slot per class in the env's order: a detector must detect exactly those."""
    from edgenavmamba.envs.scene import CLASS_NAMES

    classes = [str(c) for c in classes]
    if tuple(classes) != tuple(CLASS_NAMES):
        # A foreign head's hundreds of names would bury the message: the first few and the count.
        shown = ", ".join(classes[:5]) + (f", ... ({len(classes)} classes)" if len(classes) > 5 else "")
        raise EdgeNavError(
            f"{path}: detects {shown}; the navigation state needs {', '.join(CLASS_NAMES)} "
            "in that order: use a detector trained on the shapes dataset (edgenav dataset generate)"
        )
    return detector
