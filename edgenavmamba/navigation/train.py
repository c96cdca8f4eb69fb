"""PPO (Stable-Baselines3) on the goal-box envs, with the oracle state.

* Training envs run in ``SubprocVecEnv`` workers started with ``forkserver`` (``fork`` deadlocks
  once a GL context exists), one MiniWorld env per process.
* SB3 logs ``rollout/success_rate`` over the last 100 training episodes from ``info["is_success"]``
  (the paper's metric); an ``EvalCallback`` plays held-out seeds.
* CSV and TensorBoard logs, a checkpoint every ``eval.every_steps``, resume from the latest one,
  and a progress bar.
* The config's ``policy`` (the MLP's ``net_arch``) and ``memory`` (none, a stack of the last states
  through ``VecFrameStack``, or an LSTM through sb3-contrib's ``RecurrentPPO``) choose the model; the
  memory is saved with it (:mod:`edgenavmamba.navigation.memory`).
* The learner runs on one torch thread (the MLP is tiny; more threads only contend with the env
  workers), and ``n_envs`` may exceed the core count.
"""

from __future__ import annotations

import json
from pathlib import Path

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.navigation.config import NavTrainConfig


def env_factory(config: NavTrainConfig, seed_offset: int = 0, training: bool = True):
    """A picklable constructor of one oracle-state env (for the vector env workers); the
    ``blocked_fraction`` curriculum applies to training envs only, never to validation."""
    from edgenavmamba.envs.navigation import OracleBoxes, make_goal_env

    def make():
        provider = OracleBoxes(noise_std=config.oracle.noise_std, dropout=config.oracle.dropout,
                               miss_by_side=config.oracle.miss_by_side, seed=config.seed + seed_offset)  # fmt: skip
        return make_goal_env(
            config.scenario,
            image_size=tuple(config.env.image_size),
            max_episode_steps=config.env.max_episode_steps,
            wrong_box_ends=config.env.wrong_box_ends,
            blocked_fraction=config.env.blocked_fraction if training else None,
            provider=provider,
        )

    return make


def policy_kwargs(config: NavTrainConfig) -> dict:
    """SB3's ``policy_kwargs`` of the config: the MLP's ``net_arch`` and, for an LSTM, its size."""
    kwargs = {"net_arch": list(config.policy.net_arch)}
    if config.memory.kind == "lstm":
        kwargs["lstm_hidden_size"] = config.memory.spec()["hidden"]
    return kwargs


def _check_resume(checkpoint: Path, config: NavTrainConfig) -> None:
    """A checkpoint resumes only the memory and network it was trained with."""
    from edgenavmamba.navigation.memory import describe, saved_memory, saved_net_arch

    memory, wanted = saved_memory(checkpoint), config.memory.spec()
    if memory != wanted:
        raise EdgeNavError(
            f"{checkpoint}: trained {describe(memory)}, the config asks for {describe(wanted)}; "
            "use another --out or the checkpoint's memory"
        )
    net_arch = saved_net_arch(checkpoint)
    if net_arch is not None and net_arch != list(config.policy.net_arch):
        raise EdgeNavError(
            f"{checkpoint}: trained with net_arch {net_arch}, the config asks for {list(config.policy.net_arch)}; "
            "use another --out or the checkpoint's net_arch"
        )


