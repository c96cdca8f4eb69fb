"""Navigation training configs (``configs/nav/*.yaml``), read strictly: an unknown key is an error."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import yaml

from edgenavmamba.errors import EdgeNavError

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"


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


def _build(cls, values: dict, where: str):
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise EdgeNavError(f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}")
    kwargs = {}
    for name, value in values.items():
        default = known[name].default_factory() if callable(known[name].default_factory) else None
        if default is not None and hasattr(default, "__dataclass_fields__"):
            if not isinstance(value, dict):
                raise EdgeNavError(f"{where}: '{name}' must be a mapping")
            value = _build(type(default), value, f"{where}: {name}")
        elif name == "image_size":
            value = tuple(value)
        kwargs[name] = value
    return cls(**kwargs)


def load_nav_config(path: str | Path) -> NavTrainConfig:
    """A config file, or a shipped one by name (``nav/three_boxes.yaml``)."""
    path = Path(path)
    if not path.exists():
        shipped = CONFIG_DIR / str(path).removeprefix("configs/")
        if not shipped.exists():
            choices = ", ".join(sorted(str(p.relative_to(CONFIG_DIR)) for p in (CONFIG_DIR / "nav").glob("*.yaml")))
            raise EdgeNavError(f"{path}: no such config; pass a YAML path or one of: {choices}")
        path = shipped
    try:
        values = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as error:
        raise EdgeNavError(f"{path}: not valid YAML ({error})") from error
    return _build(NavTrainConfig, values, str(path))
