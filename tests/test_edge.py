"""The edge runtime (edgenavmamba.edge; edgenav run, bench, export --int8): onnxruntime, numpy and OpenCV.

Real pieces throughout: a tiny detector exported with the project's export code, the shipped SB3
policy exported to ONNX, MiniWorld frames recorded from an episode driven by the torch path.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import cv2
import numpy as np
import onnx
import pytest

import edgenavmamba
from edgenavmamba.cli import main
from edgenavmamba.edge import EdgePipeline, MissingModelCardWarning, OnnxDetector, box_state, frames
from edgenavmamba.edge import power as pw
from edgenavmamba.edge.quantize import (
    CALIBRATION_METHODS,
    QUANTIZED_OP_TYPES,
    activations_after,
    int8_runs,
    low_gain_nodes,
    quantize_int8,
    unfused_quantized_nodes,
)

SIZE = 64  # detector input
RENDER = 96  # recorded frames (resized to SIZE by both paths)
STEPS = 16
GOAL_BOX = 1  # the episode's goal box (its class is the state's goal)
DATA = Path(__file__).parent / "data"
SHIPPED_POLICY = Path(edgenavmamba.__file__).parent / "weights" / "ppo_three_boxes.zip"
#: What the edge runtime must run without (made un-importable in a subprocess).
BLOCKED = ("torch", "torchvision", "lightning", "timm", "gymnasium", "miniworld", "stable_baselines3", "pyglet")


class Recording:
    """A box provider that keeps the frames it is given (and the boxes it gave back)."""

    def __init__(self, provider) -> None:
        self.provider, self.images, self.boxes = provider, [], []

    def __call__(self, image: np.ndarray, info: dict) -> np.ndarray:
        boxes = self.provider(image, info)
        self.images.append(image.copy())
        self.boxes.append(boxes.copy())
        return boxes


@pytest.fixture(scope="module")
def edge(tmp_path_factory: pytest.TempPathFactory) -> SimpleNamespace:
    """A tiny detector (random weights, a sharpened head so that boxes come and go), its checkpoint
    and ONNX export; the shipped policy as ONNX; and the frames of an episode run by the torch path
    (checkpoint detector in BoxStateWrapper, SB3 ``predict(deterministic=True)``), with its actions."""
    import torch

    from edgenavmamba.envs.navigation import make_goal_env
    from edgenavmamba.navigation.memory import PolicyActor
    from edgenavmamba.navigation.providers import CheckpointBoxes
    from edgenavmamba.navigation.train import export_policy_onnx, load_policy
    from edgenavmamba.training import DetectorModule

    root = tmp_path_factory.mktemp("edge")
    torch.manual_seed(1)
    module = DetectorModule(model="edgenavmamba_tiny")
    with torch.no_grad():
        module.model.head.predict.weight[4:].normal_(0.0, 10.0)
        module.model.head.predict.bias.zero_()
    ckpt = root / "tiny.ckpt"
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams)}, ckpt)
    detector = root / "tiny.onnx"
    assert main(["export", "--weights", str(ckpt), "--out", str(detector), "--image-size", str(SIZE)]) == 0
    ppo = load_policy(SHIPPED_POLICY)
    policy = export_policy_onnx(ppo, root / "policy.onnx")
    actor = PolicyActor(ppo)  # with the shipped policy's memory, whatever it is

    provider = CheckpointBoxes(ckpt, image_size=SIZE)
    env = make_goal_env("three_boxes", image_size=(RENDER, RENDER), provider=provider)
    try:
        for seed in range(5, 25):  # the first episode in which the random detector sees a box
            recording, actions = Recording(provider), []
            env.provider = recording
            actor.reset()
            state, info = env.reset(seed=seed, options={"goal": GOAL_BOX})
            for _ in range(STEPS):
                action = actor(state, deterministic=True)
                actions.append(action)
                state, _, terminated, truncated, _ = env.step(action)
                if terminated or truncated:
                    break
            if len(actions) >= 8 and any(b.any() for b in recording.boxes[: len(actions)]):
                break
    finally:
        env.close()
    folder = root / "frames"
    folder.mkdir()
    for i, image in enumerate(recording.images[: len(actions)]):
        cv2.imwrite(str(folder / f"{i:04d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    yolo = root / "yolo"  # a YOLO-layout folder to calibrate int8 on (images/train)
    shutil.copytree(folder, yolo / "images" / "train")
    return SimpleNamespace(root=root, ckpt=ckpt, detector=detector, policy=policy, frames=folder, yolo=yolo,
                           actions=actions, boxes=recording.boxes[: len(actions)], goal=info["goal"])  # fmt: skip


STACK = 3  # states a stacked policy sees


@pytest.fixture(scope="module")
def stacked(edge) -> SimpleNamespace:
    """A policy trained (briefly) on a stack of its last STACK states, as ONNX; and the frames of an
    episode that it drives by the torch path (checkpoint detector in BoxStateWrapper, SB3's
    VecFrameStack, ``predict(deterministic=True)``), with its observations and actions."""
    import torch
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    from edgenavmamba.envs.navigation import make_goal_env
    from edgenavmamba.navigation.config import EnvConfig, EvalConfig, MemoryConfig, NavTrainConfig, PPOConfig
    from edgenavmamba.navigation.providers import CheckpointBoxes
    from edgenavmamba.navigation.train import export_policy_onnx, load_policy, train_policy

    root = edge.root / "stacked"
    config = NavTrainConfig(scenario="one_box", total_timesteps=128, n_envs=1, env=EnvConfig((32, 32), 30),
                            ppo=PPOConfig(batch_size=32, n_steps=64, n_epochs=1), memory=MemoryConfig("stack", STACK),
                            eval=EvalConfig(episodes=1, every_steps=10**6))  # fmt: skip
    ppo = load_policy(train_policy(config, root / "run", progress=False))
    torch.manual_seed(5)  # a brief training turns one way whatever it sees: random actor weights vary the actions
    with torch.no_grad():
        for weight in [*ppo.policy.mlp_extractor.policy_net.parameters(), *ppo.policy.action_net.parameters()]:
            weight.normal_(0.0, 1.0)
    policy = export_policy_onnx(ppo, root / "policy.onnx")

    recording = Recording(CheckpointBoxes(edge.ckpt, image_size=SIZE))
    inner = DummyVecEnv([lambda: make_goal_env("three_boxes", image_size=(RENDER, RENDER), provider=recording)])
    inner.seed(5)
    inner.set_options({"goal": GOAL_BOX})
    env = VecFrameStack(inner, STACK)
    observations, actions = [], []
    try:
        observation = env.reset()
        goal = inner.envs[0].goal
        for _ in range(STEPS):
            observations.append(observation[0].copy())
            actions.append(int(ppo.predict(observation, deterministic=True)[0][0]))
            observation, _, dones, _ = env.step(np.array(actions[-1:]))
            if dones[0]:
                break
    finally:
        env.close()
    folder = root / "frames"
    folder.mkdir()
    for i, image in enumerate(recording.images[: len(actions)]):
        cv2.imwrite(str(folder / f"{i:04d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return SimpleNamespace(policy=policy, frames=folder, observations=observations, actions=actions, goal=goal)


# --------------------------------------------------------------------------------------------
# parity with the torch path, and the pipeline's API
# --------------------------------------------------------------------------------------------
def test_edge_runtime_gives_the_boxes_and_actions_of_the_torch_path(edge) -> None:
    pipeline = EdgePipeline(edge.detector, edge.policy, goal=edge.goal)
    results = list(pipeline.stream(edge.frames))
    assert len(results) == len(edge.actions) >= 8
    for result, boxes in zip(results, edge.boxes, strict=True):
        np.testing.assert_allclose(result.boxes, boxes, atol=1e-4)
    assert [r.action for r in results] == edge.actions
    assert sum(int(b.any()) for b in edge.boxes) > 0, "no box was ever detected: the comparison says little"
    assert results[0].state[15:].tolist() == [0, 0, 0] and results[0].state[12 + edge.goal] == 1
    np.testing.assert_array_equal(results[1].state, box_state(results[1].boxes, edge.goal, results[0].action))
    assert {"preprocess", "detector", "decode", "policy", "total"} == set(results[0].latency_ms)


def test_a_stacked_policy_on_the_edge_sees_and_does_what_it_did_in_torch(edge, stacked) -> None:
    """ONNX + the pipeline's StateStack against the torch path's VecFrameStack, frame by frame."""
    from edgenavmamba.edge.state import StateStack

    pipeline = EdgePipeline(edge.detector, stacked.policy, goal=stacked.goal)
    assert (pipeline.policy.memory, pipeline.policy.frames, pipeline.policy.input_size) == ("stack", STACK, 18 * STACK)
    results = list(pipeline.stream(stacked.frames))
    assert len(results) == len(stacked.actions) >= 8
    stack = StateStack(STACK, 18)
    for result, observation in zip(results, stacked.observations, strict=True):
        np.testing.assert_allclose(stack.push(result.state), observation, atol=1e-4)
    assert stacked.observations[0][: 18 * (STACK - 1)].tolist() == [0.0] * 18 * (STACK - 1)  # zero-filled
    assert [r.action for r in results] == stacked.actions and len(set(stacked.actions)) > 1
    pipeline.reset()  # a new episode: zero-filled again, so the same actions
    assert [r.action for r in pipeline.stream(stacked.frames)] == stacked.actions


def test_policy_memory_metadata_that_does_not_fit_is_a_one_line_error(edge, stacked, tmp_path: Path, capsys) -> None:
    from edgenavmamba.edge.policy import METADATA_KEYS

    def with_metadata(name: str, **values: str) -> Path:
        model = onnx.load(str(stacked.policy))
        props = {p.key: p.value for p in model.metadata_props} | {METADATA_KEYS[k]: v for k, v in values.items()}
        del model.metadata_props[:]
        onnx.helper.set_model_props(model, props)
        onnx.save(model, str(tmp_path / name))
        return tmp_path / name

    for policy, error in [
        (with_metadata("lstm.onnx", kind="lstm"), "lstm.onnx: a policy with memory 'lstm' does not run on the edge"),
        (with_metadata("two.onnx", frames="2"), "two.onnx: its metadata says 2 stacked state(s) of 18 values, but"),
        (with_metadata("none.onnx", kind="none"), "none.onnx: its metadata says memory none with 3 stacked state(s)"),
    ]:
        args = ["run", "--detector", str(edge.detector), "--policy", str(policy), "--source", str(edge.frames)]
        assert main(args) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and error in err and "Traceback" not in err


def test_run_calls_back_per_frame_and_stops_when_told(edge, tmp_path: Path) -> None:
    pipeline = EdgePipeline(edge.detector, edge.policy, goal=("red", "blue", "black")[edge.goal])
    seen = []
    summary = pipeline.run(edge.frames, on_action=lambda r: seen.append(r.index) or len(seen) < 3)
    assert seen == [0, 1, 2] and summary.frames == 3 and sum(summary.actions.values()) == 3
    video = tmp_path / "clip.avi"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 5, (RENDER, RENDER))
    for path in sorted(edge.frames.glob("*.png"))[:4]:
        writer.write(cv2.imread(str(path)))
    writer.release()
    pipeline.reset(goal="red")
    assert [r.source for r in pipeline.stream(video)] == [f"frame_{i:06d}" for i in range(4)]
    assert pipeline.run(edge.frames, max_frames=2).frames == 2


def test_edgenav_run_json_lines(edge, capsys) -> None:
    args = ["run", "--detector", str(edge.detector), "--policy", str(edge.policy), "--source", str(edge.frames)]
    assert main([*args, "--goal", ("red", "blue", "black")[edge.goal], "--json", "--max-frames", "5"]) == 0
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert [line["frame"] for line in lines] == list(range(5))
    assert [line["action_id"] for line in lines] == edge.actions[:5]
    assert set(lines[0]) == {"frame", "source", "action", "action_id", "boxes", "latency_ms"}
    assert set(lines[0]["boxes"]) == {"red", "blue", "black"}
    assert "FPS" in captured.err
    assert main([*args, "--max-frames", "2"]) == 0
    assert "2 frames" in capsys.readouterr().out


def test_a_detector_without_its_card_warns_and_assumes_imagenet(edge, tmp_path: Path) -> None:
    bare = tmp_path / "bare.onnx"
    shutil.copy(edge.detector, bare)
    with pytest.warns(MissingModelCardWarning, match="no model card"):
        detector = OnnxDetector(bare)
    image = next(frames(edge.frames))[1]
    np.testing.assert_array_equal(detector.boxes(image), OnnxDetector(edge.detector).boxes(image))


def test_one_state_one_class_list_one_detector() -> None:
    from edgenavmamba.edge import detector, state
    from edgenavmamba.envs import navigation, scene
    from edgenavmamba.navigation import providers

    assert scene.CLASS_NAMES is state.CLASS_NAMES and navigation.ACTIONS is state.ACTIONS
    assert providers.OnnxBoxes is detector.OnnxDetector
    assert providers.best_box_per_class is detector.best_box_per_class
    boxes = np.arange(12, dtype=np.float32).reshape(3, 4) / 12
    assert box_state(boxes, 2, None).tolist() == [*boxes.reshape(-1).tolist(), 0, 0, 1, 0, 0, 0]
    assert box_state(boxes, 0, 1)[12:].tolist() == [1, 0, 0, 0, 1, 0]


# --------------------------------------------------------------------------------------------
# without torch
# --------------------------------------------------------------------------------------------
TORCH_FREE = """
import json, sys
for name in {blocked!r}:
    sys.modules[name] = None  # "import torch" now raises ImportError
