"""Navigation training configs (``configs/nav/*.yaml``), read strictly: an unknown key is an error.

The policy's network and memory are two optional sections; without them a config trains the paper's
memoryless PPO policy (SB3's default ``[64, 64]`` MLP on the 18-value state):

.. code-block:: yaml

    policy: {net_arch: [256, 256]}      # the actor's and the critic's hidden layers
    memory: {kind: stack, frames: 4}    # the last 4 states, stacked (SB3's VecFrameStack)
    memory: {kind: lstm, hidden: 64}    # sb3-contrib's RecurrentPPO with a 64-unit LSTM

A variant names the config it changes with ``base:`` and lists only what differs; sections merge
key by key, and ``null`` puts a key back to its default:

.. code-block:: yaml

    base: three_boxes_stack8.yaml       # beside this file, or a shipped name (nav/...)
    env: {blocked_fraction: 0.5}
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.strict_yaml import build_dataclass, load_yaml_file

#: What the policy remembers between steps (see :mod:`edgenavmamba.navigation.memory`).
MEMORY_KINDS = ("none", "stack", "lstm")
#: What ends an episode at a wrong box (:class:`edgenavmamba.envs.navigation.GoalBoxEnv`).
WRONG_BOX_ENDS = ("reach", "contact")
#: The LSTM's size when ``memory: {kind: lstm}`` gives none (sb3-contrib's default).
DEFAULT_LSTM_HIDDEN = 64


@dataclass
class EnvConfig:
    image_size: tuple[int, int] = (96, 96)
    max_episode_steps: int = 400
    wrong_box_ends: str = "reach"  # "contact": a wrong box ends the episode only when touched
    blocked_fraction: float | None = None  # training only: the share of layouts with the goal blocked


@dataclass
class OracleConfig:
    """Box noise in training. ``miss_by_side: [[16, 0.44], [32, 0.06]]`` misses boxes under 16 px
    (at 224 px) 44% of the time and boxes of 16-32 px 6%, like a detector's recall by box size."""

    noise_std: float = 0.0
    dropout: float = 0.0
    miss_by_side: tuple[tuple[float, float], ...] = ()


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
class PolicyConfig:
    """The MLP: ``net_arch`` hidden layers for the actor and, separately, the critic (SB3's default)."""

    net_arch: tuple[int, ...] = (64, 64)


@dataclass
class MemoryConfig:
    """``none`` (the paper), ``stack`` (the last ``frames`` states as one observation) or ``lstm``
    (RecurrentPPO, an LSTM of ``hidden`` units before the MLP)."""

    kind: str = "none"
    frames: int | None = None  # stack only: 2 or more
    hidden: int | None = None  # lstm only (default 64)

    def spec(self) -> dict:
        """What a trained policy stores about its memory: ``{"kind": ...}`` and its one size."""
        if self.kind == "stack":
            return {"kind": "stack", "frames": self.frames}
        if self.kind == "lstm":
            return {"kind": "lstm", "hidden": self.hidden or DEFAULT_LSTM_HIDDEN}
        return {"kind": self.kind}


@dataclass
class EvalConfig:
    episodes: int = 50
    every_steps: int = 25_000
    seed: int = 50_000  # validation episodes (model selection); reports play 100_000 on


@dataclass
class NavTrainConfig:
    scenario: str = "three_boxes"
    seed: int = 0
    total_timesteps: int = 500_000
    n_envs: int = 2
    env: EnvConfig = field(default_factory=EnvConfig)
    oracle: OracleConfig = field(default_factory=OracleConfig)
    ppo: PPOConfig = field(default_factory=PPOConfig)
    policy: PolicyConfig = field(default_factory=PolicyConfig)
    memory: MemoryConfig = field(default_factory=MemoryConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def to_dict(self) -> dict:
        return asdict(self)

    def check(self, where: str = "nav config") -> None:
        """Values the types allow but training cannot use raise an :class:`EdgeNavError` naming ``where``."""
        memory, net_arch = self.memory, list(self.policy.net_arch)
        problem = None
        sides = [row[0] for row in self.oracle.miss_by_side]
        if self.n_envs < 1:
            problem = f"n_envs must be 1 or more, got {self.n_envs}"
        elif self.env.wrong_box_ends not in WRONG_BOX_ENDS:
            problem = f"env: wrong_box_ends must be one of {', '.join(WRONG_BOX_ENDS)}, got {self.env.wrong_box_ends!r}"
        elif self.env.blocked_fraction is not None and not 0.0 <= self.env.blocked_fraction <= 1.0:
            problem = f"env: blocked_fraction must be between 0 and 1, got {self.env.blocked_fraction}"
        elif self.env.blocked_fraction is not None and self.scenario == "one_box":
            problem = "env: blocked_fraction needs two or more boxes; one_box has no box in the way"
        elif any(len(row) != 2 or not 0 <= row[1] <= 1 for row in self.oracle.miss_by_side) or sides != sorted(sides):
            problem = "oracle: miss_by_side lists [side_px, probability] rows, sides ascending, probabilities in [0, 1]"
        elif not all(width > 0 for width in net_arch):
            problem = f"policy: net_arch must list positive layer widths, got {net_arch}"
        elif memory.kind not in MEMORY_KINDS:
            problem = f"memory: unknown kind {memory.kind!r}; choose one of {', '.join(MEMORY_KINDS)}"
        elif memory.kind == "stack" and (memory.frames is None or memory.frames < 2):
            problem = "memory: kind stack needs frames: K, the number of states stacked (2 or more)"
        elif memory.frames is not None and memory.kind != "stack":
            problem = f"memory: frames is for kind stack, not {memory.kind}"
        elif memory.hidden is not None and (memory.kind != "lstm" or memory.hidden < 1):
            problem = f"memory: hidden is the LSTM's size (kind lstm, 1 or more), got {memory.hidden}"
        if problem:
            raise EdgeNavError(f"{where}: {problem}")


def _merged(base: dict, overlay: dict) -> dict:
    """``base`` with ``overlay``'s keys on top, sections (mappings) merged key by key."""
    merged = dict(base)
    for key, value in overlay.items():
        both_sections = isinstance(value, dict) and isinstance(merged.get(key), dict)
        merged[key] = _merged(merged[key], value) if both_sections else value
    return merged


def _load_with_base(path: str | Path, seen: tuple[Path, ...] = ()) -> tuple[dict, Path]:
    """A config's values on top of its ``base:`` chain's, and the config's resolved path."""
    values, path = load_yaml_file(path, folder="nav")
    if path.resolve() in seen:
        raise EdgeNavError(f"{path}: 'base' loops back to this file; a base must not name its variant")
    base = values.pop("base", None)
    if base is None:
        return values, path
    if not isinstance(base, str):
        raise EdgeNavError(f"{path}: 'base' must be a config path such as three_boxes_stack8.yaml, got {base!r}")
    beside = path.parent / base
    base_values, _ = _load_with_base(beside if beside.exists() else base, (*seen, path.resolve()))
    return _merged(base_values, values), path


def load_nav_config(path: str | Path) -> NavTrainConfig:
    """A config file, or a shipped one by name (``nav/three_boxes.yaml``), on top of its ``base:``."""
    values, path = _load_with_base(path)
    config = build_dataclass(NavTrainConfig, values, str(path))
    config.check(str(path))
    return config
