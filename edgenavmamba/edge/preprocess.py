"""Image preprocessing for an exported detector: resize and normalise as its model card says.

The card beside ``model.onnx`` (``model.onnx.json``, written by ``edgenav export``) gives the input
shape (``input.shape``, NCHW, RGB) and the normalisation (``normalization.mean / std / scale``):
``x = (pixel * scale - mean) / std`` per channel. Without a card, the ONNX input's shape and
ImageNet's mean and std are used, with a :class:`MissingModelCardWarning`.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from edgenavmamba.errors import InputShapeError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class MissingModelCardWarning(UserWarning):
    """An ONNX detector without its model card: normalisation is assumed, not known."""


@dataclass(frozen=True)
class Preprocess:
    """RGB ``uint8`` image of any size -> ``(1, 3, height, width)`` float32 model input.

    Resizing uses ``cv2.INTER_AREA``, as training and the torch providers do; an image already at
    the model's size is not resampled.
    """

    width: int
    height: int
    mean: tuple[float, float, float] = IMAGENET_MEAN
    std: tuple[float, float, float] = IMAGENET_STD
    scale: float = 1 / 255

    def __post_init__(self) -> None:
        # (pixel - mean / scale) / (std / scale): the same arithmetic as training's to_model_input.
        object.__setattr__(self, "_offset", np.asarray(self.mean, np.float32) * np.float32(1 / self.scale))
        object.__setattr__(self, "_divisor", np.asarray(self.std, np.float32) * np.float32(1 / self.scale))

    @property
    def size(self) -> tuple[int, int]:
        """``(width, height)``, OpenCV's order."""
        return self.width, self.height

    def resize(self, image: np.ndarray) -> np.ndarray:
        """``image`` at the model's size (unchanged if it already is)."""
        import cv2

        if image.ndim != 3 or image.shape[2] != 3:
            raise InputShapeError(f"expected an RGB image of shape (height, width, 3), got {image.shape}")
        if image.shape[1::-1] == self.size:
            return image
        return cv2.resize(image, self.size, interpolation=cv2.INTER_AREA)

    def __call__(self, image: np.ndarray) -> np.ndarray:
        resized = self.resize(image)
        x = (resized.astype(np.float32) - self._offset) / self._divisor
        return np.ascontiguousarray(x.transpose(2, 0, 1)[None])

    @classmethod
    def from_card(cls, card: dict[str, Any] | None, input_shape: list[int], model: str | Path = "model") -> Preprocess:
        """From a model card, checked against the ONNX input ``(1, 3, H, W)``; see the module docstring."""
        height, width = int(input_shape[2]), int(input_shape[3])
        if card is None:
            warnings.warn(
                f"{model}: no model card ({Path(model).name}.json) beside it; assuming input {width}x{height} RGB "
                "and ImageNet mean / std (export with edgenav export to get a card)",
                MissingModelCardWarning,
                stacklevel=3,
            )
            return cls(width, height)
        shape = card.get("input", {}).get("shape")
        if shape is not None and list(shape)[1:] != [3, height, width]:
            raise InputShapeError(
                f"{model}: its model card says input {list(shape)} but the graph takes {list(input_shape)}; "
                "export the model and its card again"
            )
        norm = card.get("normalization", {})
        return cls(
            width,
            height,
            tuple(float(v) for v in norm.get("mean", IMAGENET_MEAN)),
            tuple(float(v) for v in norm.get("std", IMAGENET_STD)),
            float(norm.get("scale", 1 / 255)),
        )