from edgenavmamba.edge import EdgePipeline
pipeline = EdgePipeline({detector!r}, {policy!r}, goal={goal})
actions = [result.action for result in pipeline.stream({frames!r})]
from edgenavmamba.cli import main
for argv in (["--help"], ["run", "--help"], ["bench", "--help"]):
    try:
        main(argv)
    except SystemExit as exit:
        assert exit.code == 0, argv
rc = main(["run", "--detector", {detector!r}, "--policy", {policy!r}, "--source", {frames!r}, "--max-frames", "2"])
loaded = sorted(name for name in {blocked!r} if sys.modules.get(name) is not None)
print(json.dumps({{"actions": actions, "rc": rc, "loaded": loaded}}))
"""


def test_the_edge_runtime_and_edgenav_run_work_without_torch(edge) -> None:
    code = TORCH_FREE.format(blocked=BLOCKED, detector=str(edge.detector), policy=str(edge.policy),
                             frames=str(edge.frames), goal=edge.goal)  # fmt: skip
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout.splitlines()[-1])
    assert report == {"actions": edge.actions, "rc": 0, "loaded": []}


def test_importing_the_package_registers_the_variants_once_timm_is_imported() -> None:
    code = (
        "import sys, edgenavmamba; assert 'torch' not in sys.modules and 'timm' not in sys.modules\n"
        "import timm; print(type(timm.create_model('edgenavmamba_tiny')).__name__)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "EdgeNavMamba"


# --------------------------------------------------------------------------------------------
# int8 and the benchmark
# --------------------------------------------------------------------------------------------
def test_int8_from_a_checkpoint_is_a_qdq_model_that_runs(edge, tmp_path: Path) -> None:
    out = tmp_path / "tiny_int8.onnx"
    argv = ["export", "--weights", str(edge.ckpt), "--int8", "--calib-data", str(edge.yolo), "--out", str(out)]
    assert main([*argv, "--image-size", str(SIZE), "--int8-min-intensity", "0"]) == 0  # the tiny model is small
    ops = {node.op_type for node in onnx.load(str(out)).graph.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops and "ConvInteger" not in ops
    card = json.loads(out.with_name(out.name + ".json").read_text())
    assert card["precision"] == "int8" and card["input"]["shape"] == [1, 3, SIZE, SIZE]
    quant = card["quantization"]
    assert quant["format"] == "QDQ" and quant["per_channel"] and quant["calibration_images"] == len(edge.actions)
    assert quant["slimmed"] and quant["nodes_quantized"] > 0 and quant["activation_type"] == "QUInt8"
    # What stays quantized is what this onnxruntime runs as int8 kernels.
    assert unfused_quantized_nodes(out) == []
    detector = OnnxDetector(out)
    boxes = detector.boxes(next(frames(edge.frames))[1])
    assert boxes.shape == (3, 4) and np.isfinite(boxes).all()
    assert EdgePipeline(out, edge.policy).run(edge.frames, max_frames=2).frames == 2


def test_int8_of_convolutions_only_keeps_the_scan_projections_float(edge, tmp_path: Path) -> None:
    out = tmp_path / "tiny_conv_int8.onnx"
    argv = ["export", "--weights", str(edge.ckpt), "--int8", "--calib-data", str(edge.yolo), "--out", str(out)]
    assert main([*argv, "--image-size", str(SIZE), "--int8-min-intensity", "0", "--int8-op-types", "Conv"]) == 0
    graph = onnx.load(str(out)).graph  # slimmed: nodes have no names, so go by the dequantized weights
    dequantized = {name for node in graph.node if node.op_type == "DequantizeLinear" for name in node.output}
    weighted = [node for node in graph.node if node.op_type in ("Conv", "MatMul", "Gemm") and len(node.input) > 1]
    assert {node.op_type for node in weighted if node.input[1] in dequantized} == {"Conv"}
    assert json.loads(out.with_name(out.name + ".json").read_text())["quantization"]["op_types_quantized"] == ["Conv"]


def test_int8_keeps_the_named_modules_float_and_records_its_calibration(edge, tmp_path: Path, capsys) -> None:
    def export(name: str, *options: str) -> dict:
        out = tmp_path / f"{name}_int8.onnx"
        argv = ["export", "--weights", str(edge.detector), "--int8", "--calib-data", str(edge.yolo), "--out", str(out)]
        assert main([*argv, "--int8-min-intensity", "0", *options]) == 0
        return json.loads(out.with_name(out.name + ".json").read_text())["quantization"]

    plain = export("plain")
    kept = export("kept", "--int8-keep-float", "head.predict", "--int8-calibration", "percentile")
    assert plain["calibrate_method"] == "MinMax" and plain["modules_kept_float"] == []
    assert kept["calibrate_method"] == "Percentile" and kept["modules_kept_float"] == ["head.predict"]
    assert kept["nodes_quantized"] == plain["nodes_quantized"] - 1  # the head's output conv
    assert kept["nodes_kept_float"] == plain["nodes_kept_float"] + 1
    out = tmp_path / "typo_int8.onnx"
    argv = ["export", "--weights", str(edge.detector), "--int8", "--calib-data", str(edge.yolo), "--out", str(out)]
    assert main([*argv, "--int8-min-intensity", "0", "--int8-keep-float", "head.predcit"]) == 2
    error = capsys.readouterr().err
    assert "no layer of module 'head.predcit'" in error and len(error.strip().splitlines()) == 1
    assert not out.exists()


def test_the_cli_offers_every_calibration_method_the_quantizer_knows() -> None:
    from edgenavmamba.cli import build_parser

    export = build_parser()._subparsers._group_actions[0].choices["export"]
    option = next(action for action in export._actions if "--int8-calibration" in action.option_strings)
    assert option.choices == list(CALIBRATION_METHODS) and option.default in CALIBRATION_METHODS


@pytest.fixture(scope="module")
def dense_relu_tiny(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny detector with ReLU and a dense 3x3 head of two layers, exported to ONNX (no card)."""
    import torch

    from edgenavmamba.export import export_onnx
    from edgenavmamba.models import create_detector

    torch.manual_seed(0)
    model = create_detector("edgenavmamba_tiny", conv_act="relu", head_conv="dense", head_dim=16, head_depth=2)
    return export_onnx(model, tmp_path_factory.mktemp("dense") / "relu.onnx", (SIZE, SIZE)).path


