"""Memory for the navigation policy (nav config ``policy`` and ``memory``): a wider MLP, a stack of the
last states (SB3's VecFrameStack), an LSTM (sb3-contrib's RecurrentPPO). Real SB3 and MiniWorld, tiny.

The edge side of a stacked policy (ONNX + StateStack against the torch path) is in tests/test_edge.py.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from edgenavmamba.cli import main

TINY = """
scenario: one_box
seed: 0
total_timesteps: 256
n_envs: 1
env: {{image_size: [32, 32], max_episode_steps: 30}}
ppo: {{learning_rate: 3.0e-4, batch_size: 32, n_steps: 64, n_epochs: 2}}
eval: {{episodes: 1, every_steps: 128, seed: 1000}}
{extra}
"""
KINDS = {
    "wide": "policy: {net_arch: [128, 128]}",
    "stack": "memory: {kind: stack, frames: 3}",
    "lstm": "policy: {net_arch: [32]}\nmemory: {kind: lstm, hidden: 16}",
}
#: What each kind trains: (SB3 class, observation size, saved memory, policy_kwargs).
EXPECTED = {
    "wide": ("PPO", 18, {"kind": "none"}, {"net_arch": [128, 128]}),
    "stack": ("PPO", 54, {"kind": "stack", "frames": 3}, {"net_arch": [64, 64]}),
    "lstm": ("RecurrentPPO", 18, {"kind": "lstm", "hidden": 16}, {"net_arch": [32], "lstm_hidden_size": 16}),
}
EVAL = ["navigate", "--scenario", "one_box", "--detector", "oracle", "--image-size", "32", "--seed", "7"]


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    """``runs(kind)``: the folder of a tiny ``edgenav navigate train`` run of that kind (trained once)."""
    root, done = tmp_path_factory.mktemp("memory"), {}

    def run(kind: str) -> Path:
        if kind not in done:
            config = root / f"{kind}.yaml"
            config.write_text(TINY.format(extra=KINDS[kind]))
            assert main(["navigate", "train", "--config", str(config), "--out", str(root / kind)]) == 0
            done[kind] = root / kind
        return done[kind]

    return run


def _one_line_error(capsys) -> str:
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("edgenav: error: ") and "Traceback" not in err, err
    return err


@pytest.mark.parametrize("kind", list(KINDS))
def test_each_memory_kind_trains_saves_its_memory_and_evaluates(kind: str, runs, capsys) -> None:
    from edgenavmamba.navigation.memory import saved_memory
    from edgenavmamba.navigation.train import load_policy

    run = runs(kind)
    capsys.readouterr()  # the training's progress
    algorithm, size, memory, kwargs = EXPECTED[kind]
    model = load_policy(run / "policy.zip")
    assert type(model).__name__ == algorithm and model.observation_space.shape == (size,)
    assert model.num_timesteps >= 256 and model.policy_kwargs == kwargs
    assert json.loads((run / "config.json").read_text())["memory"]["kind"] == memory["kind"]
    # Every zip training writes carries the memory: the policy, the checkpoints, the best model.
    zips = [run / "policy.zip", run / "best" / "best_model.zip", *(run / "checkpoints").glob("ppo_*_steps.zip")]
    assert len(zips) >= 3 and all(saved_memory(z) == memory for z in zips)
    assert main([*EVAL, "--policy", str(run / "policy.zip"), "--episodes", "2", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["episodes"] == 2 and sum(result["outcomes"].values()) == 2


def test_an_lstm_starts_each_episode_afresh_in_any_worker(runs, capsys) -> None:
    """Episodes split over two worker processes give what one process gives: no LSTM state leaks
    from one episode into the next."""
    args = [*EVAL, "--policy", str(runs("lstm") / "policy.zip"), "--episodes", "4", "--stochastic", "--json"]
    capsys.readouterr()
    assert main([*args, "--workers", "1"]) == 0
    alone = json.loads(capsys.readouterr().out)
    assert main([*args, "--workers", "2"]) == 0
    assert json.loads(capsys.readouterr().out) == alone and alone["episodes"] == 4


def test_evaluation_feeds_a_stacked_policy_what_vec_frame_stack_fed_it_in_training(runs) -> None:
    """The torch path of evaluation (PolicyActor, StateStack) against training's VecFrameStack over the
    training env, across episode ends: the same stacked observations, the same actions."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack

    from edgenavmamba.edge.state import StateStack
    from edgenavmamba.navigation.config import EnvConfig, NavTrainConfig
    from edgenavmamba.navigation.memory import PolicyActor
    from edgenavmamba.navigation.train import env_factory, load_policy

    model = load_policy(runs("stack") / "policy.zip")
    config = NavTrainConfig(scenario="one_box", env=EnvConfig(image_size=(32, 32), max_episode_steps=12))
    venv = VecFrameStack(DummyVecEnv([env_factory(config)]), 3)
    actor, stack, rng = PolicyActor(model), StateStack(3, 18), np.random.default_rng(0)
    try:
        venv.seed(3)
        observation, ends = venv.reset(), 0
        assert observation[0, :36].tolist() == [0.0] * 36  # zero-filled at reset
        np.testing.assert_array_equal(stack.push(observation[0, -18:]), observation[0])
        for _ in range(40):
            action = actor(observation[0, -18:])
            assert action == int(model.predict(observation, deterministic=True)[0][0])
            # Random actions from here on, so that the states vary (the tiny policy may not move).
            observation, _, dones, infos = venv.step(np.array([rng.integers(3)]))
            if dones[0]:
                ends += 1
                terminal = infos[0]["terminal_observation"]
                np.testing.assert_array_equal(stack.push(terminal[-18:]), terminal)
                stack.reset()
                actor.reset()
            np.testing.assert_array_equal(stack.push(observation[0, -18:]), observation[0])
    finally:
        venv.close()
    assert ends >= 2


