"""The on-robot loop: frame -> detector -> best box per class -> state -> policy -> action.

>>> pipeline = EdgePipeline("edgenavmamba_student_dfl.onnx", "ppo_three_boxes.onnx", goal="red")
>>> summary = pipeline.run(0, on_action=lambda r: robot.send(r.action_name))  # camera 0
>>> for result in pipeline.stream("frames/"):                                 # or iterate
...     print(result.index, result.action_name, result.latency_ms["total"])

The previous action in the state is the pipeline's own previous action; :meth:`EdgePipeline.reset`
starts a new episode (no previous action), e.g. when the goal changes. A policy trained on a stack of
its last ``k`` states gets them from a :class:`~edgenavmamba.edge.state.StateStack`, zero-filled at
reset as SB3's ``VecFrameStack`` is in training.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from edgenavmamba.edge.detector import OnnxDetector
from edgenavmamba.edge.policy import OnnxPolicy
from edgenavmamba.edge.sources import frames
from edgenavmamba.edge.state import StateStack, box_state, state_size
from edgenavmamba.errors import EdgeNavError
from edgenavmamba.weights import DEFAULT_DETECTOR, policy_onnx


@dataclass
class FrameResult:
    """What the pipeline did with one frame."""

    index: int
    source: str
    boxes: np.ndarray  # (classes, 4) normalised x1 y1 x2 y2, zeros where not detected
    state: np.ndarray  # (5n + a,): this frame's state (a stacked policy is fed the last k of them)
    logits: np.ndarray  # (a,)
    action: int
    action_name: str
    latency_ms: dict[str, float]  # preprocess, detector, decode, policy, total

    def to_dict(self, classes: tuple[str, ...]) -> dict[str, Any]:
        """A JSON-ready record: boxes by class name (None where not detected), latencies rounded."""
        return {
            "frame": self.index,
            "source": self.source,
            "action": self.action_name,
            "action_id": self.action,
            "boxes": {
                name: ([round(float(v), 5) for v in box] if box.any() else None)
                for name, box in zip(classes, self.boxes, strict=True)
            },
            "latency_ms": {key: round(value, 3) for key, value in self.latency_ms.items()},
        }


@dataclass
class RunSummary:
    """Totals of one :meth:`EdgePipeline.run`."""

    frames: int = 0
    wall_s: float = 0.0
    actions: Counter = field(default_factory=Counter)
    mean_latency_ms: float = 0.0
    interrupted: bool = False  # stopped by Ctrl-C (with ``stop_on_interrupt``)

    @property
    def fps(self) -> float:
        return self.frames / self.wall_s if self.wall_s > 0 else 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "frames": self.frames,
            "wall_s": round(self.wall_s, 3),
            "fps": round(self.fps, 2),
            "mean_latency_ms": round(self.mean_latency_ms, 3),
            "actions": dict(self.actions),
            "interrupted": self.interrupted,
        }


class EdgePipeline:
    """Detector and policy ONNX files (or loaded :class:`OnnxDetector` / :class:`OnnxPolicy`) and a goal.

    Args:
        detector: an exported detector ``.onnx`` (its model card beside it) or an :class:`OnnxDetector`.
        policy: a policy ``.onnx`` from ``edgenav navigate --export-onnx`` or an :class:`OnnxPolicy`.
        goal: the goal class, by name (``"red"``) or index.
        threads: detector intra-op threads (0 = all cores).
        conf_threshold: override the model card's confidence threshold.
    """

    def __init__(
        self,
        detector: str | os.PathLike | OnnxDetector,
        policy: str | os.PathLike | OnnxPolicy,
        goal: str | int = 0,
        threads: int = 0,
        conf_threshold: float | None = None,
    ) -> None:
        self.detector = (
            detector if isinstance(detector, OnnxDetector) else OnnxDetector(detector, None, conf_threshold, threads)
        )
        self.policy = policy if isinstance(policy, OnnxPolicy) else OnnxPolicy(policy)
        expected = state_size(self.detector.num_classes, self.policy.num_actions)
        if self.policy.state_size != expected:
            raise EdgeNavError(
                f"{self.policy.path}: this policy takes {self.policy.state_size} state values, but detector "
                f"{self.detector.path} has {self.detector.num_classes} classes (state 5 x "
                f"{self.detector.num_classes} + {self.policy.num_actions} = {expected}); use a policy trained "
                "for this detector's classes"
            )
        self.goal = self.goal_index(goal)
        self.last_action: int | None = None
        self.history = StateStack(self.policy.frames, self.policy.state_size)
        self._index = 0

    @property
    def classes(self) -> tuple[str, ...]:
        return self.detector.classes

    def goal_index(self, goal: str | int) -> int:
        """A goal class index from a name or an index, checked."""
        if isinstance(goal, str) and not goal.isdigit():
            if goal not in self.classes:
                raise EdgeNavError(f"unknown goal {goal!r}; the detector's classes are {', '.join(self.classes)}")
            return self.classes.index(goal)
        index = int(goal)
        if not 0 <= index < len(self.classes):
            raise EdgeNavError(f"goal index {index} out of range; the detector has {len(self.classes)} classes")
        return index

    def reset(self, goal: str | int | None = None) -> None:
        """A new episode: forget the previous action and states (and change the goal if one is given)."""
        if goal is not None:
            self.goal = self.goal_index(goal)
        self.last_action = None
        self.history.reset()
        self._index = 0

    def step(self, image: np.ndarray, source: str = "") -> FrameResult:
        """One RGB ``uint8`` frame (any size) -> the action, with boxes, state and latencies."""
        t0 = time.perf_counter()
        boxes, latency = self.detector.timed_boxes(image)
        t1 = time.perf_counter()
        state = box_state(boxes, self.goal, self.last_action, self.policy.num_actions)
        logits = self.policy.logits(self.history.push(state))
        action = int(np.argmax(logits))
        t2 = time.perf_counter()
        latency["policy"] = (t2 - t1) * 1e3
        latency["total"] = (t2 - t0) * 1e3
        result = FrameResult(self._index, source, boxes, state, logits, action, self.policy.actions[action], latency)
        self.last_action = action
        self._index += 1
        return result

    def stream(self, source: str | int | os.PathLike, max_frames: int | None = None) -> Iterator[FrameResult]:
        """:meth:`step` over a frame source (image, folder, video or camera index; see :func:`frames`)."""
        if max_frames is not None and max_frames <= 0:
            return
        for count, (name, image) in enumerate(frames(source), start=1):
            yield self.step(image, name)
            if max_frames is not None and count >= max_frames:
                return

    def run(
        self,
        source: str | int | os.PathLike,
        on_action: Callable[[FrameResult], bool | None] | None = None,
        max_frames: int | None = None,
        stop_on_interrupt: bool = False,
    ) -> RunSummary:
        """Run over ``source``, calling ``on_action(result)`` after each frame; it may return ``False`` to stop.

        With ``stop_on_interrupt``, Ctrl-C ends the run as the end of the source would (a camera
        has no end), and the summary says so.
        """
        summary, start, latency = RunSummary(), time.perf_counter(), 0.0
        try:
            for result in self.stream(source, max_frames):
                summary.frames += 1
                summary.actions[result.action_name] += 1
                latency += result.latency_ms["total"]
                if on_action is not None and on_action(result) is False:
                    break
        except KeyboardInterrupt:
            if not stop_on_interrupt:
                raise
            summary.interrupted = True
        summary.wall_s = time.perf_counter() - start
        summary.mean_latency_ms = latency / summary.frames if summary.frames else 0.0
        return summary


# --------------------------------------------------------------------------------------------
# edgenav run
# --------------------------------------------------------------------------------------------
# DEFAULT_DETECTOR (edgenavmamba.weights), the edge student: above the paper's student on test mAP
# at under half its latency (docs/edge.md, "The students"); every command's default.
DEFAULT_POLICY = policy_onnx("three_boxes")


def default_model(path: str | None, default: Path, how: str) -> Path:
    """``path``, or the shipped file, or an error saying how to make it."""
    if path is not None:
        return Path(path)
    if not default.is_file():
        raise EdgeNavError(f"{default}: no shipped model here; pass one, or make it with {how}")
    return default


def run_command(
    detector: str | None,
    policy: str | None,
    source: str,
    goal: str,
    max_frames: int | None = None,
    json_lines: bool = False,
    threads: int = 0,
    conf_threshold: float | None = None,
    progress: bool | None = None,
) -> RunSummary:
    """``edgenav run``: JSON lines on stdout with ``json_lines``; an FPS readout (tqdm) on stderr."""
    import json
    import sys

    from tqdm import tqdm

    detector_path = default_model(
        detector,
        DEFAULT_DETECTOR,
        f"edgenav export --weights CKPT --out edgenavmamba/weights/{DEFAULT_DETECTOR.name}",
    )
    policy_path = default_model(
        policy,
        DEFAULT_POLICY,
        "edgenav navigate --scenario three_boxes --export-onnx edgenavmamba/weights/ppo_three_boxes.onnx",
    )
    pipeline = EdgePipeline(detector_path, policy_path, goal, threads, conf_threshold)
    bar = tqdm(total=max_frames, unit="frame", desc="edgenav run", disable=None if progress is None else not progress)
    start = time.perf_counter()

    def emit(result: FrameResult) -> None:
        if json_lines:
            print(json.dumps(result.to_dict(pipeline.classes)), flush=True)
        fps = (result.index + 1) / max(time.perf_counter() - start, 1e-9)
        bar.set_postfix(
            action=result.action_name, ms=f"{result.latency_ms['total']:.1f}", fps=f"{fps:.1f}", refresh=False
        )
        bar.update()

    try:
        summary = pipeline.run(source, emit, max_frames, stop_on_interrupt=True)
    finally:
        bar.close()
    counts = ", ".join(f"{name} {summary.actions.get(name, 0)}" for name in pipeline.policy.actions)
    line = (
        f"{summary.frames} frames from {source} in {summary.wall_s:.2f} s: {summary.fps:.1f} FPS, "
        f"{summary.mean_latency_ms:.1f} ms per frame (goal {pipeline.classes[pipeline.goal]}); {counts}"
        + ("; interrupted" if summary.interrupted else "")
    )
    print(line, file=sys.stderr if json_lines else sys.stdout)
    return summary