def test_int8_runs_group_the_layers_that_pass_int8_values(dense_relu_tiny: Path) -> None:
    fp32 = dense_relu_tiny
    runs = int8_runs(fp32)
    graph = onnx.load(str(fp32)).graph
    weights = {t.name: list(t.dims) for t in graph.initializer}
    layers = {n.name: weights[n.input[1]] for n in graph.node if n.op_type == "Conv"}
    in_runs = [name for run in runs for name in run.layers]
    assert len(in_runs) == len(set(in_runs))
    # The RGB stem's 3x3x3 sums are too short, and depthwise convs stay float.
    convs = [layers[n] for n in in_runs if n in layers]
    assert convs and not [w for w in convs if w[1:] == [3, 3, 3] or w[1] == 1]
    # The dense head's 3x3 convs (16 x 16 x 3 x 3 = 144 products per output) hand int8 values on
    # through folded Relus: one run, whose only boundary is its input and its last output.
    tower = max(runs, key=lambda run: len(run.layers))
    dense = [n for n in tower.layers if layers.get(n) == [16, 16, 3, 3]]
    assert len(dense) >= 2
    maps = {v.name: [d.dim_value for d in v.type.tensor_type.shape.dim] for v in
            onnx.shape_inference.infer_shapes(onnx.load(str(fp32))).graph.value_info}  # fmt: skip
    one_map = int(np.prod(maps[next(n.output[0] for n in graph.node if n.name == dense[0])]))
    assert tower.boundary_values == 2 * one_map  # in and out; the values passed inside are free
    assert runs == sorted(runs, key=lambda run: -run.intensity)
    # Everything outside the chosen runs stays float, the MatMuls with the weight on the left too.
    weight_on_left = [n.name for n in graph.node if n.op_type == "MatMul" and n.input[0] in weights]
    everything = low_gain_nodes(fp32, QUANTIZED_OP_TYPES, float("inf"))
    assert weight_on_left and set(weight_on_left) <= set(everything)
    assert set(in_runs) <= set(everything) and low_gain_nodes(fp32, QUANTIZED_OP_TYPES, 0) == []
    chosen = low_gain_nodes(fp32, QUANTIZED_OP_TYPES, tower.intensity)
    assert set(tower.layers).isdisjoint(chosen) and set(weight_on_left) <= set(chosen)


