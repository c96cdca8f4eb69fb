"""The weights that ship with the package: the zoo is what a default path needs, every file agrees
with its source, and the shipped models are good (bounded quality checks, not timings)."""

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch
import yaml

from edgenavmamba.cli import main
from edgenavmamba.models import create_detector
from edgenavmamba.training.module import load_detector_checkpoint
from edgenavmamba.weights import (
    DEFAULT_DETECTOR,
    EDGE_STUDENT,
    EDGE_STUDENT_CKPT,
    EDGE_STUDENT_INT8,
    EDGE_STUDENT_ONNX,
    STUDENT_CKPT,
    TEACHER_CKPT,
    TEACHER_DFL_CKPT,
    TEACHER_STRIDE4_CKPT,
    WEIGHTS_DIR,
    policy_onnx,
    policy_zip,
)

SCENARIOS = ("one_box", "two_boxes", "three_boxes")
DETECTORS = (EDGE_STUDENT_ONNX, EDGE_STUDENT_CKPT, EDGE_STUDENT_INT8, STUDENT_CKPT, TEACHER_CKPT, TEACHER_STRIDE4_CKPT,
             TEACHER_DFL_CKPT)  # fmt: skip


@pytest.fixture(scope="module")
def small_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """48 generated images the shipped detectors never saw (another seed than data/shapes)."""
    from edgenavmamba.data.generate import GenerateConfig, generate_dataset

    data = tmp_path_factory.mktemp("quality") / "shapes"
    config = GenerateConfig(num_images=48, image_size=224, seed=7, val_fraction=0.5, test_fraction=0.0)
    generate_dataset(data, config, workers=1, progress=False)
    return data


def test_the_edge_recipe_trains_the_shipped_edge_students_variant() -> None:
    from edgenavmamba.cli import CONFIG_DIR

    config = yaml.safe_load((CONFIG_DIR / "edge_student.yaml").read_text())
    assert config["model"]["init_args"]["model"] == EDGE_STUDENT  # edgenav fit --config configs/edge_student.yaml


def test_the_zoo_is_what_the_default_paths_need() -> None:
    policies = {p.name for s in SCENARIOS for p in (policy_zip(s), policy_onnx(s))}
    detectors = {p.name for p in DETECTORS} | {f"{p.name}.json" for p in DETECTORS}
    files = [p for p in WEIGHTS_DIR.iterdir() if p.is_file() and p.suffix != ".py"]
    assert {p.name for p in files} == policies | detectors | {"README.md"}
    total = sum(p.stat().st_size for p in files)
    assert total <= 30e6, f"the package's weights take {total / 1e6:.1f} MB, over 30 MB"


def test_every_shipped_detector_has_a_card_naming_its_variant() -> None:
    variants = {EDGE_STUDENT_ONNX: EDGE_STUDENT, EDGE_STUDENT_CKPT: EDGE_STUDENT,
                EDGE_STUDENT_INT8: EDGE_STUDENT, STUDENT_CKPT: "edgenavmamba_student",
                TEACHER_CKPT: "edgenavmamba_teacher", TEACHER_STRIDE4_CKPT: "edgenavmamba_teacher_stride4",
                TEACHER_DFL_CKPT: "edgenavmamba_teacher_dfl"}  # fmt: skip
    for path, variant in variants.items():
        card = json.loads(path.with_name(path.name + ".json").read_text())
        assert card["variant"] == variant and card["classes"] == ["red", "blue", "black"]
        assert card["input"]["shape"] == [1, 3, 224, 224]
        assert "-dirty" not in card["git_commit"], f"{path.name}: exported from a clean commit"
    for ckpt in (path for path in variants if path.suffix == ".ckpt"):
        assert ckpt.stat().st_size < 12e6, "weights only: no optimizer state"
        module = load_detector_checkpoint(ckpt)  # weights_only=True, strict
        create_detector(module.hparams.model).load_state_dict(module.model.state_dict())


