"""edgenav evaluate and edgenav export: checkpoint and ONNX agree; bad weights are clear errors."""

import itertools
import json
import shutil
from pathlib import Path

import pytest
import torch

from edgenavmamba.cli import main
from edgenavmamba.data.datamodule import YoloDataModule
from edgenavmamba.data.generate import GenerateConfig, generate_dataset
from edgenavmamba.evaluate import evaluate
from edgenavmamba.training import DetectorModule

SIZE = 64


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Path]:
    """A tiny detector fitted to 12 images, its checkpoint and ONNX export, and data whose val
    split holds the same images (so its mAP is far from zero)."""
    root = tmp_path_factory.mktemp("eval")
    data = root / "shapes"
    generate_dataset(data, GenerateConfig(num_images=12, image_size=SIZE, seed=21, val_fraction=0.0), progress=False)
    for kind in ("images", "labels"):
        shutil.rmtree(data / kind / "val")
        shutil.copytree(data / kind / "train", data / kind / "val")
    torch.manual_seed(0)
    module = DetectorModule(model="edgenavmamba_tiny")
    loader = YoloDataModule(data, image_size=SIZE, batch_size=12, num_workers=0, augment=False)
    loader.setup("fit")
    images, targets = next(iter(loader.train_dataloader()))
    optimizer = torch.optim.Adam(module.parameters(), lr=3e-3)
    for _ in range(150):
        loss = module.detection_loss(module.model(images), targets, images)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    module.eval()
    ckpt = root / "tiny.ckpt"
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams)}, ckpt)
    onnx = root / "tiny.onnx"
    assert main(["export", "--weights", str(ckpt), "--out", str(onnx), "--image-size", str(SIZE)]) == 0
    return ckpt, onnx, data


def test_onnx_and_checkpoint_give_the_same_map(trained) -> None:
    ckpt, onnx, data = trained
    from_ckpt = evaluate(ckpt, data, image_size=SIZE)
    from_onnx = evaluate(onnx, data)  # input size read from the graph
    assert from_ckpt["map50"] > 0.2, from_ckpt
    assert abs(from_ckpt["map50"] - from_onnx["map50"]) <= 0.005
    assert abs(from_ckpt["map50_95"] - from_onnx["map50_95"]) <= 0.005
    assert set(from_onnx["per_class"]) <= {"red", "blue", "black"}