def train_policy(config: NavTrainConfig, out: str | Path, progress: bool = True) -> Path:
    """Train (or resume) PPO, or RecurrentPPO for ``memory: {kind: lstm}``; returns the path of the
    final ``policy.zip``."""
    import warnings

    import torch
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecFrameStack

    from edgenavmamba.navigation.memory import MEMORY_ATTRIBUTE, algorithm

    config.check()
    out = Path(out)
    checkpoints = sorted((out / "checkpoints").glob("ppo_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    if checkpoints:
        _check_resume(checkpoints[-1], config)
    Algorithm = algorithm(config.memory.kind)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    vec_cls = SubprocVecEnv if config.n_envs > 1 else DummyVecEnv  # any n_envs: a worker per env, not per core
    vec_kwargs = {"start_method": "forkserver"} if config.n_envs > 1 else None
    monitor = {"info_keywords": ("is_success", "outcome")}
    env = make_vec_env(env_factory(config), config.n_envs, seed=config.seed, vec_env_cls=vec_cls,
                       vec_env_kwargs=vec_kwargs, monitor_kwargs=monitor)  # fmt: skip
    eval_env = make_vec_env(env_factory(config, 1, training=False), 1, seed=config.eval.seed, monitor_kwargs=monitor)
    if config.memory.kind == "stack":  # zero-filled at each episode's start, as StateStack does
        env, eval_env = VecFrameStack(env, config.memory.frames), VecFrameStack(eval_env, config.memory.frames)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # the learner's MLP is tiny: more threads only contend with the env workers
    try:
        if checkpoints:
            model = Algorithm.load(checkpoints[-1], env=env, device="cpu")
        else:
            policy = "MlpLstmPolicy" if config.memory.kind == "lstm" else "MlpPolicy"
            model = Algorithm(policy, env, seed=config.seed, device="cpu", verbose=0,
                              policy_kwargs=policy_kwargs(config), **config.ppo.__dict__)  # fmt: skip
        setattr(model, MEMORY_ATTRIBUTE, config.memory.spec())  # SB3 saves it into every zip it writes
        # A resumed run logs beside the first (SB3's CSV writer would overwrite progress.csv).
        logs = out / "logs" if not checkpoints else out / "logs" / f"resumed_at_{model.num_timesteps}"
        model.set_logger(configure(str(logs), ["csv", "tensorboard"]))
        every = max(config.eval.every_steps // config.n_envs, 1)
        callbacks = CallbackList(
            [
                CheckpointCallback(every, str(out / "checkpoints"), name_prefix="ppo"),
                EvalCallback(
                    eval_env,
                    n_eval_episodes=config.eval.episodes,
                    eval_freq=every,
                    deterministic=True,
                    best_model_save_path=str(out / "best"),
                    log_path=str(out / "eval"),
                    verbose=0,
                ),
            ]
        )
        # The eval env is a DummyVecEnv beside SubprocVecEnv training envs, on purpose: SB3 warns.
        warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
        remaining = config.total_timesteps - model.num_timesteps
        if remaining > 0:
            model.learn(remaining, callback=callbacks, progress_bar=progress, reset_num_timesteps=not checkpoints)
    finally:
        torch.set_num_threads(threads)
        env.close()
        eval_env.close()
    final = out / "policy.zip"
    model.save(final)
    return final


def load_policy(path: str | Path):
    """An SB3 policy zip: PPO, or RecurrentPPO when its saved memory is an LSTM; its memory is
    checked against its observation (:func:`edgenavmamba.navigation.memory.check_memory`)."""
    from edgenavmamba.navigation.memory import algorithm, check_memory, saved_memory

    path = Path(path)
    if not path.is_file():
        raise EdgeNavError(f"{path}: no such policy; train one with edgenav navigate train --scenario ...")
    Algorithm = algorithm(saved_memory(path)["kind"])
    try:
        model = Algorithm.load(path, device="cpu")
    except Exception as error:  # SB3 raises many kinds for a bad zip
        kind = Algorithm.__name__
        raise EdgeNavError(f"{path}: not a readable SB3 {kind} policy ({type(error).__name__})") from error
    check_memory(model, str(path))
    return model


def export_policy_onnx(model, path: str | Path) -> Path:
    """The policy's action logits (features -> actor MLP -> action net) as ONNX, input ``state``.

    SB3's documented ONNX recipe fails on current torch's default exporter; this path exports
    cleanly and its argmax equals ``model.predict(state, deterministic=True)``.

    A stacked policy (``memory: {kind: stack, frames: k}``) takes ``k`` states, oldest first
    (``5n + a`` values each); the graph's metadata (:data:`edgenavmamba.edge.policy.METADATA_KEYS`)
    says so, for the edge runtime. An LSTM policy has no export.
    """
    import onnx
    import torch

    from edgenavmamba.edge.policy import METADATA_KEYS
    from edgenavmamba.navigation.memory import check_memory, frames_of

    if hasattr(model.policy, "lstm_actor"):
        raise EdgeNavError(
            "an LSTM policy (memory: lstm) has no ONNX export: the edge runtime runs memoryless and stacked "
            "(memory: stack) policies only"
        )
    memory = check_memory(model, "policy")
    policy = model.policy.to("cpu").eval()

    class ActionLogits(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.policy = policy

        def forward(self, state: torch.Tensor) -> torch.Tensor:
            features = self.policy.extract_features(state, self.policy.pi_features_extractor)
            return self.policy.action_net(self.policy.mlp_extractor.forward_actor(features))

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    example = torch.zeros(1, *model.observation_space.shape)
    torch.onnx.export(ActionLogits(), (example,), path, input_names=["state"], output_names=["action_logits"],
                      dynamo=False, opset_version=17)  # fmt: skip
    frames = frames_of(memory)
    graph = onnx.load(str(path))
    meta = {"kind": memory["kind"], "frames": frames, "state_size": model.observation_space.shape[0] // frames}
    onnx.helper.set_model_props(graph, {METADATA_KEYS[key]: str(value) for key, value in meta.items()})
    onnx.save(graph, str(path))
    return path
