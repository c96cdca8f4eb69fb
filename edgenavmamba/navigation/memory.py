"""What a navigation policy remembers between steps, and how each kind is trained, saved and played.

* ``none``: the paper's PPO on the 18-value state of this step.
* ``stack``: PPO on the last ``frames`` states, oldest first, zero-filled at an episode's start:
  SB3's ``VecFrameStack`` in training, :class:`~edgenavmamba.edge.state.StateStack` in evaluation
  and on the robot (the same vector).
* ``lstm``: sb3-contrib's ``RecurrentPPO`` (``MlpLstmPolicy``); its LSTM state goes through
  ``predict`` step by step. It has no ONNX export, so the edge runtime does not run it.

A trained policy carries its memory (``{"kind": "stack", "frames": 4}``, say) as the model attribute
``edgenav_memory``, which SB3 saves into the zip with the model: ``policy.zip``, the checkpoints and
the best model alike. A zip without it (the shipped policies) is memoryless PPO. The ONNX export
carries it in the graph's metadata (:data:`edgenavmamba.edge.policy.METADATA_KEYS`).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from edgenavmamba.edge.state import StateStack, state_size
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.navigation.config import MEMORY_KINDS

#: The model attribute (and the key in the zip's ``data``) that holds the memory.
MEMORY_ATTRIBUTE = "edgenav_memory"
MEMORYLESS = {"kind": "none"}


def describe(memory: dict) -> str:
    """``memoryless``, ``a stack of 4 states`` or ``an LSTM of 64``."""
    if memory["kind"] == "stack":
        return f"a stack of {memory['frames']} states"
    if memory["kind"] == "lstm":
        return f"an LSTM of {memory['hidden']}"
    return "memoryless"


def frames_of(memory: dict) -> int:
    """How many states the policy's observation holds (1 unless stacked)."""
    return int(memory["frames"]) if memory["kind"] == "stack" else 1


def algorithm(kind: str):
    """The SB3 class that trains and loads a policy with this memory: ``PPO`` or ``RecurrentPPO``."""
    if kind != "lstm":
        from stable_baselines3 import PPO

        return PPO
    try:
        from sb3_contrib import RecurrentPPO
    except ImportError as error:
        raise EdgeNavError('memory kind lstm needs sb3-contrib: pip install "sb3-contrib>=2.3"') from error
    return RecurrentPPO


def _checked(memory, where: str) -> dict:
    """A memory read from a file, or an error saying it is not one we wrote."""
    kind = memory.get("kind") if isinstance(memory, dict) else None
    sizes_ok = isinstance(memory, dict) and (
        (kind == "stack" and isinstance(memory.get("frames"), int) and memory["frames"] >= 1)
        or (kind == "lstm" and isinstance(memory.get("hidden"), int))
        or kind == "none"
    )
    if kind not in MEMORY_KINDS or not sizes_ok:
        raise EdgeNavError(f"{where}: unknown policy memory {memory!r}; train it again with edgenav navigate train")
    return memory


def saved_memory(path: str | Path) -> dict:
    """The memory stored in an SB3 zip, read without loading the model (memoryless if none)."""
    try:
        with zipfile.ZipFile(path) as archive:
            data = json.loads(archive.read("data"))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as error:
        raise EdgeNavError(f"{path}: not a readable SB3 PPO policy ({type(error).__name__})") from error
    return _checked(data.get(MEMORY_ATTRIBUTE, MEMORYLESS), str(path))


def saved_net_arch(path: str | Path) -> list[int] | None:
    """The ``net_arch`` in an SB3 zip's ``policy_kwargs`` (SB3's ``[64, 64]`` if none), or None if unreadable."""
    with zipfile.ZipFile(path) as archive:
        kwargs = json.loads(archive.read("data")).get("policy_kwargs", {})
    if not isinstance(kwargs, dict) or ":serialized:" in kwargs:
        return None
    return list(kwargs.get("net_arch", [64, 64]))


def model_memory(model) -> dict:
    """The memory of a loaded (or freshly built) SB3 model."""
    return getattr(model, MEMORY_ATTRIBUTE, MEMORYLESS)


def check_memory(model, where: str, size: int | None = None) -> dict:
    """The model's memory, checked against its observation: ``frames`` states of ``size`` values
    (without ``size``, of any one size); a mismatch is a one-line :class:`EdgeNavError`."""
    memory = _checked(model_memory(model), where)
    frames, shape = frames_of(memory), tuple(model.observation_space.shape)
    if size is None:
        if len(shape) == 1 and shape[0] % frames == 0:
            return memory
        needs = f"a multiple of {frames} values" if frames > 1 else "one vector"
    elif shape == (frames * size,):
        return memory
    else:
        needs = f"{frames * size} values ({frames} x {size})" if frames > 1 else f"{size} values"
    raise EdgeNavError(
        f"{where}: the policy takes states of shape {shape}, but its memory ({describe(memory)}) needs {needs}; "
        "use a policy trained for this state"
    )


class PolicyActor:
    """An SB3 policy playing one episode at a time with its memory.

    ``actor(state)`` takes this step's state (``size`` values, default 18) and returns the action; for a stack it
    feeds the last states, for an LSTM it carries the LSTM state. :meth:`reset` starts an episode.
    """

    def __init__(self, model, size: int | None = None, where: str = "policy") -> None:
        self.model = model
        size = state_size() if size is None else size
        self.memory = check_memory(model, where, size)
        self.stack = StateStack(frames_of(self.memory), size)
        self.reset()

    def reset(self) -> None:
        self.stack.reset()
        self.lstm_state = None
        self.episode_start = np.ones(1, bool)

    def __call__(self, state: np.ndarray, deterministic: bool = True) -> int:
        observation = self.stack.push(state)
        if self.memory["kind"] == "lstm":
            action, self.lstm_state = self.model.predict(
                observation, state=self.lstm_state, episode_start=self.episode_start, deterministic=deterministic
            )
            self.episode_start = np.zeros(1, bool)
        else:
            action, _ = self.model.predict(observation, deterministic=deterministic)
        return int(action)
