"""int8 static quantization of an exported detector (onnxruntime, QDQ, per-channel weights).

Dynamic quantization turns convolutions into ``ConvInteger``, which onnxruntime runs slowly or not
at all; static quantization with QuantizeLinear / DequantizeLinear pairs (QDQ) keeps the graph's
ops and lets the CPU provider fuse them into int8 kernels. Activation ranges are calibrated
(min / max) on training images, preprocessed exactly as at inference (:class:`Preprocess` from the
model card). ``quant_pre_process`` (shape inference and graph optimisation) runs first, as
onnxruntime recommends.

Needs ``onnx`` besides onnxruntime (``pip install onnx``); no torch.
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import tempfile
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgenavmamba.edge.detector import OnnxDetector, best_box_per_class
from edgenavmamba.edge.preprocess import MissingModelCardWarning
from edgenavmamba.edge.session import card_path
from edgenavmamba.edge.slim import slim_file
from edgenavmamba.edge.sources import IMAGE_SUFFIXES, read_image
from edgenavmamba.errors import EdgeNavError

DEFAULT_CALIBRATION_IMAGES = 64
#: ``calibration`` names of onnxruntime's ``CalibrationMethod`` members.
CALIBRATION_METHODS = {"minmax": "MinMax", "percentile": "Percentile", "entropy": "Entropy"}


def calibration_images(calib_data: str | os.PathLike, limit: int = DEFAULT_CALIBRATION_IMAGES) -> list[Path]:
    """Up to ``limit`` images, evenly spaced in name order, from a YOLO dataset's ``images/train``
    (or from ``calib_data`` itself when it is a plain folder of images)."""
    root = Path(calib_data)
    if root.is_file() and root.suffix in (".yaml", ".yml"):
        root = root.parent
    folder = root / "images" / "train" if (root / "images" / "train").is_dir() else root
    if not folder.is_dir():
        raise EdgeNavError(
            f"{calib_data}: no such folder; pass a YOLO dataset folder (with images/train) for calibration"
        )
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise EdgeNavError(f"{folder}: no images ({', '.join(IMAGE_SUFFIXES)}) to calibrate on")
    if len(paths) > limit:
        paths = [paths[i] for i in np.linspace(0, len(paths) - 1, limit).round().astype(int)]
    return paths


def _calibration_inputs(paths: list[Path], detector: OnnxDetector) -> Iterator[np.ndarray]:
    for path in paths:
        image = read_image(path)
        if image is None:
            raise EdgeNavError(f"{path}: corrupt or unreadable image (calibration data)")
        yield detector.preprocess(image)


def _reader(paths: list[Path], detector: OnnxDetector):
    from onnxruntime.quantization import CalibrationDataReader

    class ImageCalibrationReader(CalibrationDataReader):
        """Feeds the calibration images, preprocessed as at inference, one at a time."""

        def __init__(self) -> None:
            self.inputs = _calibration_inputs(paths, detector)

        def get_next(self) -> dict[str, np.ndarray] | None:
            x = next(self.inputs, None)
            return None if x is None else {detector.input_name: x}

        def rewind(self) -> None:
            self.inputs = _calibration_inputs(paths, detector)

    return ImageCalibrationReader()


def _temp_path(folder: Path, suffix: str) -> Path:
    fd, name = tempfile.mkstemp(suffix=suffix, dir=folder, prefix=".partial.")
    os.fchmod(fd, 0o644)  # mkstemp's 0600 would follow the file into the package
    os.close(fd)
    return Path(name)


QUANTIZED_OP_TYPES = ("Conv", "MatMul", "Gemm")
#: A run of int8 layers is quantized only if it does at least this many multiply-accumulates per
#: value it quantizes on the way in or dequantizes on the way out: below that, the int8 kernels
#: save less than those passes and the layout changes around them cost. From a sweep on the x86
#: CPU this was built on (benchmarks/int8_selection.py): 64 to 512 were as fast there, and 256 is
#: the lowest of them that quantizes only the dense-head student's head; on another CPU, run the
#: sweep there.
MIN_INT8_INTENSITY = 256
#: Layers whose outputs each sum fewer products than this (input channels x kernel area) stay
#: float: onnxruntime's int8 kernels lose to its float ones on short sums, such as the RGB stem's 27.
MIN_QUANTIZED_REDUCTION = 64


@dataclass(frozen=True)
class Int8Run:
    """Layers that would hand int8 values straight to each other (through a folded Relu at most)."""

    layers: tuple[str, ...]
    macs: int
    #: Values quantized on the way into the run or dequantized on the way out.
    boundary_values: int

    @property
    def intensity(self) -> float:
        """Multiply-accumulates per boundary value."""
        return self.macs / max(self.boundary_values, 1)


def depthwise_convs(model: str | os.PathLike) -> list[str]:
    """Names of the grouped (depthwise) Conv nodes: onnxruntime's int8 kernels for them are slower
    than its float ones, so they stay float."""
    import onnx

    graph = onnx.load(str(model), load_external_data=False).graph
    return [n.name for n in graph.node if n.op_type == "Conv" and _groups(n) > 1]


def _groups(node) -> int:
    return next((a.i for a in node.attribute if a.name == "group"), 1)


def weighted_nodes(graph, op_types: tuple[str, ...]) -> dict[str, list[int]]:
    """The ``op_types`` nodes of ``graph`` whose second input is a constant weight, with its shape."""
    weights = {t.name: list(t.dims) for t in graph.initializer}
    return {
        n.name: weights[n.input[1]]
        for n in graph.node
        if n.op_type in op_types and len(n.input) > 1 and n.input[1] in weights
    }


def int8_runs(model: str | os.PathLike, op_types: tuple[str, ...] = QUANTIZED_OP_TYPES) -> list[Int8Run]:
    """The layers that int8 could speed up, grouped into runs, most intense first.

    A layer can be int8 if it has a constant weight, is not depthwise and sums at least
    :data:`MIN_QUANTIZED_REDUCTION` products per output. Two such layers are in one run when one
    feeds the other directly or through a Relu (which the int8 kernel folds in). Shapes come from
    ONNX shape inference; a run with a shape it cannot infer counts 0 MACs, so it stays float.
    """
    import onnx

    graph = onnx.shape_inference.infer_shapes(onnx.load(str(model))).graph
    dims = {
        v.name: [d.dim_value for d in v.type.tensor_type.shape.dim]
        for v in (*graph.value_info, *graph.output, *graph.input)
    }

    def size(value: str) -> int | None:
        shape = dims.get(value)
        return int(np.prod(shape)) if shape and all(shape) else None

    consumers = _consumers(graph)
    graph_outputs = {v.name for v in graph.output}
    nodes = {n.name: n for n in graph.node}
    macs, hands_on = {}, {}  # per layer: its MACs, and the value it passes on (after a lone Relu)
    for name, weight in weighted_nodes(graph, op_types).items():
        node = nodes[name]
        is_conv = node.op_type == "Conv"
        transposed = node.op_type == "Gemm" and any(a.name == "transB" and a.i for a in node.attribute)
        reduction = int(np.prod(weight[1:])) if is_conv else weight[1] if transposed else weight[0]
        if (is_conv and _groups(node) > 1) or reduction < MIN_QUANTIZED_REDUCTION:
            continue
        out = dims.get(node.output[0], [])
        per_output = int(np.prod(out[2:] if is_conv else out[:-1])) if out and all(out) else 0
        macs[name] = int(np.prod(weight)) * per_output
        relu = _lone_relu(node, consumers, graph_outputs)
        hands_on[name] = relu.output[0] if relu is not None else node.output[0]
    layer_of = {value: name for name, value in hands_on.items()}
    run_of = {name: name for name in macs}  # union-find over "feeds"

    def root(name: str) -> str:
        while run_of[name] != name:
            run_of[name] = run_of[run_of[name]]
            name = run_of[name]
        return name

    for name in macs:
        source = layer_of.get(nodes[name].input[0])
        if source is not None:
            run_of[root(name)] = root(source)
    members: dict[str, list[str]] = {}
    for name in macs:
        members.setdefault(root(name), []).append(name)
    runs = []
    for layers in members.values():
        inside = set(layers)
        passed = {hands_on[n] for n in layers}
        entering = {nodes[n].input[0] for n in layers} - passed
        leaving = {v for v in passed if v in graph_outputs or any(c.name not in inside for c in consumers.get(v, []))}
        sizes = [size(v) for v in entering | leaving]
        known = None not in sizes and all(macs[n] for n in layers)
        boundary = sum(sizes) if known else 0
        runs.append(Int8Run(tuple(sorted(layers)), sum(macs[n] for n in layers) if known else 0, boundary))
    return sorted(runs, key=lambda run: -run.intensity)


def low_gain_nodes(
    model: str | os.PathLike, op_types: tuple[str, ...], min_intensity: float = MIN_INT8_INTENSITY
) -> list[str]:
    """Names of the ``op_types`` nodes outside every run of at least ``min_intensity`` MACs per
    boundary value (:func:`int8_runs`), weightless ones and those with the weight on the left
    included: int8 would not speed them up. 0 keeps none back."""
    import onnx

    if min_intensity == 0:
        return []
    kept = {name for run in int8_runs(model, op_types) if run.intensity >= min_intensity for name in run.layers}
    graph = onnx.load(str(model), load_external_data=False).graph
    return sorted({n.name for n in graph.node if n.op_type in op_types} - kept)


def _consumers(graph) -> dict[str, list]:
    """The nodes that read each value of an ``onnx.GraphProto``."""
    consumers: dict[str, list] = {}
    for node in graph.node:
        for value in node.input:
            consumers.setdefault(value, []).append(node)
    return consumers


def _lone_relu(node, consumers: dict[str, list], graph_outputs: set[str]):
    """The Relu that is the only consumer of ``node``'s output (not a graph output), or None:
    only such a Relu folds into an int8 kernel."""
    after = consumers.get(node.output[0], [])
    if len(after) == 1 and after[0].op_type == "Relu" and node.output[0] not in graph_outputs:
        return after[0]
    return None


def activations_after(model: str | os.PathLike, node_names: set[str]) -> list[str]:
    """The Relus that are the only consumer of one of ``node_names``. Quantizing such a Relu after
    a quantized Conv lets onnxruntime fold it into the int8 convolution (the output's range starts
    at 0); every other Relu stays float."""
    import onnx

    graph = onnx.load(str(model), load_external_data=False).graph
    consumers = _consumers(graph)
    outputs = {v.name for v in graph.output}
    lone = (_lone_relu(n, consumers, outputs) for n in graph.node if n.name in node_names)
    return [relu.name for relu in lone if relu is not None]


#: Quantize, drop the nodes onnxruntime left unfused, quantize again: at most this many times.
MAX_FUSION_PASSES = 4


def quantized_nodes(graph, op_types: tuple[str, ...] = QUANTIZED_OP_TYPES) -> dict[str, str]:
    """The ``op_types`` nodes of a QDQ ``onnx.GraphProto`` with a dequantized weight, keyed by the
    output a fused int8 kernel would produce (the QuantizeLinear after it, if it has one)."""
    consumers = _consumers(graph)
    weights = {t.name for t in graph.initializer}
    dequantized_weights = {n.output[0] for n in graph.node if n.op_type == "DequantizeLinear" and n.input[0] in weights}
    found = {}
    for node in graph.node:
        if node.op_type in op_types and node.name and dequantized_weights.intersection(node.input):
            after = consumers.get(node.output[0], [])
            fused_output = after[0].output[0] if len(after) == 1 and after[0].op_type == "QuantizeLinear" else None
            found[fused_output or f"no quantized output: {node.name}"] = node.name
    return found


def unfused_quantized_nodes(qdq_model: str | os.PathLike, op_types: tuple[str, ...] = QUANTIZED_OP_TYPES) -> list[str]:
    """Names of the quantized ``op_types`` nodes of a QDQ model that this onnxruntime does not fuse
    into an int8 kernel (``QLinearConv``, ``QLinearMatMul``, ...).

    Such a node runs in float between a dequantize and a quantize, which costs two passes over its
    activations and saves nothing: a convolution whose output feeds a float op (SiLU), or a MatMul
    with the weight on the left. Which groups fuse depends on the CPU (x86 without VNNI fuses
    uint8 activations only), so this asks the onnxruntime that will run the model.
    """
    import onnx
    import onnxruntime as ort

    quantized = quantized_nodes(onnx.load(str(qdq_model)).graph, op_types)
    with tempfile.TemporaryDirectory() as folder:
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        options.optimized_model_filepath = str(Path(folder) / "optimized.onnx")
        ort.InferenceSession(str(qdq_model), options, providers=["CPUExecutionProvider"])
        optimized = onnx.load(options.optimized_model_filepath).graph
    fused_outputs = {out for node in optimized.node if node.op_type.startswith("QLinear") for out in node.output}
    return sorted(name for output, name in quantized.items() if output not in fused_outputs)


def _nodes_of_modules(graph, modules: tuple[str, ...], model: Path) -> list[str]:
    """Names of the nodes whose weight belongs to one of ``modules`` (``head.predict`` matches
    ``head.predict.weight``); a module that matches no node is an error, not a silent no-op."""
    nodes = []
    for module in modules:
        found = [n.name for n in graph.node if len(n.input) > 1 and n.input[1].startswith(f"{module}.")]
        if not found:
            raise EdgeNavError(f"{model}: no layer of module {module!r} to keep float; name a module of the model")
        nodes += found
    return nodes


def quantize_int8(
    model: str | os.PathLike,
    out: str | os.PathLike,
    calib_data: str | os.PathLike,
    num_images: int = DEFAULT_CALIBRATION_IMAGES,
    per_channel: bool = True,
    op_types: tuple[str, ...] = QUANTIZED_OP_TYPES,
    activation_type: str = "QUInt8",
    min_intensity: float = MIN_INT8_INTENSITY,
    float_weights: str = "int8",
    keep_float: tuple[str, ...] = (),
    calibration: str = "minmax",
) -> Path:
    """Write an int8 QDQ copy of the fp32 detector ``model`` to ``out``, with its model card beside it.

    Only ``op_types`` are quantized (convolutions and matrix products by default), and of those
    only the ones that pay: the scan's many elementwise ops would each gain a quantize /
    dequantize pair, which costs more than it saves and compounds rounding through the recurrence.
    Depthwise convolutions, layers outside the runs that do at least ``min_intensity``
    multiply-accumulates per value entering or leaving int8 (:func:`int8_runs`), and the nodes
    this onnxruntime would not fuse into int8 kernels (:func:`unfused_quantized_nodes`) stay
    float. A Relu right after a quantized layer is quantized with it, so that onnxruntime folds
    it into the int8 kernel.
    Activations are uint8 (``activation_type``): with int8 ones no layer of the student fused on
    the x86 machine this was built on. Weights are int8, per channel. ``keep_float`` names modules
    whose layers stay float whatever the rules say (``head.predict``: the layer whose weight name
    starts with it), and ``calibration`` is onnxruntime's activation-range method: ``minmax``,
    ``percentile`` (99.999%) or ``entropy``.

    The card is the fp32 one plus ``precision: int8`` and a ``quantization`` record (calibration
    images, and the largest difference from fp32 on them). Both files are written to temporary
    names and moved into place only when the quantized graph loads and runs, so a failure never
    replaces a good file.
    """
    try:
        import onnx
        from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
        from onnxruntime.quantization.shape_inference import quant_pre_process
    except ImportError as error:  # onnxruntime's quantizer needs the onnx package, optional on devices
        raise EdgeNavError(
            f"int8 quantization needs the onnx package ({error.name} is missing); pip install onnx"
        ) from error

    from edgenavmamba.measure import git_commit, write_json_atomic

    if activation_type not in ("QUInt8", "QInt8"):
        raise ValueError(f"activation_type must be 'QUInt8' or 'QInt8', got {activation_type!r}")
    if calibration not in CALIBRATION_METHODS:
        raise ValueError(f"calibration must be one of {', '.join(CALIBRATION_METHODS)}, got {calibration!r}")
    model, out = Path(model), Path(out)
    if model.resolve() == out.resolve():
        raise EdgeNavError(f"{out}: the int8 model must not replace its fp32 source; pass another --out")
    fp32 = OnnxDetector(model)
    if fp32.precision != "fp32":
        raise EdgeNavError(f"{model}: already {fp32.precision}; quantize the fp32 export")
    paths = calibration_images(calib_data, num_images)
    out.parent.mkdir(parents=True, exist_ok=True)
    commit = git_commit()  # before any temporary file lands beside the shipped ones
    pre, tmp, card_tmp = (_temp_path(out.parent, suffix) for suffix in (".pre.onnx", ".onnx", ".json"))
    quiet = logging.getLogger()
    level = quiet.level
    try:
        quiet.setLevel(logging.ERROR)  # quantize_static logs advice at WARNING / INFO through the root logger
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                quant_pre_process(str(model), str(pre))
            source, pre_processed = pre, True
        except Exception:  # symbolic shape inference cannot handle every graph; quantize the original then
            source, pre_processed = model, False
        source_graph = onnx.load(str(source), load_external_data=False).graph
        candidates = {n.name for n in source_graph.node if n.op_type in op_types}
        relus = {n.name for n in source_graph.node if n.op_type == "Relu"}
        kept_float = sorted({*depthwise_convs(source), *low_gain_nodes(source, op_types, min_intensity),
                             *_nodes_of_modules(source_graph, keep_float, model)})  # fmt: skip
        for _ in range(MAX_FUSION_PASSES):
            folded = set(activations_after(source, candidates - set(kept_float)))
            with contextlib.redirect_stdout(io.StringIO()):
                quantize_static(
                    str(source),
                    str(tmp),
                    _reader(paths, fp32),
                    quant_format=QuantFormat.QDQ,
                    per_channel=per_channel,
                    activation_type=QuantType[activation_type],
                    weight_type=QuantType.QInt8,
                    calibrate_method=getattr(CalibrationMethod, CALIBRATION_METHODS[calibration]),
                    op_types_to_quantize=[*op_types, "Relu"],
                    nodes_to_exclude=sorted({*kept_float, *(relus - folded)}),
                )
            unfused = unfused_quantized_nodes(tmp, op_types)
            if not unfused:
                break
            kept_float = sorted(set(kept_float + unfused))
        quiet.setLevel(level)
        quantized_graph = onnx.load(str(tmp)).graph
        num_quantized = len(quantized_nodes(quantized_graph, op_types))
        relus_folded = len(relus) - sum(n.op_type == "Relu" for n in quantized_graph.node)
        if num_quantized == 0:
            hint = (
                "lower --int8-min-intensity (0 quantizes every layer that fuses)" if min_intensity else "keep it float"
            )
            raise EdgeNavError(
                f"{model}: no run of {'/'.join(op_types)} layers doing at least {min_intensity:g} MACs per value "
                "entering or leaving int8 fuses "
                f"into an int8 kernel in this onnxruntime ({activation_type} activations), so int8 would only "
                f"slow it down; {hint}"
            )
        slimmed = slim_file(tmp, compact=True, weights=float_weights)
        with warnings.catch_warnings():  # the card is written below
            warnings.simplefilter("ignore", MissingModelCardWarning)
            int8 = OnnxDetector(tmp)  # loads and has the detector's shape, or raises
        diffs, agree, total = [], 0, 0
        for x in list(_calibration_inputs(paths[:8], fp32)):
            a, b = fp32.run(x), int8.run(x)
            if not np.isfinite(b).all():
                raise EdgeNavError(f"{model}: the int8 graph gives non-finite outputs; {out} was not written")
            diffs.append(float(np.abs(a[:, :4] - b[:, :4]).max()))
            boxes_a = best_box_per_class(a, fp32.num_classes, fp32.conf).any(1)
            boxes_b = best_box_per_class(b, fp32.num_classes, fp32.conf).any(1)
            agree, total = agree + int((boxes_a == boxes_b).sum()), total + boxes_a.size
        card = dict(fp32.card or {"input": {"name": fp32.input_name, "shape": [1, 3, fp32.size[1], fp32.size[0]]}})
        if fp32.card is None:
            card["normalization"] = {"mean": list(fp32.preprocess.mean), "std": list(fp32.preprocess.std),
                                     "scale": fp32.preprocess.scale, "assumed": True}  # fmt: skip
            card["classes"] = list(fp32.classes)
        card["precision"] = "int8"
        card["quantization"] = {
            "tool": "onnxruntime.quantization.quantize_static",
            "format": "QDQ",
            "per_channel": per_channel,
            "activation_type": activation_type,
            "weight_type": "QInt8",
            "calibrate_method": CALIBRATION_METHODS[calibration],
            "modules_kept_float": list(keep_float),
            "op_types_quantized": list(op_types),
            "depthwise_convs_kept_float": True,
            "min_intensity": min_intensity,
            "min_reduction": MIN_QUANTIZED_REDUCTION if min_intensity else 0,
            "relus_folded": relus_folded,
            "nodes_quantized": num_quantized,
            "nodes_kept_float": len(kept_float),
            "pre_processed": pre_processed,
            "slimmed": slimmed,
            "float_weights_stored_as": float_weights if slimmed else "float32",
            "calibration_data": str(calib_data),
            "calibration_images": len(paths),
            "source_model": model.name,
            "max_abs_box_diff_vs_fp32": max(diffs),
            "detected_class_agreement_vs_fp32": agree / total if total else None,
        }
        card["git_commit"] = commit
        write_json_atomic(card_tmp, card)
        os.replace(tmp, out)
        os.replace(card_tmp, card_path(out))
    finally:
        quiet.setLevel(level)
        for path in (pre, tmp, card_tmp):
            path.unlink(missing_ok=True)
    return out
