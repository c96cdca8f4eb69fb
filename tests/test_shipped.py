"""The weights that ship with the package: present, described by their cards, and used by default."""

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from edgenavmamba.cli import main
from edgenavmamba.training.module import load_detector_checkpoint
from edgenavmamba.weights import (
    DEFAULT_DETECTOR,
    DENSE_HEAD_STUDENT_CKPT,
    DENSE_HEAD_STUDENT_INT8,
    DENSE_HEAD_STUDENT_ONNX,
    HYBRID_STUDENT_CKPT,
    HYBRID_STUDENT_INT8,
    HYBRID_STUDENT_ONNX,
    STRIDED_ELU_STUDENT_CKPT,
    STRIDED_ELU_STUDENT_INT8,
    STRIDED_ELU_STUDENT_ONNX,
    STRIDED_STUDENT_CKPT,
    STRIDED_STUDENT_INT8,
    STRIDED_STUDENT_ONNX,
    STUDENT_CKPT,
    STUDENT_ONNX,
    TEACHER_CKPT,
    TEACHER_ONNX,
)


def test_the_student_and_teacher_ship_with_model_cards() -> None:
    shipped = (STUDENT_ONNX, STUDENT_CKPT, TEACHER_ONNX, TEACHER_CKPT, STRIDED_STUDENT_ONNX, STRIDED_STUDENT_CKPT,
               STRIDED_ELU_STUDENT_ONNX, STRIDED_ELU_STUDENT_CKPT,
               HYBRID_STUDENT_ONNX, HYBRID_STUDENT_CKPT, DENSE_HEAD_STUDENT_ONNX, DENSE_HEAD_STUDENT_CKPT)  # fmt: skip
    for path in shipped:
        card = json.loads(path.with_name(path.name + ".json").read_text())
        assert card["classes"] == ["red", "blue", "black"] and card["input"]["shape"] == [1, 3, 224, 224]
        assert card["val_metrics"]["val/map50"] > 0.5, f"{path.name}: trained weights"
    assert json.loads(Path(f"{STUDENT_ONNX}.json").read_text())["variant"] == "edgenavmamba_student"
    assert json.loads(Path(f"{STRIDED_STUDENT_ONNX}.json").read_text())["variant"] == "edgenavmamba_student_strided"
    assert STUDENT_CKPT.stat().st_size < 4e6, "weights only: no optimizer state"
    strided_elu = json.loads(Path(f"{STRIDED_ELU_STUDENT_ONNX}.json").read_text())
    assert strided_elu["variant"] == "edgenavmamba_student_strided"
    assert strided_elu["model_kwargs"] == {"delta_activation": "elu_plus_one"}
    hybrid = json.loads(Path(f"{HYBRID_STUDENT_ONNX}.json").read_text())["model_kwargs"]
    assert hybrid == {"delta_activation": "elu_plus_one", "use_ssm": [False, True, True, True]}
    dense_head = json.loads(Path(f"{DENSE_HEAD_STUDENT_ONNX}.json").read_text())["model_kwargs"]
    assert dense_head == {**hybrid, "conv_act": "relu", "head_conv": "dense", "head_dim": 48}
    for int8 in (STRIDED_STUDENT_INT8, STRIDED_ELU_STUDENT_INT8, HYBRID_STUDENT_INT8, DENSE_HEAD_STUDENT_INT8):
        assert int8.stat().st_size <= 0.8e6, f"{int8.name}: at most 0.8 MB"


@pytest.mark.parametrize(
    ("ckpt", "onnx"),
    [
        (STUDENT_CKPT, STUDENT_ONNX),
        (STRIDED_STUDENT_CKPT, STRIDED_STUDENT_ONNX),
        (STRIDED_ELU_STUDENT_CKPT, STRIDED_ELU_STUDENT_ONNX),
        (HYBRID_STUDENT_CKPT, HYBRID_STUDENT_ONNX),
        (DENSE_HEAD_STUDENT_CKPT, DENSE_HEAD_STUDENT_ONNX),
    ],
)
def test_the_shipped_onnx_students_match_their_checkpoints(ckpt: Path, onnx: Path) -> None:
    module = load_detector_checkpoint(ckpt)
    image = torch.randn(1, 3, 224, 224, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        expected = module.model(image).numpy()
    session = ort.InferenceSession(str(onnx), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(session.run(None, {"images": image.numpy()})[0], expected, atol=1e-4)


def test_navigate_defaults_to_the_shipped_student(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # from any directory
    assert main(["navigate", "--scenario", "three_boxes", "--episodes", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["detector"] == f"onnx:{DEFAULT_DETECTOR}" and result["episodes"] == 1
    assert DEFAULT_DETECTOR == HYBRID_STUDENT_ONNX  # the edge runtime's default too (edgenav run)


def test_evaluate_defaults_to_the_shipped_student(tmp_path: Path, capsys) -> None:
    from edgenavmamba.data.generate import GenerateConfig, generate_dataset

    data = tmp_path / "shapes"
    generate_dataset(
        data, GenerateConfig(num_images=12, image_size=224, seed=4, val_fraction=0.5), workers=1, progress=False
    )
    assert main(["evaluate", "--data", str(data), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["weights"] == str(DEFAULT_DETECTOR) and 0.0 <= result["map50_95"] <= result["map50"] <= 1.0
