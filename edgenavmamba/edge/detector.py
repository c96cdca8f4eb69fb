"""The exported detector through onnxruntime: an RGB frame -> the best box of each class.

The detector's output is ``(1, cells, 4 + 1 + classes)``: ``x1 y1 x2 y2`` in [0, 1], an objectness
logit and class logits per cell (see the model card's ``output``). Navigation needs one box per
class (:func:`best_box_per_class`): the cell with the highest ``sigmoid(objectness) * class
probability`` among the cells whose most likely class it is, if that score reaches the confidence
threshold; zeros otherwise. The torch providers in :mod:`edgenavmamba.navigation.providers` use the
same function.
"""

from __future__ import annotations

import os
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from edgenavmamba.edge.preprocess import Preprocess
from edgenavmamba.edge.session import describe, load_card, load_session
from edgenavmamba.edge.state import CLASS_NAMES
from edgenavmamba.errors import InputShapeError

#: The paper's confidence threshold, used when the model card gives none.
CONF_THRESHOLD = 0.25
EXPORT_HINT = "export one with edgenav export --weights CKPT --out FILE.onnx (see edgenav export --help)"
#: The head predicts on the stride-8 grid (28 x 28 cells at 224 x 224), or the stride-4 one: the
#: models' ``HEAD_STRIDES``, restated here because the edge runtime does not import torch.
GRID_STRIDES = (8, 4)


