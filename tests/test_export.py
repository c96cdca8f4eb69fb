"""ONNX export with an onnxruntime parity check."""

from pathlib import Path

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
