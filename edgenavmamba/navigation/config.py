"""Navigation training configs (``configs/nav/*.yaml``), read strictly: an unknown key is an error."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from edgenavmamba.strict_yaml import build_dataclass, load_yaml_file


@dataclass
class EnvConfig:
    image_size: tuple[int, int] = (96, 96)
    max_episode_steps: int = 400


@dataclass
class OracleConfig:
    noise_std: float = 0.0
    dropout: float = 0.0


@dataclass
class PPOConfig:
    learning_rate: float = 3e-4
    batch_size: int = 128
    n_steps: int = 1024
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.0


@dataclass
class EvalConfig:
    episodes: int = 50
    every_steps: int = 25_000
    seed: int = 100_000


@dataclass
class NavTrainConfig:
    scenario: str = "three_boxes"
    seed: int = 0
    total_timesteps: int = 500_000
    n_envs: int = 2
    env: EnvConfig = field(default_factory=EnvConfig)
    oracle: OracleConfig = field(default_factory=OracleConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def to_dict(self) -> dict:
        return asdict(self)


def load_nav_config(path: str | Path) -> NavTrainConfig:
    """A config file, or a shipped one by name (``nav/three_boxes.yaml``)."""
    values, path = load_yaml_file(path, folder="nav")
    return build_dataclass(NavTrainConfig, values, str(path))
