"""PPO (Stable-Baselines3) on the goal-box envs, with the oracle state.

* Training envs run in ``SubprocVecEnv`` workers started with ``forkserver`` (``fork`` deadlocks
  once a GL context exists), one MiniWorld env per process.
* SB3 logs ``rollout/success_rate`` over the last 100 training episodes from ``info["is_success"]``
  (the paper's metric); an ``EvalCallback`` plays held-out seeds.
* CSV and TensorBoard logs, a checkpoint every ``eval.every_steps``, resume from the latest one,
  and a progress bar.
"""

from __future__ import annotations

import json
from pathlib import Path

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.navigation.config import NavTrainConfig


def env_factory(config: NavTrainConfig, seed_offset: int = 0):
    """A picklable constructor of one oracle-state env (for the vector env workers)."""
    from edgenavmamba.envs.navigation import OracleBoxes, make_goal_env

    def make():
        provider = OracleBoxes(noise_std=config.oracle.noise_std, dropout=config.oracle.dropout,
                               seed=config.seed + seed_offset)  # fmt: skip
        return make_goal_env(
            config.scenario,
            image_size=tuple(config.env.image_size),
            max_episode_steps=config.env.max_episode_steps,
            provider=provider,
        )

    return make


def train_policy(config: NavTrainConfig, out: str | Path, progress: bool = True) -> Path:
    """Train (or resume) PPO; returns the path of the final ``policy.zip``."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList, CheckpointCallback, EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(config.to_dict(), indent=2) + "\n")
    vec_cls = SubprocVecEnv if config.n_envs > 1 else DummyVecEnv
    vec_kwargs = {"start_method": "forkserver"} if config.n_envs > 1 else None
    monitor = {"info_keywords": ("is_success", "outcome")}
    env = make_vec_env(env_factory(config), config.n_envs, seed=config.seed, vec_env_cls=vec_cls,
                       vec_env_kwargs=vec_kwargs, monitor_kwargs=monitor)  # fmt: skip
    eval_env = make_vec_env(env_factory(config, 1), 1, seed=config.eval.seed, monitor_kwargs=monitor)
    checkpoints = sorted((out / "checkpoints").glob("ppo_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    if checkpoints:
        model = PPO.load(checkpoints[-1], env=env, device="cpu")
    else:
        model = PPO("MlpPolicy", env, seed=config.seed, device="cpu", verbose=0, **config.ppo.__dict__)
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
    import warnings

    # The eval env is a DummyVecEnv beside SubprocVecEnv training envs, on purpose: SB3 warns.
    warnings.filterwarnings("ignore", message="Training and eval env are not of the same type")
    remaining = config.total_timesteps - model.num_timesteps
    try:
        if remaining > 0:
            model.learn(remaining, callback=callbacks, progress_bar=progress, reset_num_timesteps=not checkpoints)
    finally:
        env.close()
        eval_env.close()
    final = out / "policy.zip"
    model.save(final)
    return final


def load_policy(path: str | Path):
    from stable_baselines3 import PPO

    path = Path(path)
    if not path.is_file():
        raise EdgeNavError(f"{path}: no such policy; train one with edgenav navigate train --scenario ...")
    try:
        return PPO.load(path, device="cpu")
    except Exception as error:  # SB3 raises many kinds for a bad zip
        raise EdgeNavError(f"{path}: not a readable SB3 PPO policy ({type(error).__name__})") from error


def export_policy_onnx(model, path: str | Path) -> Path:
    """The policy's action logits (features -> actor MLP -> action net) as ONNX, input ``state``.

    SB3's documented ONNX recipe fails on current torch's default exporter; this path exports
    cleanly and its argmax equals ``model.predict(state, deterministic=True)``.
    """
    import torch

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
    return path