def test_int8_folds_only_the_relus_after_its_quantized_layers(dense_relu_tiny: Path, edge, tmp_path: Path) -> None:
    fp32 = dense_relu_tiny
    tower = max(int8_runs(fp32), key=lambda run: len(run.layers))
    folded = activations_after(fp32, set(tower.layers))
    assert folded  # conv -> BN (folded by the export) -> lone ReLU
    with pytest.warns(MissingModelCardWarning):
        out = quantize_int8(fp32, tmp_path / "relu_int8.onnx", edge.yolo, min_intensity=tower.intensity)
    card = json.loads(out.with_name(out.name + ".json").read_text())["quantization"]
    assert card["nodes_quantized"] == len(tower.layers) and card["min_intensity"] == tower.intensity
    # A folded Relu is gone from the graph (its int8 conv's output range starts at 0); the others stay.
    before = {n.name for n in onnx.load(str(fp32)).graph.node if n.op_type == "Relu"}
    after = sum(n.op_type == "Relu" for n in onnx.load(str(out)).graph.node)
    assert card["relus_folded"] == len(folded) == len(before) - after
    assert unfused_quantized_nodes(out) == []


def test_int8_that_would_quantize_nothing_is_a_one_line_error(edge, tmp_path: Path, capsys) -> None:
    out = tmp_path / "none_int8.onnx"
    argv = ["export", "--weights", str(edge.detector), "--int8", "--calib-data", str(edge.yolo), "--out", str(out)]
    assert main([*argv, "--int8-min-intensity", str(10**9)]) == 2
    error = capsys.readouterr().err
    assert "lower --int8-min-intensity" in error and len(error.strip().splitlines()) == 1
    assert not out.exists() and not list(tmp_path.glob(".partial.*"))