def check_output_layout(
    path: str | os.PathLike,
    shape: Sequence[int | str | None],
    input_hw: tuple[int, int],
    num_classes: int,
    got: str | None = None,
) -> None:
    """An :class:`~edgenavmamba.errors.InputShapeError` naming ``path`` unless ``shape`` is
    ``(1, cells, 4 + 1 + num_classes)`` with one cell per stride-8 (or stride-4) cell of an
    ``input_hw`` input.

    Dynamic (non-integer) dimensions pass; ``got`` describes the output in the message (default
    ``shape``). A foreign detector (another head, another layout) fails here instead of deep in
    decoding.
    """
    height, width = input_hw
    layouts = [(1, (height // s) * (width // s), 5 + num_classes) for s in GRID_STRIDES]
    expected = layouts[0]
    dims = list(shape)
    fits = len(dims) == 3 and any(
        all(not isinstance(d, int) or d == e for d, e in zip(dims, layout, strict=True)) for layout in layouts
    )
    if not fits or num_classes < 1:
        raise InputShapeError(
            f"{path}: a detector for {num_classes} classes gives one output {expected} at a {height}x{width} "
            f"input (x1 y1 x2 y2, objectness and {num_classes} class logits per cell of the stride-8 "
            f"grid; {layouts[1][1]} cells at stride 4), this graph gives {got or dims}; {EXPORT_HINT}"
        )


def best_box_per_class(predictions: np.ndarray, num_classes: int, conf_threshold: float) -> np.ndarray:
    """``(cells, 4 + 1 + classes)`` predictions -> ``(classes, 4)``: per class its best-scoring
    box above the threshold (score = sigmoid(obj) * class probability), zeros where none (also
    where no cell's most likely class is this one, whatever the threshold)."""
    obj = 1 / (1 + np.exp(-predictions[:, 4]))
    logits = predictions[:, 5:]
    probs = np.exp(logits - logits.max(1, keepdims=True))
    probs /= probs.sum(1, keepdims=True)
    state = np.zeros((num_classes, 4), np.float32)
    for class_id in range(num_classes):
        scores = obj * probs[:, class_id] * (probs.argmax(1) == class_id)
        best = int(scores.argmax())
        if scores[best] >= conf_threshold and scores[best] > 0:
            state[class_id] = np.clip(predictions[best, :4], 0.0, 1.0)
    return state


class OnnxDetector:
    """An exported detector (``.onnx``) run by onnxruntime on the CPU; no torch.

    Reads the input size, normalisation, class names and confidence threshold from the model card
    beside the file when there is one (see :mod:`edgenavmamba.edge.preprocess`). The graph is
    checked on load: one input ``(1, 3, H, W)`` at a fixed size and one output
    ``(1, cells, 5 + classes)``, a cell per stride-8 (or stride-4) cell (:func:`check_output_layout`); anything
    else is an :class:`~edgenavmamba.errors.InputShapeError` naming the file.

    Args:
        path: the ``.onnx`` file.
        num_classes: default: the card's class list, else the output's width minus 5.
        conf_threshold: default: the card's ``decode.conf_threshold``, else 0.25.
        threads: onnxruntime intra-op threads (0 = all cores).

    Calling the detector as ``detector(image, info)`` gives the boxes, so it is also a box provider
    for :class:`~edgenavmamba.envs.navigation.BoxStateWrapper` (``info`` is ignored).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        num_classes: int | None = None,
        conf_threshold: float | None = None,
        threads: int = 1,
    ) -> None:
        self.path = path = Path(path)
        self.session = load_session(path, "ONNX detector", EXPORT_HINT, threads)
        self.card = load_card(path)
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        shape = list(inputs[0].shape) if len(inputs) == 1 else []
        if len(shape) != 4 or shape[1] != 3 or not all(isinstance(d, int) and d > 0 for d in shape[2:]):
            raise InputShapeError(
                f"{path}: a detector takes one input (1, 3, height, width) at a fixed size, this graph takes "
                f"{describe(inputs)}; {EXPORT_HINT}"
            )
        self.input_name = inputs[0].name
        out_shape = list(outputs[0].shape) if len(outputs) == 1 else []
        width = out_shape[-1] if len(out_shape) == 3 else None
        card_classes = list((self.card or {}).get("classes") or [])
        if num_classes is None:
            num_classes = len(card_classes) or (width - 5 if isinstance(width, int) else len(CLASS_NAMES))
        check_output_layout(path, out_shape, (shape[2], shape[3]), num_classes, got=describe(outputs))
        self.num_classes = num_classes
        if len(card_classes) == num_classes:
            self.classes = tuple(str(c) for c in card_classes)
        elif num_classes == len(CLASS_NAMES):
            self.classes = CLASS_NAMES
        else:
            self.classes = tuple(f"class{i}" for i in range(num_classes))
        if conf_threshold is None:
            conf_threshold = (self.card or {}).get("decode", {}).get("conf_threshold")
        self.conf = float(CONF_THRESHOLD if conf_threshold is None else conf_threshold)
        self.preprocess = Preprocess.from_card(self.card, shape, path)
        self.precision = str((self.card or {}).get("precision", "fp32"))

    @property
    def size(self) -> tuple[int, int]:
        """The model's input ``(width, height)``."""
        return self.preprocess.size

    def predict(self, image: np.ndarray) -> np.ndarray:
        """Raw predictions ``(cells, 5 + classes)`` for one RGB ``uint8`` image of any size."""
        return self.run(self.preprocess(image))

    def run(self, x: np.ndarray) -> np.ndarray:
        """Raw predictions for an already preprocessed ``(1, 3, H, W)`` input."""
        predictions = self.session.run(None, {self.input_name: x})[0]
        if predictions.ndim != 3 or predictions.shape[-1] != 5 + self.num_classes:
            raise InputShapeError(
                f"{self.path}: expected predictions (1, cells, {5 + self.num_classes}), got {predictions.shape}; "
                f"{EXPORT_HINT}"
            )
        return predictions[0]

    def boxes(self, image: np.ndarray) -> np.ndarray:
        """``(classes, 4)`` best box per class, normalised ``x1 y1 x2 y2``, zeros where none."""
        return best_box_per_class(self.predict(image), self.num_classes, self.conf)

    def timed_boxes(self, image: np.ndarray) -> tuple[np.ndarray, dict[str, float]]:
        """:meth:`boxes` with the milliseconds spent in preprocessing, inference and decoding."""
        t0 = time.perf_counter()
        x = self.preprocess(image)
        t1 = time.perf_counter()
        predictions = self.run(x)
        t2 = time.perf_counter()
        boxes = best_box_per_class(predictions, self.num_classes, self.conf)
        t3 = time.perf_counter()
        return boxes, {"preprocess": (t1 - t0) * 1e3, "detector": (t2 - t1) * 1e3, "decode": (t3 - t2) * 1e3}

    def __call__(self, image: np.ndarray, info: dict | None = None) -> np.ndarray:
        return self.boxes(image)
