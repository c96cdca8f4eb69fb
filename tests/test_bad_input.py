"""Detectors of another layout or with too many classes: one line naming the file, exit 2."""

import json
from pathlib import Path
from types import SimpleNamespace

import pytest
import torch
from torch import nn

from edgenavmamba.cli import main
from edgenavmamba.data.generate import GenerateConfig, generate_dataset
from edgenavmamba.edge import OnnxDetector
from edgenavmamba.errors import EdgeNavError, InputShapeError
from edgenavmamba.navigation.providers import make_provider

SIZE = 64  # input side: the project's head gives (1, 64, 5 + classes) here


class Foreign(nn.Module):
    """A detector of someone else's layout: a constant ``(1, rows, width)`` output."""

    def __init__(self, rows: int, width: int) -> None:
        super().__init__()
        self.rows, self.width = rows, width

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        return images.mean() + torch.zeros(1, self.rows, self.width)


def export(path: Path, rows: int, width: int) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    program = torch.onnx.export(Foreign(rows, width).eval(), (torch.zeros(1, 3, SIZE, SIZE),),
                                input_names=["images"], output_names=["predictions"])  # fmt: skip
    program.save(path, external_data=False)
    return path


@pytest.fixture(scope="module")
def foreign(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    root = tmp_path_factory.mktemp("foreign")
    data = root / "shapes"
    generate_dataset(data, GenerateConfig(num_images=4, image_size=SIZE, seed=5, val_fraction=0.5), progress=False)
    yolo = export(root / "yolo_like.onnx", 84, 49)  # another head: 84 rows of 49 values
    carded = export(root / "carded" / "yolo_like.onnx", 84, 49)
    carded.with_name(carded.name + ".json").write_text(json.dumps({"classes": ["red", "blue", "black"]}))
    wide = export(root / "wide.onnx", (SIZE // 8) ** 2, 5 + 1024)  # the project's grid, 1,024 classes
    return SimpleNamespace(data=data, yolo=yolo, carded=carded, wide=wide)


def one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("edgenav: error: ") and "Traceback" not in err, err
    return err


def test_evaluate_refuses_another_output_layout(foreign, capsys) -> None:
    assert main(["evaluate", "--weights", str(foreign.yolo), "--data", str(foreign.data)]) == 2
    err = one_line_error(capsys)
    assert str(foreign.yolo) in err and "gives one output (1, 64, 49) at a 64x64 input" in err
    assert "stride-8 grid" in err and "[('predictions', [1, 84, 49])]" in err
    # With a card, the classes are the card's.
    assert main(["evaluate", "--weights", str(foreign.carded), "--data", str(foreign.data)]) == 2
    assert "a detector for 3 classes gives one output (1, 64, 8)" in one_line_error(capsys)
    # No card, the right grid, but not the data's classes: caught on the first batch.
    assert main(["evaluate", "--weights", str(foreign.wide), "--data", str(foreign.data)]) == 2
    err = one_line_error(capsys)
    assert str(foreign.wide) in err and "(1, 64, 8)" in err and "[1, 64, 1029]" in err


def test_the_edge_detector_refuses_another_output_layout(foreign) -> None:
    with pytest.raises(InputShapeError, match="stride-8 grid"):
        OnnxDetector(foreign.yolo)
    from edgenavmamba.edge.detector import check_output_layout

    check_output_layout("s4.onnx", [1, 56 * 56, 8], (224, 224), 3)  # a stride-4 head's grid
    with pytest.raises(InputShapeError, match=r"s4\.onnx.*3136 cells at stride 4"):
        check_output_layout("s4.onnx", [1, 56 * 56 + 1, 8], (224, 224), 3)


@pytest.mark.filterwarnings("ignore:.*no model card")
def test_navigate_names_a_few_of_1024_classes(foreign, tmp_path: Path, monkeypatch, capsys) -> None:
    with pytest.raises(EdgeNavError) as error:
        make_provider(f"onnx:{foreign.wide}")
    message = str(error.value)
    assert "detects class0, class1, class2, class3, class4, ... (1024 classes);" in message
    assert "class5" not in message and len(message) < 400
    monkeypatch.chdir(tmp_path)  # the shipped policy
    args = ["navigate", "--scenario", "one_box", "--episodes", "1", "--detector", f"onnx:{foreign.wide}"]
    assert main(args) == 2
    err = one_line_error(capsys)
    assert "wide.onnx" in err and "(1024 classes)" in err and "needs red, blue, black" in err
