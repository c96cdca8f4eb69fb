"""Drop what a deployed ONNX file does not need (``onnx_ir`` passes; no torch).

The torch exporter stores a stack trace, the module path and the FX node on every node (about
40% of the student's file, with our source paths), and writes one copy of a constant per use;
the quantizer adds its own copies, and its pre-processing widens the scan's int32 gather indices
back to int64 (a tenth of the int8 student's file). With ``shorten``, intermediate values also get short names and
lose their recorded types and shapes (onnxruntime infers them; the int8 quantizer needs them, so
the fp32 export keeps them); inputs, outputs and weights keep their names. With ``compact`` (the
int8 file), constants are stored narrower and rebuilt by ops that onnxruntime folds away when it
loads the model (:func:`compact_constants`), and weights get short names too.
"""

from __future__ import annotations

import os


def _fits(array, dtype) -> bool:
    """Whether every value of an integer ``array`` is representable in ``dtype``."""
    import numpy as np

    info = np.iinfo(dtype)
    return array.size == 0 or (array.min() >= info.min and array.max() <= info.max)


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
        if not _fits(array, np.int32):
            continue
        value.const_value = ir.tensor(array.astype(np.int32), name=value.name)
        value.dtype = ir.DataType.INT32
        narrowed += 1
    return narrowed


#: Constants with fewer elements are not worth a Cast node.
MIN_COMPACT_ELEMENTS = 64
_QDQ_OPS = ("QuantizeLinear", "DequantizeLinear")
#: Ops whose input 1 is a weight with its output channels on ``_OUTPUT_AXIS``.
_OUTPUT_AXIS = {"Conv": 0, "MatMul": -1}
WEIGHT_STORAGE = ("float16", "int8")


def _only_weight_of(uses) -> str | None:
    """The op type when every use is as the weight (input 1) of one kind of Conv / MatMul."""
    op_types = {node.op_type for node, _ in uses}
    if len(op_types) != 1 or any(index != 1 or node.domain != "" for node, index in uses):
        return None
    (op_type,) = op_types
    return op_type if op_type in _OUTPUT_AXIS else None


def _int8_per_channel(array, axis: int):
    """Symmetric int8 with one scale per output channel, ``array ~ q * scale``; the scale in
    float16 where that loses nothing that matters (below 1e-3 relative), else float32."""
    import numpy as np

    reduce_axes = tuple(i for i in range(array.ndim) if i != axis % array.ndim)
    scale = np.abs(array).max(axis=reduce_axes, keepdims=True) / 127.0
    scale = np.where(scale > 0, scale, 1.0).astype(np.float32)
    half = scale.astype(np.float16)
    if np.all(np.abs(half.astype(np.float32) - scale) <= 1e-3 * scale):
        scale = half
    q = np.clip(np.round(array / scale.astype(np.float32)), -127, 127).astype(np.int8)
    return q, scale


