"""Drop what a deployed ONNX file does not need (``onnx_ir`` passes; no torch).

The torch exporter stores a stack trace, the module path and the FX node on every node (about
40% of the student's file, with our source paths), and writes one copy of a constant per use;
the quantizer adds its own copies. With ``shorten``, intermediate values also get short names and
lose their recorded types and shapes (onnxruntime infers them; the int8 quantizer needs them, so
the fp32 export keeps them); inputs, outputs and weights keep their names.
"""

from __future__ import annotations

import os


def slim_model(model, shorten: bool = False) -> None:
    """Strip metadata and doc strings, merge identical initializers (and ``shorten``); in place."""
    from onnx_ir.passes.common import ClearMetadataAndDocStringPass, DeduplicateInitializersPass

    ClearMetadataAndDocStringPass()(model)
    DeduplicateInitializersPass(size_limit=1 << 24)(model)
    if not shorten:
        return
    graph_outputs = set(model.graph.outputs)
    count = 0
    for node in model.graph:
        node.name = None
        for value in node.outputs:
            if value not in graph_outputs and value.name:
                value.name, value.shape, value.type = f"{count:x}", None, None
                count += 1
    for value in model.graph.initializers.values():  # the tensor itself records dtype and dims
        value.shape, value.type = None, None


def slim_file(path: str | os.PathLike, shorten: bool = True) -> bool:
    """:func:`slim_model` on a file, rewritten in place; False (file untouched) without ``onnx_ir``."""
    try:
        import onnx_ir
    except ImportError:  # an optional size saving, not needed to run the model
        return False
    model = onnx_ir.load(os.fspath(path))
    slim_model(model, shorten)
    onnx_ir.save(model, os.fspath(path))
    return True
