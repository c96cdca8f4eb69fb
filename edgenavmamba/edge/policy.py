"""The navigation policy as ONNX (``edgenav navigate --export-onnx``): state -> action logits -> argmax.

The graph maps ``state`` ``(1, 5n + a)`` to ``action_logits`` ``(1, a)``; its argmax is SB3's
``predict(state, deterministic=True)`` (see :func:`edgenavmamba.navigation.train.export_policy_onnx`).
A policy trained on a stack of its last ``k`` states (``memory: {kind: stack, frames: k}``) takes
``(1, k * (5n + a))``, oldest state first, and says so in its metadata (:data:`METADATA_KEYS`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from edgenavmamba.edge.session import describe, load_session
from edgenavmamba.edge.state import ACTIONS
from edgenavmamba.errors import EdgeNavError, InputShapeError

EXPORT_HINT = "export one with edgenav navigate --scenario three_boxes --policy POLICY.zip --export-onnx FILE.onnx"
#: ONNX metadata of an exported policy (strings): its memory kind (``none`` or ``stack``), the number
#: of states it takes, stacked oldest first, and the values per state. A graph without them is memoryless.
METADATA_KEYS = {"kind": "edgenav_memory", "frames": "edgenav_frames", "state_size": "edgenav_state_size"}


class OnnxPolicy:
    """A PPO policy's action logits through onnxruntime; ``policy(state)`` is the greedy action.

    ``frames`` states of ``state_size`` values each make its ``input_size`` (``frames`` is 1 unless
    the policy was trained on a stack: then feed it :class:`~edgenavmamba.edge.state.StateStack`'s
    output, as :class:`~edgenavmamba.edge.pipeline.EdgePipeline` does).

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
        self.input_size = int(in_shape[1])
        self.memory, self.frames, self.state_size = self._memory(self.session.get_modelmeta().custom_metadata_map)
        self.num_actions = out_shape[1] if isinstance(out_shape[1], int) else len(ACTIONS)
        self.actions = ACTIONS if self.num_actions == len(ACTIONS) else tuple(str(i) for i in range(self.num_actions))

    def _memory(self, meta: dict[str, str]) -> tuple[str, int, int]:
        """``(kind, frames, state size)`` from the graph's metadata, checked against its input."""
        kind = meta.get(METADATA_KEYS["kind"], "none")
        if kind not in ("none", "stack"):
            raise EdgeNavError(
                f"{self.path}: a policy with memory {kind!r} does not run on the edge runtime (memoryless and "
                f"stacked policies do); {EXPORT_HINT}"
            )
        try:
            frames = int(meta.get(METADATA_KEYS["frames"], 1))
            size = int(meta.get(METADATA_KEYS["state_size"], self.input_size // max(frames, 1)))
        except ValueError as error:
            raise EdgeNavError(f"{self.path}: unreadable policy metadata {meta}; {EXPORT_HINT}") from error
        if frames < 1 or size < 1 or frames * size != self.input_size:
            raise InputShapeError(
                f"{self.path}: its metadata says {frames} stacked state(s) of {size} values, but the graph takes "
                f"{self.input_size} values; {EXPORT_HINT}"
            )
        if (kind == "stack") != (frames > 1):
            raise EdgeNavError(
                f"{self.path}: its metadata says memory {kind} with {frames} stacked state(s); {EXPORT_HINT}"
            )
        return kind, frames, size

    def logits(self, state: np.ndarray) -> np.ndarray:
        """``(actions,)`` logits for one ``(input size,)`` state (``frames`` states, oldest first)."""
        state = np.asarray(state, np.float32).reshape(1, -1)
        if state.shape[1] != self.input_size:
            stacked = f" ({self.frames} stacked states of {self.state_size})" if self.frames > 1 else ""
            raise InputShapeError(
                f"{self.path}: expected a state of {self.input_size} values{stacked}, got {state.shape[1]}"
            )
        return self.session.run(None, {self.input_name: state})[0][0]

    def __call__(self, state: np.ndarray) -> int:
        """The greedy action (argmax of the logits)."""
        return int(np.argmax(self.logits(state)))