def separable_view(array) -> tuple[tuple[int, int, int], object, object] | None:
    """The smallest exact split of an integer array into two broadcast terms, or None.

    Looks for a view ``(A, B, C)`` of the flattened array and terms ``P``, ``Q`` (each with one
    axis of size 1) with ``array == P + Q``. Index tables built from strides (the scan's
    direction orders) split this way: the student's two largest, 12,544 entries each, into 448 and 1,344.
    """
    import numpy as np

    flat = array.reshape(-1).astype(np.int64)
    n = flat.size
    best, best_size = None, n // 4  # not worth the extra nodes unless it saves three quarters
    for a in (d for d in range(2, n) if n % d == 0):
        for b in (d for d in range(2, n // a) if (n // a) % d == 0):
            x = flat.reshape(a, b, n // (a * b))
            for p, q in (
                (x[:, :, :1], x[:1] - x[:1, :, :1]),  # P[a, b] + Q[b, c]
                (x[:, :, :1], x[:, :1] - x[:, :1, :1]),  # P[a, b] + Q[a, c]
                (x[:, :1], x[:1] - x[:1, :1]),  # P[a, c] + Q[b, c]
            ):
                if p.size + q.size < best_size and np.array_equal(p + q, x):
                    best, best_size = (x.shape, p, q), p.size + q.size
    return best


def _int_storage(array):
    import numpy as np

    return array.astype(np.int16 if _fits(array, np.int16) else np.int32)


class _ConstantBuilder:
    """Adds initializers under short names (in a deployment file names are bytes and nothing
    else) and nodes ahead of the graph's first node."""

    def __init__(self, model) -> None:
        self.model = model
        self.first = next(iter(model.graph), None)
        self.count = 0

    def constant(self, array):
        import onnx_ir as ir

        while (name := f"k{self.count:x}") in self.model.graph.initializers:
            self.count += 1
        self.count += 1
        value = ir.Value(name=name, const_value=ir.tensor(array))
        self.model.graph.register_initializer(value)
        return value

    def node(self, op_type: str, inputs: list, **attributes):
        import onnx_ir as ir

        node = ir.node(op_type, inputs=inputs, attributes=attributes)
        if self.first is None:
            self.model.graph.append(node)
        else:
            self.model.graph.insert_before(self.first, node)
        return node.outputs[0]

    def cast(self, value, to):
        return value if value.dtype == to else self.node("Cast", [value], to=to)


def compact_constants(model, min_elements: int = MIN_COMPACT_ELEMENTS, weights: str = "float16") -> int:
    """Store constants narrower, each rebuilt by ops on constants, which onnxruntime folds away when
    it loads the model; returns how many. Inference runs as before; only the file shrinks.

    * Gather indices: index tables that split into two broadcast terms (:func:`separable_view`)
      are stored as the two terms and an ``Add``; others that fit go to int16. Both exact.
    * float32 constants outside quantize / dequantize pairs (the layers an int8 model keeps
      float): with ``weights="int8"``, the weights of Conv and MatMul go to symmetric int8 with
      one scale per output channel, behind ``Cast`` and ``Mul`` (weight-only quantization: those
      layers still compute in float). Everything else, and every weight with
      ``weights="float16"``, goes to float16 behind a ``Cast`` (relative rounding at most 2^-11).
    """
    import numpy as np
    import onnx_ir as ir

    if weights not in WEIGHT_STORAGE:
        raise ValueError(f"weights must be one of {WEIGHT_STORAGE}, got {weights!r}")
    build = _ConstantBuilder(model)
    compacted = 0
    for value in list(model.graph.initializers.values()):
        uses = list(value.uses())
        if value.const_value is None or not uses or value.is_graph_output():
            continue
        array = value.const_value.numpy()
        if array.size < min_elements:
            continue
        if value.dtype in (ir.DataType.INT32, ir.DataType.INT64):
            if not all(node.op_type == "Gather" and index == 1 for node, index in uses):
                continue
            split = separable_view(array)
            if split is not None:
                terms = [build.cast(build.constant(_int_storage(t)), ir.DataType.INT32) for t in split[1:]]
                total = build.node("Add", terms)  # in int32: onnxruntime's Add has no int16 kernel
                shape = build.constant(np.array(array.shape, dtype=np.int64))
                rebuilt = build.cast(build.node("Reshape", [total, shape]), value.dtype)
            elif _fits(array, np.int16):
                rebuilt = build.cast(build.constant(array.astype(np.int16)), value.dtype)
            else:
                continue
        elif value.dtype == ir.DataType.FLOAT and not any(n.op_type in _QDQ_OPS for n, _ in uses):
            op_type = _only_weight_of(uses)
            if weights == "int8" and op_type is not None and array.ndim >= 2:
                q, scale = _int8_per_channel(array, _OUTPUT_AXIS[op_type])
                stored = [build.cast(build.constant(t), ir.DataType.FLOAT) for t in (q, scale)]
                rebuilt = build.node("Mul", stored)
            else:
                rebuilt = build.cast(build.constant(array.astype(np.float16)), ir.DataType.FLOAT)
        else:
            continue
        value.replace_all_uses_with(rebuilt)
        model.graph.initializers.pop(value.name)
        compacted += 1
    return compacted


def slim_model(model, shorten: bool = False, compact: bool = False, weights: str = "float16") -> None:
    """Strip metadata and doc strings, merge identical initializers, narrow gather indices to
    int32 (and ``shorten``, ``compact`` with float ``weights`` stored as float16 or int8); in place."""
    from onnx_ir.passes.common import ClearMetadataAndDocStringPass, DeduplicateInitializersPass

    ClearMetadataAndDocStringPass()(model)
    DeduplicateInitializersPass(size_limit=1 << 24)(model)
    narrow_gather_indices(model)
    if compact:
        compact_constants(model, weights=weights)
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
    if compact:  # a deployment file: weight names go too (the quantizer's are long, and used twice)
        initializers = list(model.graph.initializers.values())
        model.graph.initializers.clear()
        for index, value in enumerate(initializers):
            if not value.is_graph_input():
                value.name = f"w{index:x}"
            model.graph.register_initializer(value)


def slim_file(path: str | os.PathLike, shorten: bool = True, compact: bool = False, weights: str = "float16") -> bool:
    """:func:`slim_model` on a file, rewritten in place; False (file untouched) without ``onnx_ir``."""
    try:
        import onnx_ir
    except ImportError:  # an optional size saving, not needed to run the model
        return False
    model = onnx_ir.load(os.fspath(path))
    slim_model(model, shorten, compact, weights)
    onnx_ir.save(model, os.fspath(path))
    return True
