"""onnxruntime sessions and model cards, with one-line errors for files that cannot be used."""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from edgenavmamba.errors import EdgeNavError, InputShapeError

#: Input and output names of an exported detector (``edgenav export``).
INPUT_NAME = "images"
OUTPUT_NAME = "predictions"


def card_path(model: str | os.PathLike) -> Path:
    """Where the model card of ``model`` lives: ``<model>.json`` beside it (``x.onnx`` -> ``x.onnx.json``)."""
    model = Path(model)
    return model.with_name(model.name + ".json")


def load_card(model: str | os.PathLike) -> dict[str, Any] | None:
    """The model card beside ``model``, or None if there is none."""
    path = card_path(model)
    if not path.is_file():
        return None
    try:
        card = json.loads(path.read_text())
    except (OSError, ValueError) as error:
        raise EdgeNavError(f"{path}: unreadable model card ({error}); export the model again") from error
    if not isinstance(card, dict):
        raise EdgeNavError(f"{path}: a model card must be a JSON object; export the model again")
    return card


def onnx_session(path: str | os.PathLike, threads: int = 1, allow_spinning: bool = True):
    """An onnxruntime CPU session with ``threads`` intra-op threads (0 = all cores).

    ``allow_spinning=False`` makes idle pool threads sleep instead of spinning, so that the process's
    CPU time counts only the work of each call (benchmarks time several sessions in turn).
    """
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.log_severity_level = 3
    if not allow_spinning:
        options.add_session_config_entry("session.intra_op.allow_spinning", "0")
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def load_session(path: str | os.PathLike, what: str, hint: str, threads: int = 1, allow_spinning: bool = True):
    """:func:`onnx_session`, or an :class:`EdgeNavError` naming ``path`` and saying what to do (``hint``)."""
    path = Path(path)
    if not path.is_file():
        raise EdgeNavError(f"{path}: no such {what}; {hint}")
    try:
        return onnx_session(path, threads, allow_spinning)
    except Exception as error:  # onnxruntime raises its own types for unreadable graphs
        raise EdgeNavError(f"{path}: onnxruntime cannot load this {what} ({type(error).__name__}); {hint}") from error


def describe(values) -> str:
    """``[(name, shape), ...]`` of session inputs or outputs, for error messages."""
    return str([(v.name, list(v.shape)) for v in values])


def static_dims(shape, path: Path, what: str) -> list[int]:
    """``shape`` with every dimension a fixed integer, else an :class:`InputShapeError`."""
    if not all(isinstance(d, int) and d > 0 for d in shape):
        raise InputShapeError(f"{path}: the {what} has dynamic dimensions {list(shape)}; export it at a fixed size")
    return [int(d) for d in shape]
