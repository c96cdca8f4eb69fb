"""Box providers for the state wrapper: a detector turns each frame into the best box per class."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from edgenavmamba.errors import EdgeNavError

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)


class OnnxBoxes:
    """The exported detector through onnxruntime (no torch): per class the highest-scoring box.

    Reads the input size, normalisation and thresholds from the model card beside the file when
    there is one; otherwise 224, ImageNet mean / std and confidence 0.25.
    """

    def __init__(self, path: str | Path, num_classes: int = 3, conf_threshold: float | None = None) -> None:
        import onnxruntime as ort

        path = Path(path)
        if not path.is_file():
            raise EdgeNavError(f"{path}: no such ONNX detector; export one with edgenav export")
        card_path = path.with_name(path.name + ".json")
        card = json.loads(card_path.read_text()) if card_path.exists() else {}
        norm = card.get("normalization", {})
        self.mean = np.asarray(norm.get("mean", IMAGENET_MEAN), np.float32)
        self.std = np.asarray(norm.get("std", IMAGENET_STD), np.float32)
        self.conf = conf_threshold if conf_threshold is not None else card.get("decode", {}).get("conf_threshold", 0.25)
        options = ort.SessionOptions()
        options.intra_op_num_threads = 1
        self.session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        shape = self.session.get_inputs()[0].shape
        self.size = (int(shape[3]), int(shape[2]))
        self.num_classes = num_classes

    def __call__(self, image: np.ndarray, info: dict) -> np.ndarray:
        import cv2

        if image.shape[1::-1] != self.size:
            image = cv2.resize(image, self.size, interpolation=cv2.INTER_AREA)
        x = ((image.astype(np.float32) / 255 - self.mean) / self.std).transpose(2, 0, 1)[None]
        predictions = self.session.run(None, {"images": np.ascontiguousarray(x)})[0][0]
        return best_box_per_class(predictions, self.num_classes, self.conf)


def best_box_per_class(predictions: np.ndarray, num_classes: int, conf_threshold: float) -> np.ndarray:
    """``(cells, 4 + 1 + classes)`` predictions -> ``(classes, 4)``: per class its best-scoring
    box above the threshold (score = sigmoid(obj) * class probability), zeros where none."""
    obj = 1 / (1 + np.exp(-predictions[:, 4]))
    logits = predictions[:, 5:]
    probs = np.exp(logits - logits.max(1, keepdims=True))
    probs /= probs.sum(1, keepdims=True)
    state = np.zeros((num_classes, 4), np.float32)
    for class_id in range(num_classes):
        scores = obj * probs[:, class_id] * (probs.argmax(1) == class_id)
        best = int(scores.argmax())
        if scores[best] >= conf_threshold:
            state[class_id] = np.clip(predictions[best, :4], 0.0, 1.0)
    return state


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
        return OnnxBoxes(spec[5:])
    if spec.startswith("ckpt:"):
        return CheckpointBoxes(spec[5:])
    raise EdgeNavError(f"unknown detector {spec!r}; use oracle, onnx:PATH (from edgenav export) or ckpt:PATH")
