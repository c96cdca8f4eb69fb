"""PPO training and evaluation episodes through `edgenav navigate`, at tiny sizes."""

import json
from pathlib import Path

import pytest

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