def test_a_failed_quantization_leaves_the_existing_file(edge, tmp_path: Path, capsys) -> None:
    target = tmp_path / "model_int8.onnx"
    target.write_bytes(b"a good model")
    empty = tmp_path / "empty"
    empty.mkdir()
    argv = ["export", "--weights", str(edge.detector), "--int8", "--out", str(target)]
    assert main([*argv, "--calib-data", str(empty)]) == 2
    assert "no images" in capsys.readouterr().err
    assert main(argv) == 2
    assert "--int8 needs --calib-data" in capsys.readouterr().err
    assert target.read_bytes() == b"a good model" and sorted(p.name for p in tmp_path.iterdir()) == [
        "empty",
        "model_int8.onnx",
    ]


ROW_KEYS = {"model", "precision", "threads", "latency_ms_p50", "latency_ms_p90", "latency_ms_mean", "file_mb",
            "params", "macs_no_scan", "macs_with_scan", "throughput_per_s", "cpu_ms_per_inference", "untrained",
            "energy_mj_per_inference"}  # fmt: skip


def test_bench_times_fp32_and_int8_at_one_and_two_threads(edge, tmp_path: Path, capsys) -> None:
    from edgenavmamba.edge.bench import add_ratios, markdown_table

    out = tmp_path / "edge_bench.json"
    argv = ["bench", "--models", str(edge.detector), "--int8", "--calib-data", str(edge.yolo)]
    argv += ["--int8-min-intensity", "0", "--threads", "1", "2"]
    assert main([*argv, "--repeats", "3", "--warmup", "1", "--out", str(out), "--json"]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record == json.loads(out.read_text())
    assert {"command", "commit", "date", "machine", "benchmark", "rows"} <= set(record)
    rows = record["rows"]
    assert [(r["precision"], r["threads"]) for r in rows] == [("fp32", 1), ("int8", 1), ("fp32", 2), ("int8", 2)]
    for row in rows:
        assert ROW_KEYS <= set(row) and row["model"] == "edgenavmamba_tiny"
        assert row["latency_ms_p50"] <= row["latency_ms_p90"] and row["energy_mj_per_inference"] is None
        assert row["params"] == 24_480 and row["macs_with_scan"] > row["macs_no_scan"] > 0
    assert rows[1]["file_mb"] < rows[0]["file_mb"] and rows[1]["vs_fp32"]["file_mb"] < 1
    # Ratios to the teacher, when there is one: a made-up teacher four times the size.
    teacher = [{**r, "model": "edgenavmamba_teacher", "params": 4 * r["params"]} for r in rows]
    rows = [{k: v for k, v in r.items() if k != "vs_fp32"} for r in rows] + teacher
    add_ratios(rows)
    assert [r["vs_teacher"]["params"] for r in rows[:4]] == [0.25] * 4 and "vs_teacher" not in rows[4]
    assert rows[0]["vs_teacher"]["latency_ms_p50"] == 1.0
    assert "| `edgenavmamba_tiny` | fp32 | 1 |" in markdown_table(record)


def test_bench_exports_untrained_variants(edge, tmp_path: Path, capsys) -> None:
    out = tmp_path / "b.json"
    argv = ["bench", "--variants", "edgenavmamba_tiny", "--image-size", "32", "--threads", "1", "--repeats", "2"]
    assert main([*argv, "--warmup", "0", "--out", str(out)]) == 0
    assert "(untrained)" in capsys.readouterr().out
    (row,) = json.loads(out.read_text())["rows"]
    assert row["untrained"] and row["input_size"] == [32, 32] and row["figures_from"] == "torch profile"


# --------------------------------------------------------------------------------------------
# power readers, on recorded samples
# --------------------------------------------------------------------------------------------
def test_tegrastats_lines() -> None:
    orin = [line for line in (DATA / "tegrastats_orin_nano.txt").read_text().splitlines() if line[:1] != "#"]
    rails = pw.parse_tegrastats(orin[0])
    assert rails == {"VDD_IN": 5.012, "VDD_CPU_GPU_CV": 0.786, "VDD_SOC": 1.414}
    assert pw.total_power_w(rails) == 5.012 and pw.total_power_w(pw.parse_tegrastats(orin[1])) == 7.388
    nano = (DATA / "tegrastats_nano_jp4.txt").read_text().splitlines()[-1]
    assert pw.parse_tegrastats(nano) == {"POM_5V_IN": 2.133, "POM_5V_GPU": 0.0, "POM_5V_CPU": 0.407}
    assert pw.parse_tegrastats("RAM 1640/3964MB CPU [8%@1479]") == {}


def test_ina3221_sysfs_both_drivers() -> None:
    orin = pw.parse_ina3221_sysfs(pw.parse_grep_dump((DATA / "jetson_orin_ina3221_hwmon.txt").read_text()))
    assert orin == pytest.approx({"VDD_IN": 5.072 * 0.988, "VDD_CPU_GPU_CV": 5.064 * 0.160, "VDD_SOC": 5.064 * 0.289})
    assert pw.total_power_w(orin) == pytest.approx(5.011, abs=1e-3)  # in4-7 / curr4 (shunts, sums) left out
    nano = pw.parse_ina3221_sysfs(pw.parse_grep_dump((DATA / "jetson_nano_ina3221x_iio.txt").read_text()))
    assert nano == {"POM_5V_IN": 2.335, "POM_5V_GPU": 0.0, "POM_5V_CPU": 0.553}
    assert pw.total_power_w(nano) == 2.335


def test_pi5_pmic_read_adc() -> None:
    rails = pw.parse_pmic_read_adc((DATA / "rpi5_pmic_read_adc.txt").read_text())
    assert len(rails) == 12 and "EXT5V" not in rails and "BATT" not in rails
    assert rails["VDD_CORE"] == pytest.approx(0.88 * 2.0132)
    assert pw.total_power_w(rails) == pytest.approx(sum(rails.values())) and 2.0 < pw.total_power_w(rails) < 3.0


def test_sysfs_reader_and_sampler_on_a_recorded_tree(tmp_path: Path) -> None:
    files = pw.parse_grep_dump((DATA / "jetson_orin_ina3221_hwmon.txt").read_text())
    for path, content in files.items():  # the dump, laid out as files again
        target = tmp_path / path.removeprefix("/sys/bus/i2c/drivers/")
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(content + "\n")
    reader = pw.JetsonSysfsReader(str(tmp_path / "ina3221*" / "*"))
    assert set(reader.rails) == {"VDD_IN", "VDD_CPU_GPU_CV", "VDD_SOC"}
    with pw.PowerSampler(reader, interval_s=0.01) as sampler:
        while len(sampler.samples) < 3:
            time.sleep(0.005)
    assert sampler.mean_w == pytest.approx(5.072 * 0.988)


@pytest.mark.parametrize(("kind", "tool"), [("jetson", "tegrastats"), ("rpi5", "vcgencmd")])
def test_no_power_counters_is_a_one_line_error(edge, kind: str, tool: str, capsys) -> None:
    if shutil.which(tool):
        pytest.skip(f"{tool} is installed: this is a {kind}")
    assert main(["bench", "--models", str(edge.detector), "--power", kind]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"--power {kind}" in err


# --------------------------------------------------------------------------------------------
# bad input: one line naming the file, exit 2
# --------------------------------------------------------------------------------------------
def _graph(path: Path, input_shape: list[int], output_shape: list[int]) -> Path:
    from onnx import TensorProto, helper

    graph = helper.make_graph(
        [helper.make_node("Identity", ["images"], ["predictions"])],
        "bad",
        [helper.make_tensor_value_info("images", TensorProto.FLOAT, input_shape)],
        [helper.make_tensor_value_info("predictions", TensorProto.FLOAT, output_shape)],
    )
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), str(path))
    return path