def test_the_edge_student_onnx_matches_its_checkpoint() -> None:
    module = load_detector_checkpoint(EDGE_STUDENT_CKPT)
    image = torch.randn(1, 3, 224, 224, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        expected = module.model(image).numpy()
    session = ort.InferenceSession(str(EDGE_STUDENT_ONNX), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(session.run(None, {"images": image.numpy()})[0], expected, atol=1e-4)


@pytest.mark.slow  # about 45 s: the teacher's ONNX export
def test_the_teacher_checkpoint_exports_an_onnx_that_matches_it(tmp_path: Path, capsys) -> None:
    out = tmp_path / "teacher.onnx"
    # At 64 px: the same weights, a graph with fewer scan chunks, so the export takes seconds.
    assert main(["export", "--weights", str(TEACHER_CKPT), "--out", str(out), "--image-size", "64"]) == 0
    module = load_detector_checkpoint(TEACHER_CKPT)
    image = torch.randn(1, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        expected = module.model(image).numpy()
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    np.testing.assert_allclose(session.run(None, {"images": image.numpy()})[0], expected, atol=1e-4)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_each_policy_onnx_chooses_the_actions_of_its_zip(scenario: str) -> None:
    from edgenavmamba.navigation.train import load_policy

    model = load_policy(policy_zip(scenario))
    session = ort.InferenceSession(str(policy_onnx(scenario)), providers=["CPUExecutionProvider"])
    states = np.random.default_rng(0).uniform(0, 1, (200, model.observation_space.shape[0])).astype(np.float32)
    logits = np.concatenate([session.run(None, {session.get_inputs()[0].name: s[None]})[0] for s in states])
    np.testing.assert_array_equal(logits.argmax(-1), model.predict(states, deterministic=True)[0])


def test_the_edge_student_finds_the_boxes_of_unseen_images(small_set: Path) -> None:
    from edgenavmamba.evaluate import evaluate

    fp32 = evaluate(EDGE_STUDENT_ONNX, small_set)
    int8 = evaluate(EDGE_STUDENT_INT8, small_set)
    assert fp32["images"] == 24
    assert fp32["map50"] >= 0.85 and fp32["map50_95"] >= 0.6, fp32
    # int8 of the backbone, the head float: within 0.01 of fp32 on the 550 test images; 24 images are noisier.
    drops = fp32["map50"] - int8["map50"], fp32["map50_95"] - int8["map50_95"]
    assert max(abs(d) for d in drops) <= 0.02, drops


def test_the_papers_student_finds_the_boxes_of_unseen_images(small_set: Path) -> None:
    from edgenavmamba.evaluate import evaluate

    result = evaluate(STUDENT_CKPT, small_set)  # val 0.965 / 0.884 on the 550 val images
    assert result["images"] == 24
    assert result["map50"] >= 0.85 and result["map50_95"] >= 0.6, result


def test_the_dfl_teacher_finds_the_boxes_of_unseen_images(small_set: Path) -> None:
    from edgenavmamba.evaluate import evaluate

    teacher, student = evaluate(TEACHER_DFL_CKPT, small_set), evaluate(EDGE_STUDENT_ONNX, small_set)
    assert teacher["images"] == 24
    assert teacher["map50"] >= 0.85 and teacher["map50_95"] >= 0.6, teacher
    # at least as accurate as its student on 550 test images; 24 images leave room for noise
    assert teacher["map50_95"] >= student["map50_95"] - 0.03, (teacher, student)


def test_the_one_box_policy_reaches_the_goal_on_fixed_seeds(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    args = ["navigate", "--scenario", "one_box", "--episodes", "10", "--detector", "oracle", "--image-size", "48"]
    assert main([*args, "--workers", "1", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["success_rate"] >= 0.8


def test_navigate_defaults_to_the_shipped_student(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # from any directory
    assert main(["navigate", "--scenario", "three_boxes", "--episodes", "1", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["detector"] == f"onnx:{DEFAULT_DETECTOR}" and result["episodes"] == 1
    assert DEFAULT_DETECTOR == EDGE_STUDENT_ONNX  # the edge runtime's default too (edgenav run)


def test_evaluate_defaults_to_the_shipped_student(small_set: Path, capsys) -> None:
    assert main(["evaluate", "--data", str(small_set), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["weights"] == str(DEFAULT_DETECTOR) and 0.0 <= result["map50_95"] <= result["map50"] <= 1.0


def test_the_misses_benchmark_counts_what_evaluate_misses(small_set: Path, tmp_path: Path) -> None:
    import importlib.util

    from edgenavmamba.evaluate import evaluate

    spec = importlib.util.spec_from_file_location("misses", Path(__file__).parents[1] / "benchmarks/detector_misses.py")
    misses_module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(misses_module)
    misses, total, _, size = misses_module.find_misses(DEFAULT_DETECTOR, str(small_set), "val")
    summary = misses_module.summarise(misses, total)
    by_side = evaluate(DEFAULT_DETECTOR, small_set)["recall_by_side"]
    found = sum(round(b["recall"] * b["boxes"]) for b in by_side.values() if b["boxes"])
    assert total == sum(b["boxes"] for b in by_side.values())
    assert summary["deployed"]["missed"] == total - found  # the same hits as evaluate's recall
    assert summary["any_confidence"]["missed"] <= summary["deployed"]["missed"]
    assert sum(summary["deployed"]["by_cause"].values()) == summary["deployed"]["missed"]
    if summary["any_confidence"]["missed"]:
        assert misses_module.draw_grid(misses, size, tmp_path / "misses.png").read_bytes().startswith(b"\x89PNG")


def test_the_nms_sweep_at_the_deployed_threshold_scores_what_evaluate_scores(small_set: Path) -> None:
    import importlib.util

    from edgenavmamba.evaluate import evaluate

    spec = importlib.util.spec_from_file_location("nms_sweep", Path(__file__).parents[1] / "benchmarks/nms_sweep.py")
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    outputs, targets = sweep.predictions_on(DEFAULT_DETECTOR, str(small_set), "val")
    at_deployed = sweep.score(outputs, targets, 0.45)
    reference = evaluate(DEFAULT_DETECTOR, small_set)
    assert at_deployed["map50"] == round(reference["map50"], 4)
    assert at_deployed["map50_95"] == round(reference["map50_95"], 4)
    assert sweep.score(outputs, targets, 0.95)["map50"] < at_deployed["map50"]  # duplicates kept: the threshold is used
