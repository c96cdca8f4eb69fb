"""ONNX export with an onnxruntime parity check."""

from pathlib import Path

import numpy as np
import onnx
import pytest

from edgenavmamba.export import INPUT_NAME, ExportParityError, export_onnx
from edgenavmamba.models import create_detector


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


def test_unshared_variant_exports(tmp_path: Path) -> None:
    exported = export_onnx(create_detector("edgenavmamba_tiny", shared_directions=False), tmp_path / "t.onnx", (64, 64))
    assert exported.max_abs_diff <= 1e-4


def test_failed_parity_check_keeps_the_existing_file(tmp_path: Path) -> None:
    target = tmp_path / "model.onnx"
    target.write_bytes(b"a good export")
    with pytest.raises(ExportParityError, match="was not written"):
        export_onnx(create_detector("edgenavmamba_tiny"), target, (64, 64), atol=-1.0)
    assert target.read_bytes() == b"a good export"
    assert [p.name for p in tmp_path.iterdir()] == ["model.onnx"]


def _gather_matmul_model(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A graph with an int64 index table behind a Gather and a float weight behind a MatMul."""
    from onnx import TensorProto, helper, numpy_helper

    rng = np.random.default_rng(0)
    indices = rng.integers(0, 64, 2048).astype(np.int64)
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


def test_compact_constants_shrink_the_file_and_fold_away_on_load(tmp_path: Path) -> None:
    import onnxruntime as ort

    from edgenavmamba.edge.slim import slim_file

    model = tmp_path / "m.onnx"
    indices, weight = _gather_matmul_model(model)
    x = np.random.default_rng(1).standard_normal((64, 64)).astype(np.float32)

    def run(path: Path, optimized: Path | None = None) -> np.ndarray:
        options = ort.SessionOptions()
        options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED
        if optimized:
            options.optimized_model_filepath = str(optimized)
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"]).run(None, {"x": x})[0]

    size = model.stat().st_size
    assert slim_file(model, compact=True)
    stored = {i.name: i.data_type for i in onnx.load(str(model)).graph.initializer}
    assert sorted(stored.values()) == [onnx.TensorProto.INT16, onnx.TensorProto.FLOAT16]
    assert model.stat().st_size < 0.45 * size
    after = run(model, tmp_path / "optimized.onnx")  # the indices exact, the weight rounded to float16
    assert np.allclose(after, x[indices] @ weight.astype(np.float16).astype(np.float32), rtol=1e-5, atol=1e-5)
    assert "Cast" not in {n.op_type for n in onnx.load(str(tmp_path / "optimized.onnx")).graph.node}


def test_narrowing_leaves_shape_inputs_int64(tmp_path: Path) -> None:
    import onnx_ir as ir

    from edgenavmamba.edge.slim import narrow_gather_indices

    model = tmp_path / "m.onnx"
    _gather_matmul_model(model)
    loaded = ir.load(str(model))
    assert narrow_gather_indices(loaded) == 1
    assert loaded.graph.initializers["indices"].dtype == ir.DataType.INT32
    assert loaded.graph.initializers["w"].dtype == ir.DataType.FLOAT
