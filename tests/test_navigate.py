"""PPO training and evaluation episodes through `edgenav navigate`, at tiny sizes."""

import json
from pathlib import Path

import pytest
import yaml

import edgenavmamba
from edgenavmamba.cli import main

TINY = """
scenario: one_box
seed: 0
total_timesteps: 256
n_envs: {n_envs}
env: {{image_size: [32, 32], max_episode_steps: 30}}
oracle: {{noise_std: 0.01, dropout: 0.05}}
ppo: {{learning_rate: 3.0e-4, batch_size: 32, n_steps: 64, n_epochs: 2}}
eval: {{episodes: 2, every_steps: 128, seed: 1000}}
"""


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("nav")
    config = root / "tiny.yaml"
    config.write_text(TINY.format(n_envs=2))
    assert main(["navigate", "train", "--config", str(config), "--out", str(root / "run")]) == 0
    return root / "run"


def test_training_writes_policy_checkpoints_and_logs(policy: Path) -> None:
    from stable_baselines3 import PPO

    assert (policy / "policy.zip").exists() and list((policy / "checkpoints").glob("ppo_*_steps.zip"))
    assert (policy / "logs" / "progress.csv").exists() and (policy / "eval" / "evaluations.npz").exists()
    assert PPO.load(policy / "policy.zip").num_timesteps >= 256


def test_training_resumes_from_the_latest_checkpoint(policy: Path, tmp_path: Path) -> None:
    from stable_baselines3 import PPO

    config = tmp_path / "more.yaml"
    config.write_text(TINY.format(n_envs=1).replace("total_timesteps: 256", "total_timesteps: 384"))
    assert main(["navigate", "train", "--config", str(config), "--out", str(policy)]) == 0
    assert PPO.load(policy / "policy.zip").num_timesteps >= 384