def test_evaluate_json(trained, capsys) -> None:
    ckpt, _, data = trained
    assert main(["evaluate", "--weights", str(ckpt), "--data", str(data), "--image-size", str(SIZE), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"map50", "map50_95", "per_class"} <= set(result)


def test_export_writes_a_model_card_and_a_loadable_pt2(trained, tmp_path: Path) -> None:
    ckpt, onnx, _ = trained
    card = json.loads(onnx.with_name(onnx.name + ".json").read_text())
    assert card["input"]["shape"] == [1, 3, SIZE, SIZE] and card["onnx_nodes"] > 0
    out = tmp_path / "tiny.pt2"
    assert (
        main(["export", "--weights", str(ckpt), "--format", "pt2", "--out", str(out), "--image-size", str(SIZE)]) == 0
    )
    program = torch.export.load(out)
    assert program.module()(torch.zeros(1, 3, SIZE, SIZE)).shape == (1, 64, 8)


def test_weights_only_checkpoint_loads_and_scores_like_the_full_one(trained, tmp_path: Path) -> None:
    ckpt, _, data = trained
    slim = tmp_path / "tiny.ckpt"
    assert main(["export", "--weights", str(ckpt), "--format", "ckpt", "--out", str(slim)]) == 0
    state = torch.load(slim, map_location="cpu", weights_only=False)
    assert "optimizer_states" not in state and all(k.startswith("model.") for k in state["state_dict"])
    assert json.loads(slim.with_name(slim.name + ".json").read_text())["variant"] == "edgenavmamba_tiny"
    assert evaluate(slim, data, image_size=SIZE) == {**evaluate(ckpt, data, image_size=SIZE), "weights": str(slim)}


def float_bytes(state: dict[str, torch.Tensor]) -> int:
    return sum(v.numel() * v.element_size() for v in state.values() if v.is_floating_point())


def test_a_float16_checkpoint_is_half_the_bytes_and_loads_back_as_float32(trained, tmp_path: Path) -> None:
    from edgenavmamba.training.callbacks import export_checkpoint
    from edgenavmamba.training.module import load_detector_checkpoint

    ckpt, _, data = trained
    full, half = tmp_path / "full.ckpt", tmp_path / "half.ckpt"
    export_checkpoint(ckpt, full, "ckpt", SIZE)
    export_checkpoint(ckpt, half, "ckpt", SIZE, weights_dtype=torch.float16)
    stored = torch.load(half, map_location="cpu", weights_only=True)["state_dict"]
    reference_state = torch.load(full, map_location="cpu", weights_only=True)["state_dict"]
    assert {v.dtype for v in stored.values() if v.is_floating_point()} == {torch.float16}
    assert 2 * float_bytes(stored) == float_bytes(reference_state) and half.stat().st_size < full.stat().st_size
    assert json.loads(half.with_name(half.name + ".json").read_text())["weights_dtype"] == "float16"
    reference, loaded = load_detector_checkpoint(full).model, load_detector_checkpoint(half).model
    for (name, a), b in zip(reference.state_dict().items(), loaded.state_dict().values(), strict=True):
        assert b.dtype == a.dtype, name  # cast back to the model's dtype on load
        if a.is_floating_point():
            torch.testing.assert_close(b, a, rtol=1e-3, atol=1e-4)
    assert evaluate(half, data, image_size=SIZE)["map50"] == pytest.approx(
        evaluate(full, data, image_size=SIZE)["map50"], abs=0.02
    )


def test_onnx_with_the_wrong_input_shape_is_a_clear_error(trained, capsys) -> None:
    _, onnx, data = trained
    assert main(["evaluate", "--weights", str(onnx), "--data", str(data), "--image-size", "224"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(onnx) in err and "[1, 3, 224, 224]" in err


def test_missing_and_corrupt_weights_are_clear_errors(trained, tmp_path: Path, capsys) -> None:
    _, _, data = trained
    assert main(["evaluate", "--weights", str(tmp_path / "none.onnx"), "--data", str(data)]) == 2
    assert "no such file" in capsys.readouterr().err
    bad = tmp_path / "bad.onnx"
    bad.write_bytes(b"garbage")
    assert main(["evaluate", "--weights", str(bad), "--data", str(data)]) == 2
    assert "onnxruntime cannot load it" in capsys.readouterr().err
    assert main(["export", "--weights", str(tmp_path / "none.ckpt"), "--out", str(tmp_path / "x.onnx")]) == 2
    assert "no such checkpoint" in capsys.readouterr().err


def test_predict_on_a_folder_and_a_video(trained, tmp_path: Path) -> None:
    import cv2

    ckpt, onnx, data = trained
    folder = data / "images" / "val"
    out = tmp_path / "pred"
    assert main(["predict", "--weights", str(onnx), "--source", str(folder), "--out", str(out)]) == 0
    result = json.loads((out / "predictions.json").read_text())
    assert len(result["frames"]) == len(list(folder.glob("*.png")))
    assert sum(len(f["detections"]) for f in result["frames"]) > 0
    assert len(list((out / "annotated").glob("*.png"))) == len(result["frames"])
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (SIZE, SIZE))
    for path in sorted(folder.glob("*.png"))[:3]:
        writer.write(cv2.imread(str(path)))
    writer.release()
    out = tmp_path / "pred_video"
    assert (
        main(["predict", "--weights", str(ckpt), "--source", str(video), "--out", str(out), "--image-size", "64"]) == 0
    )
    frames = json.loads((out / "predictions.json").read_text())["frames"]
    assert [f["source"] for f in frames] == ["frame_000000", "frame_000001", "frame_000002"]


def test_predict_bad_sources_are_clear_errors(trained, tmp_path: Path, capsys) -> None:
    _, onnx, _ = trained
    (tmp_path / "broken.mp4").write_bytes(b"not a video")
    assert main(["predict", "--weights", str(onnx), "--source", str(tmp_path / "broken.mp4")]) == 2
    assert "cannot read a frame" in capsys.readouterr().err
    (tmp_path / "imgs").mkdir()
    (tmp_path / "imgs" / "a.png").write_bytes(b"garbage")
    assert (
        main(["predict", "--weights", str(onnx), "--source", str(tmp_path / "imgs"), "--out", str(tmp_path / "o")]) == 2
    )
    assert "a.png: corrupt or unreadable image" in capsys.readouterr().err


def test_detector_box_providers_agree_between_onnx_and_checkpoint(trained) -> None:
    import numpy as np

    from edgenavmamba.data.yolo import read_image
    from edgenavmamba.navigation.providers import CheckpointBoxes, OnnxBoxes, make_provider

    ckpt, onnx, data = trained
    from_onnx, from_ckpt = OnnxBoxes(onnx), CheckpointBoxes(ckpt, image_size=SIZE)
    found = 0
    for path in sorted((data / "images" / "val").glob("*.png")):
        image = read_image(path)
        a, b = from_onnx(image, {}), from_ckpt(image, {})
        assert a.shape == (3, 4) and ((a >= 0) & (a <= 1)).all()
        np.testing.assert_allclose(a, b, atol=1e-4)
        found += int(a.any())
    assert found > 0
    with pytest.raises(Exception, match="unknown detector"):
        make_provider("yolo:x")


def test_pr_curves_average_to_the_ap_and_plot(trained, tmp_path: Path, capsys) -> None:
    ckpt, _, data = trained
    result = evaluate(ckpt, data, image_size=SIZE, with_pr_curve=True)
    curves = result["pr_curve"]
    assert curves["iou"] == 0.5 and len(curves["recall"]) == 101
    assert set(curves["per_class"]) == set(result["per_class"])
    for name, curve in curves["per_class"].items():
        precision = curve["precision"]
        assert all(a >= b for a, b in itertools.pairwise(precision)), name  # COCO interpolates
        assert abs(sum(precision) / 101 - result["per_class"][name]["ap50"]) <= 1e-3, name  # AP is its mean
    out = tmp_path / "pr.png"
    args = ["evaluate", "--weights", str(ckpt), "--data", str(data), "--image-size", str(SIZE), "--pr-curve", str(out)]
    assert main(args) == 0
    assert out.read_bytes().startswith(b"\x89PNG") and f"wrote {out}" in capsys.readouterr().out
    assert main([*args[:-1], str(tmp_path / "pr.jpg")]) == 2
    assert "name a .png file" in capsys.readouterr().err
