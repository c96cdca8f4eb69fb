"""The policy's ``5n + a`` state, built from the best box of each class (pure numpy).

For ``n`` classes and ``a`` actions (here 3 and 3: 18 values), in this order:

* ``4n``: ``x1, y1, x2, y2`` of the best box of each class, normalised to [0, 1], zeros when the
  class is not detected;
* ``n``: the one-hot goal class;
* ``a``: the one-hot previous action, zeros at the start of an episode.

:class:`~edgenavmamba.envs.navigation.BoxStateWrapper` (training, simulation) and the edge pipeline
both build it with :func:`box_state`. A policy trained on a stack of the last ``k`` states sees them
through :class:`StateStack`, in evaluation and on the robot alike.
"""

from __future__ import annotations

import numpy as np

#: The classes of the MiniWorld Shapes set, in label order.
CLASS_NAMES: tuple[str, ...] = ("red", "blue", "black")
#: The navigation actions, in the policy's order.
ACTIONS: tuple[str, ...] = ("left", "right", "forward")


def state_size(num_classes: int = len(CLASS_NAMES), num_actions: int = len(ACTIONS)) -> int:
    """Length of the state: ``5 * num_classes + num_actions``."""
    return 5 * num_classes + num_actions


def box_state(boxes: np.ndarray, goal: int, last_action: int | None, num_actions: int = len(ACTIONS)) -> np.ndarray:
    """``(n, 4)`` boxes, the goal class and the previous action (None at the start) -> ``(5n + a,)`` float32."""
    boxes = np.asarray(boxes, np.float32)
    num_classes = boxes.shape[0]
    if boxes.shape != (num_classes, 4):
        raise ValueError(f"boxes must have shape (classes, 4), got {boxes.shape}")
    if not 0 <= goal < num_classes:
        raise ValueError(f"goal must be a class index in [0, {num_classes}), got {goal}")
    goal_one_hot = np.zeros(num_classes, np.float32)
    goal_one_hot[goal] = 1.0
    last = np.zeros(num_actions, np.float32)
    if last_action is not None:
        last[last_action] = 1.0
    return np.concatenate([boxes.reshape(-1), goal_one_hot, last]).astype(np.float32)


class StateStack:
    """The last ``frames`` states as one ``(frames * size,)`` vector, oldest first: SB3's
    ``VecFrameStack`` for one env, for a policy trained with ``memory: {kind: stack}``.

    :meth:`reset` zero-fills it (a new episode); :meth:`push` drops the oldest state, appends the
    newest and returns the stack. The first state of an episode thus follows ``frames - 1`` zero
    states, as VecFrameStack gives after a reset. With ``frames=1`` the stack is the state itself.
    """

    def __init__(self, frames: int, size: int) -> None:
        if frames < 1 or size < 1:
            raise ValueError(f"a state stack needs frames >= 1 and size >= 1, got {frames} and {size}")
        self.frames, self.size = frames, size
        self.values = np.zeros(frames * size, np.float32)

    def reset(self) -> None:
        self.values[:] = 0.0

    def push(self, state: np.ndarray) -> np.ndarray:
        """Append one ``(size,)`` state; returns a copy of the ``(frames * size,)`` stack."""
        state = np.asarray(state, np.float32).reshape(-1)
        if state.shape != (self.size,):
            raise ValueError(f"expected a state of {self.size} values, got {state.shape[0]}")
        self.values[: -self.size] = self.values[self.size :]
        self.values[-self.size :] = state
        return self.values.copy()
