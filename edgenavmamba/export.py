"""Export a detector to ONNX and check it against torch with onnxruntime."""

from __future__ import annotations

import contextlib
import io
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from edgenavmamba.edge.session import INPUT_NAME, OUTPUT_NAME, onnx_session
from edgenavmamba.edge.slim import slim_model
from edgenavmamba.errors import EdgeNavError

__all__ = ["INPUT_NAME", "ONNX_OPSET", "OUTPUT_NAME", "ExportParityError", "OnnxExport", "export_onnx", "onnx_session"]

ONNX_OPSET = 18


class ExportParityError(EdgeNavError):
    """The exported graph disagrees with torch beyond tolerance."""


@dataclass(frozen=True)
class OnnxExport:
    path: Path
    num_nodes: int
    max_abs_diff: float


def export_onnx(
    model: nn.Module,
    path: str | os.PathLike,
    input_size: tuple[int, int] = (224, 224),
    atol: float = 1e-4,
    seed: int = 0,
) -> OnnxExport:
    """Export ``model`` at batch 1 with input ``images``; check parity with onnxruntime.

    The file is written next to ``path`` and moved into place only after the parity check
    passes, so a failed export never replaces a good file.
    """
    import onnx

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval()
    image = torch.randn(1, 3, *input_size, generator=torch.Generator().manual_seed(seed))
    fd, tmp_name = tempfile.mkstemp(suffix=".onnx", dir=path.parent)
    os.fchmod(fd, 0o644)  # mkstemp's 0600 would follow the file into the package
    os.close(fd)
    tmp = Path(tmp_name)
    try:
        with contextlib.redirect_stdout(io.StringIO()), torch.no_grad():
            program = torch.onnx.export(
                model,
                (image,),
                input_names=[INPUT_NAME],
                output_names=[OUTPUT_NAME],
                opset_version=ONNX_OPSET,
                dynamo=True,
                verbose=False,
            )
            expected = model(image).numpy()
        slim_model(program.model)
        program.save(tmp, external_data=False)
        got = onnx_session(tmp).run(None, {INPUT_NAME: image.numpy()})[0]
        max_abs_diff = float(np.abs(got - expected).max())
        if not max_abs_diff <= atol:
            raise ExportParityError(
                f"ONNX export of {type(model).__name__} disagrees with torch: "
                f"max |diff| {max_abs_diff:.2e} > {atol:g}; {path} was not written"
            )
        num_nodes = len(onnx.load(str(tmp)).graph.node)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return OnnxExport(path=path, num_nodes=num_nodes, max_abs_diff=max_abs_diff)