def test_navigate_reports_success_and_writes_a_gif(policy: Path, tmp_path: Path, capsys) -> None:
    gif = tmp_path / "episode.gif"
    args = ["navigate", "--scenario", "one_box", "--policy", str(policy / "policy.zip"), "--episodes", "3"]
    args += ["--detector", "oracle"]
    assert main([*args, "--seed", "7", "--image-size", "32", "--video", str(gif), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert {"success_rate", "episodes", "mean_steps", "outcomes"} <= set(result)
    assert result["episodes"] == 3 and sum(result["outcomes"].values()) == 3
    assert gif.exists() and gif.read_bytes()[:6] in (b"GIF87a", b"GIF89a")
    assert main([*args, "--seed", "7", "--image-size", "32", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == result  # fixed seeds: the same run


def test_navigate_errors_are_one_line(tmp_path: Path, capsys) -> None:
    assert main(["navigate", "--scenario", "one_box", "--policy", str(tmp_path / "none.zip")]) == 2
    assert "no such policy" in capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: one_box\nppo: {learning_rat: 1}\n")
    assert main(["navigate", "train", "--config", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.yaml: ppo: unknown key(s) learning_rat" in err
    assert main(["navigate", "--detector", "yolo", "--policy", str(tmp_path / "none.zip")]) == 2


def test_policy_onnx_export_matches_predict(policy: Path, tmp_path: Path) -> None:
    import numpy as np
    import onnxruntime as ort
    from stable_baselines3 import PPO

    out = tmp_path / "policy.onnx"
    assert main(["navigate", "--policy", str(policy / "policy.zip"), "--export-onnx", str(out)]) == 0
    model = PPO.load(policy / "policy.zip", device="cpu")
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    states = np.random.default_rng(0).uniform(0, 1, (20, 18)).astype(np.float32)
    for state in states:
        logits = session.run(None, {"state": state[None]})[0]
        assert int(logits.argmax()) == int(model.predict(state, deterministic=True)[0])


@pytest.mark.parametrize("scenario", ["one_box", "two_boxes", "three_boxes"])
def test_the_shipped_policies_run_from_any_directory(scenario: str, tmp_path: Path, monkeypatch, capsys) -> None:
    from edgenavmamba.cli import default_policy
    from edgenavmamba.weights import policy_onnx

    monkeypatch.chdir(tmp_path)
    assert default_policy(scenario).is_file() and policy_onnx(scenario).is_file(), f"the package ships ppo_{scenario}"
    args = ["navigate", "--scenario", scenario, "--episodes", "2", "--detector", "oracle", "--image-size", "48"]
    assert main([*args, "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["episodes"] == 2


def test_worker_processes_and_sampled_actions_give_the_same_result(policy: Path) -> None:
    from edgenavmamba.navigation.rollout import EpisodeSetup, run_episodes_parallel

    setup = EpisodeSetup(str(policy / "policy.zip"), "one_box", "oracle", image_size=32)
    for deterministic in (True, False):
        alone = run_episodes_parallel(setup, 4, 50, workers=1, progress=False, deterministic=deterministic)
        split = run_episodes_parallel(setup, 4, 50, workers=2, progress=False, deterministic=deterministic)
        assert alone == split and alone["episodes"] == 4


def test_navigate_rejects_bad_scenarios_and_detectors(policy: Path, tmp_path: Path, capsys) -> None:
    from edgenavmamba.export import export_onnx
    from edgenavmamba.models import create_detector

    with pytest.raises(SystemExit) as exit_info:  # argparse: usage line and exit 2
        main(["navigate", "--scenario", "four_boxes"])
    assert exit_info.value.code == 2 and "invalid choice: 'four_boxes'" in capsys.readouterr().err
    args = ["navigate", "--scenario", "one_box", "--policy", str(policy / "policy.zip"), "--episodes", "1"]
    assert main([*args, "--detector", f"onnx:{tmp_path / 'missing.onnx'}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "missing.onnx" in err
    two_classes = export_onnx(create_detector("edgenavmamba_tiny", num_classes=2), tmp_path / "two.onnx", (64, 64))
    assert main([*args, "--detector", f"onnx:{two_classes.path}"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "two.onnx" in err and "needs red, blue, black" in err


def test_summaries_split_outcomes_by_whether_the_goal_was_blocked_at_start() -> None:
    from edgenavmamba.navigation.rollout import format_summary, summarize

    played = [("goal", 10, False), ("wrong_box", 20, True), ("goal", 30, True), ("timeout", 40, False)]
    played += [("wall", 5, False)]
    summary = summarize(played, seed=3)
    assert summary["episodes"] == 5 and summary["success_rate"] == pytest.approx(0.4)
    assert summary["outcomes"] == {"goal": 2, "wrong_box": 1, "wall": 1, "timeout": 1}
    assert summary["mean_steps"] == pytest.approx(21.0) and summary["first_success_seed"] == 3
    assert summary["first_blocked_success_seed"] == 5  # the third episode: blocked, and solved
    blocked, clear = summary["goal_blocked"]["blocked"], summary["goal_blocked"]["clear"]
    assert blocked == {"episodes": 2, "success_rate": 0.5, "mean_steps": 25.0,
                       "outcomes": {"goal": 1, "wrong_box": 1, "wall": 0, "timeout": 0}}  # fmt: skip
    assert clear["episodes"] == 3 and clear["outcomes"] == {"goal": 1, "wrong_box": 0, "wall": 1, "timeout": 1}
    empty = summarize([("goal", 10, False)], seed=0)["goal_blocked"]["blocked"]
    assert empty["episodes"] == 0 and empty["success_rate"] is None and empty["mean_steps"] is None
    table = format_summary(summary).splitlines()
    assert table[0].split() == ["episodes", "success", "steps", "goal", "wrong_box", "wall", "timeout"]
    assert table[1].split() == ["all", "5", "40.0%", "21.0", "2", "1", "1", "1"]
    assert table[2].split() == ["goal", "blocked", "2", "50.0%", "25.0", "1", "1", "0", "0"]
    assert table[3].split() == ["goal", "clear", "3", "33.3%", "18.3", "1", "0", "1", "1"]


def test_navigate_reports_the_blocked_and_clear_layouts(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # the shipped policy
    args = ["navigate", "--scenario", "three_boxes", "--episodes", "4", "--detector", "oracle", "--image-size", "32"]
    assert main([*args, "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    split = result["goal_blocked"]
    assert split["blocked"]["episodes"] + split["clear"]["episodes"] == 4
    for outcome, count in result["outcomes"].items():
        assert split["blocked"]["outcomes"][outcome] + split["clear"]["outcomes"][outcome] == count
    assert main(args) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("three_boxes with oracle: success") and out[-2].startswith("goal blocked")


def test_navigate_names_the_shipped_detector_without_a_machine_path(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)  # the shipped policy and detector
    assert main(["navigate", "--scenario", "one_box", "--episodes", "1", "--workers", "1"]) == 0
    first = capsys.readouterr().out.splitlines()[0]
    assert first.startswith("one_box with the shipped detector (edgenavmamba_student_dfl.onnx): success")
    assert str(Path(edgenavmamba.__file__).parent) not in first


def test_every_command_defaults_to_one_detector() -> None:
    from edgenavmamba.cli import build_parser, predict_parser
    from edgenavmamba.edge import pipeline
    from edgenavmamba.weights import DEFAULT_DETECTOR, EDGE_STUDENT_ONNX

    assert DEFAULT_DETECTOR == EDGE_STUDENT_ONNX and pipeline.DEFAULT_DETECTOR == DEFAULT_DETECTOR  # edgenav run
    assert build_parser().parse_args(["evaluate", "--data", "d"]).weights == str(DEFAULT_DETECTOR)
    assert predict_parser().parse_args(["--source", "s"]).weights == str(DEFAULT_DETECTOR)
    assert build_parser().parse_args(["navigate"]).detector is None  # onnx:DEFAULT_DETECTOR (tests/test_shipped.py)
    commands = build_parser()._subparsers._group_actions[0].choices
    helps = [a.help for name in ("navigate", "evaluate", "run") for a in commands[name]._actions]
    helps += [a.help for a in predict_parser()._actions]
    assert sum(DEFAULT_DETECTOR.name in (h or "") for h in helps) == 4


def test_the_run_logs_give_the_curve_wall_time_and_checkpoints_for_reports(policy: Path, tmp_path: Path) -> None:
    from edgenavmamba.errors import EdgeNavError
    from edgenavmamba.navigation.logs import checkpoint_at, plot_success_curves, ppo_wall_seconds, training_curve

    steps = [step for step, _ in training_curve(policy)]
    assert steps == sorted(steps) and steps[-1] >= 256
    assert all(step <= 128 for step, _ in training_curve(policy, until=128))
    assert 0 < ppo_wall_seconds(policy, until=128) <= ppo_wall_seconds(policy)
    assert checkpoint_at(policy, 1).name == "ppo_128_steps.zip"
    figure = plot_success_curves({"tiny": training_curve(policy)}, tmp_path / "curves.png", mark=128)
    assert figure.read_bytes().startswith(b"\x89PNG")
    with pytest.raises(EdgeNavError, match="no checkpoint at 1,000,000"):
        checkpoint_at(policy, 1_000_000)


def test_every_shipped_nav_config_loads() -> None:
    from edgenavmamba.navigation.config import load_nav_config
    from edgenavmamba.strict_yaml import CONFIG_DIR

    configs = sorted((CONFIG_DIR / "nav").rglob("*.yaml"))
    assert len(configs) >= 7
    for path in configs:
        load_nav_config(path).check(str(path))


@pytest.mark.parametrize(
    "scenario, env, message",
    [
        ("three_boxes", {"blocked_fraction": 1.5}, "between 0 and 1"),
        ("one_box", {"blocked_fraction": 0.5}, "two or more"),
    ],
)
def test_a_blocked_fraction_the_env_cannot_draw_is_a_config_error(tmp_path: Path, scenario, env, message) -> None:
    from edgenavmamba.errors import EdgeNavError
    from edgenavmamba.navigation.config import load_nav_config

    path = tmp_path / "nav.yaml"
    path.write_text(yaml.safe_dump({"scenario": scenario, "env": env}))
    with pytest.raises(EdgeNavError, match=message):
        load_nav_config(path).check(str(path))


def test_a_variant_lists_only_what_differs_from_its_base(tmp_path: Path) -> None:
    from edgenavmamba.navigation.config import load_nav_config

    base = load_nav_config("nav/variants/three_boxes_stack8.yaml")
    blocked = load_nav_config("nav/variants/three_boxes_stack8_blocked.yaml")
    assert blocked.env.blocked_fraction == 0.5 and blocked.total_timesteps == 1_000_000
    assert blocked.env.image_size == base.env.image_size and blocked.ppo == base.ppo
    variant_text = "base: nav/variants/three_boxes_stack8.yaml\nmemory: {kind: none, frames: null}\n"
    (tmp_path / "variant.yaml").write_text(variant_text + "env: {max_episode_steps: 200}\n")
    variant = load_nav_config(tmp_path / "variant.yaml")
    assert variant.memory.kind == "none" and variant.memory.frames is None
    assert variant.env.max_episode_steps == 200 and variant.env.image_size == base.env.image_size
    assert variant.policy == base.policy


@pytest.mark.parametrize(
    "files, message",
    [
        ({"a.yaml": "base: b.yaml\n", "b.yaml": "base: a.yaml\n"}, "loops back"),
        ({"a.yaml": "base: [b.yaml]\n"}, "'base' must be a config path"),
        ({"a.yaml": "base: nowhere.yaml\n"}, "nowhere.yaml: no such config"),
        ({"a.yaml": "base: b.yaml\n", "b.yaml": "ppo: {learnin_rate: 0.1}\n"}, "unknown key"),
    ],
)
def test_a_bad_base_is_a_one_line_error(tmp_path: Path, files: dict, message: str) -> None:
    from edgenavmamba.errors import EdgeNavError
    from edgenavmamba.navigation.config import load_nav_config

    for name, text in files.items():
        (tmp_path / name).write_text(text)
    with pytest.raises(EdgeNavError, match=message):
        load_nav_config(tmp_path / "a.yaml")