BAD = {
    "memory: {kind: gru}": "memory: unknown kind 'gru'; choose one of none, stack, lstm",
    "memory: {kind: stack}": "memory: kind stack needs frames: K",
    "memory: {kind: stack, frames: 1}": "memory: kind stack needs frames: K",
    "memory: {frames: 4}": "memory: frames is for kind stack, not none",
    "memory: {kind: stack, frames: 4, hidden: 8}": "memory: hidden is the LSTM's size",
    "memory: {kind: lstm, size: 8}": "memory: unknown key(s) size; known: kind, frames, hidden",
    "policy: {net_arch: [64, 0]}": "policy: net_arch must list positive layer widths, got [64, 0]",
    "policy: {net_arch: 64}": "policy: 'net_arch' must be tuple, got 64",
    "n_envs: 0": "n_envs must be 1 or more",
}


@pytest.mark.parametrize("line", list(BAD))
def test_bad_memory_and_policy_configs_are_one_line_errors(line: str, tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"scenario: one_box\n{line}\n")
    assert main(["navigate", "train", "--config", str(bad), "--out", str(tmp_path / "run")]) == 2
    assert f"bad.yaml: {BAD[line]}" in _one_line_error(capsys)
    assert not (tmp_path / "run").exists()


def test_a_run_resumes_only_with_its_own_memory_and_network(runs, tmp_path: Path, capsys) -> None:
    run = tmp_path / "run"
    shutil.copytree(runs("stack") / "checkpoints", run / "checkpoints")
    config = tmp_path / "other.yaml"
    for extra, error in [
        (KINDS["lstm"], "trained a stack of 3 states, the config asks for an LSTM of 16"),
        ("memory: {kind: stack, frames: 4}", "trained a stack of 3 states, the config asks for a stack of 4"),
        ("memory: {kind: stack, frames: 3}\npolicy: {net_arch: [8]}", "trained with net_arch [64, 64]"),
    ]:
        config.write_text(TINY.format(extra=extra))
        assert main(["navigate", "train", "--config", str(config), "--out", str(run)]) == 2
        assert error in _one_line_error(capsys)
    assert sorted(p.name for p in run.iterdir()) == ["checkpoints"]  # nothing written


def test_an_lstm_policy_has_no_onnx_export(runs, tmp_path: Path, capsys) -> None:
    out = tmp_path / "lstm.onnx"
    assert main(["navigate", "--policy", str(runs("lstm") / "policy.zip"), "--export-onnx", str(out)]) == 2
    err = _one_line_error(capsys)
    assert "an LSTM policy (memory: lstm) has no ONNX export" in err and not out.exists()


def test_a_policy_whose_memory_disagrees_with_its_input_is_a_one_line_error(runs, tmp_path: Path, capsys) -> None:
    from edgenavmamba.navigation.memory import MEMORY_ATTRIBUTE
    from edgenavmamba.navigation.train import load_policy

    model = load_policy(runs("stack") / "policy.zip")
    for memory, error in [
        ({"kind": "stack", "frames": 2}, "the policy takes states of shape (54,), but its memory (a stack of 2"),
        ({"kind": "stack", "frames": 4}, "the policy takes states of shape (54,), but its memory (a stack of 4"),
        ({"kind": "none"}, "the policy takes states of shape (54,), but its memory (memoryless) needs 18 values"),
        ({"kind": "gru"}, "unknown policy memory {'kind': 'gru'}"),
    ]:
        setattr(model, MEMORY_ATTRIBUTE, memory)
        model.save(tmp_path / "bad.zip")
        assert main([*EVAL, "--policy", str(tmp_path / "bad.zip"), "--episodes", "1"]) == 2
        assert f"bad.zip: {error}" in _one_line_error(capsys)
