"""The navigation policy as ONNX (``edgenav navigate --export-onnx``): state -> action logits -> argmax.

The graph maps ``state`` ``(1, 5n + a)`` to ``action_logits`` ``(1, a)``; its argmax is SB3's
``predict(state, deterministic=True)`` (see :func:`edgenavmamba.navigation.train.export_policy_onnx`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from edgenavmamba.edge.session import describe, load_session
from edgenavmamba.edge.state import ACTIONS
from edgenavmamba.errors import InputShapeError

EXPORT_HINT = "export one with edgenav navigate --scenario three_boxes --policy POLICY.zip --export-onnx FILE.onnx"


class OnnxPolicy:
    """A PPO policy's action logits through onnxruntime; ``policy(state)`` is the greedy action.

    Args:
        path: the ``.onnx`` file.
        threads: onnxruntime intra-op threads (the MLP is tiny: 1 is fastest).
    """

    def __init__(self, path: str | os.PathLike, threads: int = 1) -> None:
        self.path = path = Path(path)
        self.session = load_session(path, "ONNX policy", EXPORT_HINT, threads)
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        in_shape = list(inputs[0].shape) if len(inputs) == 1 else []
        out_shape = list(outputs[0].shape) if len(outputs) == 1 else []
        if len(in_shape) != 2 or not isinstance(in_shape[1], int) or len(out_shape) != 2:
            raise InputShapeError(
                f"{path}: a policy takes one input (1, state size) and gives one output (1, actions), this graph "
                f"takes {describe(inputs)} and gives {describe(outputs)}; {EXPORT_HINT}"
            )
        self.input_name = inputs[0].name
        self.state_size = int(in_shape[1])
        self.num_actions = out_shape[1] if isinstance(out_shape[1], int) else len(ACTIONS)
        self.actions = ACTIONS if self.num_actions == len(ACTIONS) else tuple(str(i) for i in range(self.num_actions))

    def logits(self, state: np.ndarray) -> np.ndarray:
        """``(actions,)`` logits for one ``(state size,)`` state."""
        state = np.asarray(state, np.float32).reshape(1, -1)
        if state.shape[1] != self.state_size:
            raise InputShapeError(f"{self.path}: expected a state of {self.state_size} values, got {state.shape[1]}")
        return self.session.run(None, {self.input_name: state})[0][0]

    def __call__(self, state: np.ndarray) -> int:
        """The greedy action (argmax of the logits)."""
        return int(np.argmax(self.logits(state)))