def test_bad_models_and_sources_are_one_line_errors(edge, tmp_path: Path, capsys, monkeypatch) -> None:
    from edgenavmamba.edge import pipeline

    def run(detector=edge.detector, policy=edge.policy, source=edge.frames) -> str:
        assert main(["run", "--detector", str(detector), "--policy", str(policy), "--source", str(source)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("edgenav: error: ") and "Traceback" not in err
        return err

    assert "none.onnx: no such ONNX detector" in run(detector=tmp_path / "none.onnx")
    assert "none.onnx: no such ONNX policy" in run(policy=tmp_path / "none.onnx")
    (tmp_path / "garbage.onnx").write_bytes(b"garbage")
    assert "garbage.onnx: onnxruntime cannot load" in run(detector=tmp_path / "garbage.onnx")
    gray = _graph(tmp_path / "gray.onnx", [1, 1, SIZE, SIZE], [1, 1, SIZE, SIZE])
    assert "gray.onnx: a detector takes one input (1, 3, height, width)" in run(detector=gray)
    wrong_out = _graph(tmp_path / "image_out.onnx", [1, 3, SIZE, SIZE], [1, 3, SIZE, SIZE])
    assert "image_out.onnx: a detector for 3 classes gives one output" in run(detector=wrong_out)
    assert "a policy takes one input (1, state size)" in run(policy=edge.detector)
    broken = tmp_path / "broken.mp4"
    broken.write_bytes(b"not a video")
    assert "broken.mp4: cannot read a frame from this video" in run(source=broken)
    (tmp_path / "imgs").mkdir()
    (tmp_path / "imgs" / "a.png").write_bytes(b"garbage")
    assert "a.png: corrupt or unreadable image" in run(source=tmp_path / "imgs")
    assert "no such file or folder" in run(source=tmp_path / "missing")
    assert "camera 9: cannot read a frame" in run(source=9)
    assert main(["run", "--detector", str(edge.detector), "--policy", str(edge.policy), "--source",
                 str(edge.frames), "--goal", "green"]) == 2  # fmt: skip
    assert "unknown goal 'green'" in capsys.readouterr().err
    monkeypatch.setattr(pipeline, "DEFAULT_DETECTOR", tmp_path / "edgenavmamba_student.onnx")
    assert main(["run", "--policy", str(edge.policy), "--source", str(edge.frames)]) == 2
    err = capsys.readouterr().err
    assert "edgenavmamba_student.onnx: no shipped model here" in err and "edgenav export" in err
