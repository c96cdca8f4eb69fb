"""Drop what a deployed ONNX file does not need (``onnx_ir`` passes; no torch).

The torch exporter stores a stack trace, the module path and the FX node on every node (about
40% of the student's file, with our source paths), and writes one copy of a constant per use;
the quantizer adds its own copies, and its pre-processing widens the scan's int32 gather indices
back to int64 (a tenth of the int8 student's file). With ``shorten``, intermediate values also get short names and
lose their recorded types and shapes (onnxruntime infers them; the int8 quantizer needs them, so
the fp32 export keeps them); inputs, outputs and weights keep their names. With ``compact`` (the
int8 file), big constants are stored narrower and cast back, a cast that onnxruntime folds away
when it loads the model (:func:`compact_constants`).
"""

from __future__ import annotations

import os


def narrow_gather_indices(model) -> int:
    """Store int64 initializers that only ever serve as ``Gather`` indices as int32 (Gather takes
    either); returns how many were narrowed. Shape inputs and the like stay int64."""
    import numpy as np
    import onnx_ir as ir

    narrowed = 0
    for value in model.graph.initializers.values():
        if value.dtype != ir.DataType.INT64 or value.const_value is None:
            continue
        uses = list(value.uses())
        if not uses or any(node.op_type != "Gather" or node.domain != "" or index != 1 for node, index in uses):
            continue
        array = value.const_value.numpy()
        if array.size and (array.min() < np.iinfo(np.int32).min or array.max() > np.iinfo(np.int32).max):
            continue
        value.const_value = ir.tensor(array.astype(np.int32), name=value.name)
        value.dtype = ir.DataType.INT32
        narrowed += 1
    return narrowed


#: Constants with fewer elements are not worth a Cast node.
MIN_COMPACT_ELEMENTS = 1024
_QDQ_OPS = ("QuantizeLinear", "DequantizeLinear")


def compact_constants(model, min_elements: int = MIN_COMPACT_ELEMENTS) -> int:
    """Store big constants in a narrower type, each followed by a ``Cast`` back; returns how many.

    * Gather indices that fit go to int16 (exact).
    * float32 weights outside quantize / dequantize pairs (the layers an int8 model keeps float)
      go to float16: a relative rounding of at most 2^-11, small beside int8's own.

    onnxruntime folds each Cast into a constant when it loads the model, so inference runs as
    before and only the file shrinks.
    """
    import numpy as np
    import onnx_ir as ir

    first = next(iter(model.graph), None)
    compacted = 0
    for value in list(model.graph.initializers.values()):
        uses = list(value.uses())
        if value.const_value is None or not uses or value.is_graph_output():
            continue
        array = value.const_value.numpy()
        if array.size < min_elements:
            continue
        only_indices = all(node.op_type == "Gather" and index == 1 for node, index in uses)
        if value.dtype in (ir.DataType.INT32, ir.DataType.INT64) and only_indices:
            if array.min() < np.iinfo(np.int16).min or array.max() > np.iinfo(np.int16).max:
                continue
            narrow = array.astype(np.int16)
        elif value.dtype == ir.DataType.FLOAT and not any(n.op_type in _QDQ_OPS for n, _ in uses):
            narrow = array.astype(np.float16)
        else:
            continue
        stored = ir.Value(name=f"{value.name}_stored", const_value=ir.tensor(narrow))
        model.graph.register_initializer(stored)
        cast = ir.node("Cast", inputs=[stored], attributes={"to": value.dtype})
        if first is None:
            model.graph.append(cast)
        else:
            model.graph.insert_before(first, cast)
        value.replace_all_uses_with(cast.outputs[0])
        model.graph.initializers.pop(value.name)
        compacted += 1
    return compacted


def slim_model(model, shorten: bool = False, compact: bool = False) -> None:
    """Strip metadata and doc strings, merge identical initializers, narrow gather indices to
    int32 (and ``shorten``, ``compact``); in place."""
    from onnx_ir.passes.common import ClearMetadataAndDocStringPass, DeduplicateInitializersPass

    ClearMetadataAndDocStringPass()(model)
    DeduplicateInitializersPass(size_limit=1 << 24)(model)
    narrow_gather_indices(model)
    if compact:
        compact_constants(model)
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


def slim_file(path: str | os.PathLike, shorten: bool = True, compact: bool = False) -> bool:
    """:func:`slim_model` on a file, rewritten in place; False (file untouched) without ``onnx_ir``."""
    try:
        import onnx_ir
    except ImportError:  # an optional size saving, not needed to run the model
        return False
    model = onnx_ir.load(os.fspath(path))
    slim_model(model, shorten, compact)
    onnx_ir.save(model, os.fspath(path))
    return True
