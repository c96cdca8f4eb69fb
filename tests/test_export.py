"""ONNX export with an onnxruntime parity check."""

from pathlib import Path

import numpy as np
import onnx
import pytest

from edgenavmamba.export import INPUT_NAME, ExportParityError, export_onnx
from edgenavmamba.models import create_detector


@pytest.mark.slow  # about 60 s: the full-size student's export
def test_student_exports_to_a_small_static_graph_that_matches_torch(tmp_path: Path) -> None:
    exported = export_onnx(create_detector("edgenavmamba_student"), tmp_path / "student.onnx", (224, 224))
    graph = onnx.load(str(exported.path)).graph
    assert [i.name for i in graph.input] == [INPUT_NAME]
    dims = [d.dim_value for d in graph.input[0].type.tensor_type.shape.dim]
    assert dims == [1, 3, 224, 224]
    assert exported.max_abs_diff <= 1e-4
    assert exported.num_nodes < 5000
    # Slimmed: no exporter stack traces, no repeated constants, the scan's index tables once per
    # feature-map size (about 0.17 MB at 224 px; 0.62 MB of int64 before).
    assert not any(node.metadata_props or node.doc_string for node in graph.node)
    digests = [(i.data_type, tuple(i.dims), i.raw_data) for i in graph.initializer]
    assert len(set(digests)) == len(digests)
    int_bytes = sum(
        len(i.raw_data) for i in graph.initializer if i.data_type in (onnx.TensorProto.INT32, onnx.TensorProto.INT64)
    )
    assert int_bytes < 250_000


@pytest.mark.parametrize(
    "kwargs",
    [
        {"shared_directions": False},
        pytest.param({"scan_strides": (2, 2, 2, 1)}, marks=pytest.mark.slow),  # the next one strides too
        {"scan_strides": (2, 2, 2, 1), "norm_layer": "batchnorm", "delta_activation": "elu_plus_one"},
        {"head_anchor_shift": True},
        {"head_stride": 4},
        {"head_stride": 4, "head_box_bins": 16},
    ],
)
def test_scan_variants_export(tmp_path: Path, kwargs: dict) -> None:
    exported = export_onnx(create_detector("edgenavmamba_tiny", **kwargs), tmp_path / "t.onnx", (64, 64))
    assert exported.max_abs_diff <= 1e-4


def test_failed_parity_check_keeps_the_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "model.onnx"
    target.write_bytes(b"a good export")
    with pytest.raises(ExportParityError, match="was not written"):
        export_onnx(create_detector("edgenavmamba_tiny"), target, (64, 64), atol=-1.0)
    assert target.read_bytes() == b"a good export"
    assert [p.name for p in tmp_path.iterdir()] == ["model.onnx"]


def _gather_matmul_model(path: Path, indices: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A graph with an int64 index table (random unless given) behind a Gather and a float weight
    behind a MatMul."""
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(0)
    indices = rng.integers(0, 64, 2048).astype(np.int64) if indices is None else indices
    weight = rng.standard_normal((64, 32)).astype(np.float32)
    nodes = [helper.make_node("Gather", ["x", "indices"], ["rows"]), helper.make_node("MatMul", ["rows", "w"], ["y"])]
    graph = helper.make_graph(
        nodes,
        "g",
        [helper.make_tensor_value_info("x", TensorProto.FLOAT, [64, 64])],
        [helper.make_tensor_value_info("y", TensorProto.FLOAT, [2048, 32])],
        [numpy_helper.from_array(indices, "indices"), numpy_helper.from_array(weight, "w")],
    )
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return indices, weight


X_64 = np.random.default_rng(1).standard_normal((64, 64)).astype(np.float32)


def _run_optimized(path: Path, optimized: Path) -> tuple[np.ndarray, set[str]]:
    """The model's output on ``X_64`` and the op types left once onnxruntime has optimised it."""
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
    options.optimized_model_filepath = str(optimized)
    session = ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    return session.run(None, {"x": X_64})[0], {n.op_type for n in onnx.load(str(optimized)).graph.node}


def test_compact_constants_shrink_the_file_and_fold_away_on_load(tmp_path: Path) -> None:
    from edgenavmamba.edge.slim import slim_file

    model = tmp_path / "m.onnx"
    indices, weight = _gather_matmul_model(model)
    x = X_64
    size = model.stat().st_size
    assert slim_file(model, compact=True)
    stored = {i.name: i.data_type for i in onnx.load(str(model)).graph.initializer}
    assert sorted(stored.values()) == [onnx.TensorProto.INT16, onnx.TensorProto.FLOAT16]
    assert model.stat().st_size < 0.45 * size
    after, ops = _run_optimized(model, tmp_path / "optimized.onnx")  # indices exact, weight float16
    assert np.allclose(after, x[indices] @ weight.astype(np.float16).astype(np.float32), rtol=1e-5, atol=1e-5)
    assert ops == {"Gather", "MatMul"}


def test_int8_weights_and_separable_indices_fold_away_on_load(tmp_path: Path) -> None:
    """The int8 file's storage: a strided index table as two broadcast terms, a float layer's
    weight as int8 with one scale per output channel; onnxruntime rebuilds both at load time."""
    from edgenavmamba.edge.slim import separable_view, slim_file
    from edgenavmamba.models.selective_scan import _chunk_indices

    expand, _ = _chunk_indices(16, 16, 8)  # the scan's gather table for a 16 x 16 map
    indices = (expand.reshape(-1) % 64).astype(np.int64)  # rows of the 64-row input
    assert separable_view(indices) is not None
    model = tmp_path / "m.onnx"
    _, weight = _gather_matmul_model(model, indices)
    size = model.stat().st_size
    assert slim_file(model, compact=True, weights="int8")
    stored = sorted(onnx.TensorProto.DataType.Name(i.data_type) for i in onnx.load(str(model)).graph.initializer)
    assert stored == ["FLOAT16", "INT16", "INT16", "INT64", "INT8"]  # scale, two terms, shape, weight
    assert model.stat().st_size < 0.3 * size
    after, ops = _run_optimized(model, tmp_path / "optimized.onnx")
    assert ops == {"Gather", "MatMul"}
    per_channel_step = np.abs(weight).max(0) / 127  # int8 rounding: at most half a step per weight
    bound = (np.abs(X_64[indices]).sum(1, keepdims=True) * per_channel_step / 2) * 1.01 + 1e-5
    assert np.all(np.abs(after - X_64[indices] @ weight) <= bound)


def test_separable_view_rejects_what_does_not_split() -> None:
    from edgenavmamba.edge.slim import separable_view

    assert separable_view(np.random.default_rng(0).integers(0, 1000, 4096)) is None
    outer = (np.arange(8)[:, None, None] * 1000 + np.arange(64)[None, None, :] + np.zeros((1, 4, 1), int)).reshape(-1)
    shape, p, q = separable_view(outer)
    assert np.array_equal((p + q).reshape(-1), outer) and p.size + q.size < outer.size // 4 and len(shape) == 3


def test_narrowing_leaves_shape_inputs_int64(tmp_path: Path) -> None:
    import onnx_ir as ir

    from edgenavmamba.edge.slim import narrow_gather_indices

    model = tmp_path / "m.onnx"
    _gather_matmul_model(model)
    loaded = ir.load(str(model))
    assert narrow_gather_indices(loaded) == 1
    assert loaded.graph.initializers["indices"].dtype == ir.DataType.INT32
    assert loaded.graph.initializers["w"].dtype == ir.DataType.FLOAT
