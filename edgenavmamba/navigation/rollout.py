"""Evaluation episodes of a policy on fixed seeds: success rate, episode length, outcomes, video.

Every summary also splits these figures by layout: episodes whose goal was blocked at the start
(another box on the straight walk to it) and the others.
"""

from __future__ import annotations

from collections import Counter
from concurrent.futures import as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from edgenavmamba.envs.scene import CLASS_NAMES


def side_by_side(agent_view: np.ndarray, top_view: np.ndarray, boxes: np.ndarray, goal: int) -> np.ndarray:
    """The agent's view with the state's boxes drawn (goal thick), beside the top view."""
    import cv2

    from edgenavmamba.data.preview import PALETTE

    view = agent_view.copy()
    height, width = view.shape[:2]
    for class_id, (x1, y1, x2, y2) in enumerate(boxes):
        if not (x2 > x1 and y2 > y1):
            continue
        corners = (round(x1 * width), round(y1 * height)), (round(x2 * width) - 1, round(y2 * height) - 1)
        cv2.rectangle(view, *corners, PALETTE[class_id], 2 if class_id == goal else 1)
    top = cv2.resize(top_view, (round(top_view.shape[1] * height / top_view.shape[0]), height))
    frame = np.concatenate([view, top], axis=1)
    cv2.putText(frame, f"goal: {CLASS_NAMES[goal]}", (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1)
    return frame


@dataclass(frozen=True)
class EpisodeSetup:
    """What a process needs to play evaluation episodes: picklable, so worker processes rebuild it."""

    policy: str
    scenario: str = "three_boxes"
    detector: str = "oracle"  # oracle, onnx:PATH or ckpt:PATH
    image_size: int = 96
    wrong_box_ends: str = "reach"  # or "contact": see GoalBoxEnv

    def build(self):
        """``(policy, env)``: the SB3 policy and a :class:`BoxStateWrapper` env with the detector."""
        from edgenavmamba.edge.state import state_size
        from edgenavmamba.envs.navigation import make_goal_env
        from edgenavmamba.navigation.memory import check_memory
        from edgenavmamba.navigation.providers import make_provider
        from edgenavmamba.navigation.train import load_policy

        policy = load_policy(self.policy)
        check_memory(policy, self.policy, state_size())  # the env's state, in one line before the env starts
        env = make_goal_env(self.scenario, image_size=(self.image_size,) * 2, wrong_box_ends=self.wrong_box_ends,
                            provider=make_provider(self.detector))  # fmt: skip
        return policy, env


def play_episode(policy, env, seed: int, deterministic: bool = True, record: bool = False):
    """One episode from ``env.reset(seed=seed)``: ``(outcome, steps, goal_blocked, frames or None)``.

    ``goal_blocked`` is the reset's ``info["goal_blocked"]``: another box lay on the straight walk
    to the goal (:func:`edgenavmamba.envs.navigation.goal_blocked`).

    Sampled actions (``deterministic=False``) draw from torch's generator seeded with ``seed``, so
    an episode is the same whichever process plays it. The policy plays with its memory (a stack of
    its last states, or its LSTM state) from the episode's start: see
    :class:`~edgenavmamba.navigation.memory.PolicyActor`.
    """
    import torch

    from edgenavmamba.navigation.memory import PolicyActor

    actor = PolicyActor(policy, env.observation_space.shape[0])
    if not deterministic:
        torch.manual_seed(seed)
    raw, frames = env.unwrapped, [] if record else None
    state, info = env.reset(seed=seed)
    blocked, done, steps = bool(info["goal_blocked"]), False, 0
    while not done:
        if record:
            frames.append(side_by_side(raw.render_obs(), raw.render_top_view(), env.boxes, env.goal))
        state, _, terminated, truncated, info = env.step(actor(state, deterministic))
        steps += 1
        done = terminated or truncated
    return info["outcome"], steps, blocked, frames


def run_episodes(
    policy,
    env,
    episodes: int,
    seed: int,
    video: str | Path | None = None,
    progress: bool = True,
    deterministic: bool = True,
) -> dict:
    """Play ``episodes`` episodes with seeds ``seed, seed + 1, ...`` in this process.

    ``env`` is a :class:`~edgenavmamba.envs.navigation.BoxStateWrapper`. With ``video``, the first
    successful episode (else the first one) is played again and written as a GIF.
    """
    from tqdm import tqdm

    seeds = range(seed, seed + episodes)
    bar = tqdm(seeds, desc="episodes", disable=not progress)
    played = [play_episode(policy, env, s, deterministic)[:3] for s in bar]
    if video is not None:
        write_episode_gif(policy, env, _first_success(played, seed), video, deterministic)
    return summarize(played, seed)


_worker: tuple | None = None  # (policy, env) of this worker process


def _start_worker(setup: EpisodeSetup) -> None:
    import torch

    global _worker
    torch.set_num_threads(1)
    _worker = setup.build()


def _play_in_worker(seed: int, deterministic: bool) -> tuple[str, int, bool]:
    return play_episode(*_worker, seed, deterministic)[:3]


def run_episodes_parallel(
    setup: EpisodeSetup,
    episodes: int,
    seed: int,
    workers: int = 2,
    video: str | Path | None = None,
    progress: bool = True,
    deterministic: bool = True,
) -> dict:
    """:func:`run_episodes` over ``workers`` processes, one env each (MiniWorld's display lists
    allow one env per process); the same seeds give the same result for any number of workers.

    The setup is built in this process too: bad input fails here in one line, not in a worker, and
    the GIF is replayed here.
    """
    policy, env = setup.build()
    try:
        if workers <= 1:
            return run_episodes(policy, env, episodes, seed, video, progress, deterministic)
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        from tqdm import tqdm

        seeds = list(range(seed, seed + episodes))
        context = multiprocessing.get_context("forkserver")  # fork deadlocks once a GL context exists
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_start_worker, initargs=(setup,)) as pool:
            futures = [pool.submit(_play_in_worker, s, deterministic) for s in seeds]
            for _ in tqdm(as_completed(futures), total=episodes, desc="episodes", disable=not progress):
                pass
            played = [future.result() for future in futures]
        if video is not None:
            write_episode_gif(policy, env, _first_success(played, seed), video, deterministic)
        return summarize(played, seed)
    finally:
        env.close()


def _first_success(played: list[tuple[str, int, bool]], seed: int) -> int:
    return next((seed + i for i, (outcome, *_) in enumerate(played) if outcome == "goal"), seed)


def write_episode_gif(policy, env, seed: int, path: str | Path, deterministic: bool = True) -> Path:
    """Play episode ``seed`` again, recording the agent's view beside the top view, as a GIF."""
    from PIL import Image

    from edgenavmamba.measure import atomic_output

    *_, frames = play_episode(policy, env, seed, deterministic, record=True)
    images = [Image.fromarray(f) for f in frames]
    with atomic_output(path) as partial:
        images[0].save(partial, format="GIF", save_all=True, append_images=images[1:], duration=100, loop=0)
    return Path(path)


OUTCOMES = ("goal", "wrong_box", "wall", "timeout")
#: The layouts a summary is split by: ``info["goal_blocked"]`` at reset.
LAYOUTS = {"blocked": True, "clear": False}


def _tally(played: list[tuple[str, int, bool]]) -> dict:
    """``episodes``, ``success_rate``, ``mean_steps`` and ``outcomes``; rates are None without episodes."""
    outcomes = Counter(outcome for outcome, *_ in played)
    return {
        "episodes": len(played),
        "success_rate": outcomes["goal"] / len(played) if played else None,
        "mean_steps": float(np.mean([steps for _, steps, _ in played])) if played else None,
        "outcomes": {k: outcomes.get(k, 0) for k in OUTCOMES},
    }


def summarize(played: list[tuple[str, int, bool]], seed: int) -> dict:
    """``success_rate``, ``episodes``, ``mean_steps`` and ``outcomes`` of ``(outcome, steps, goal_blocked)``.

    ``goal_blocked`` holds the same figures for the ``blocked`` and the ``clear`` layouts: episodes
    whose straight walk from the start to the goal reaches another box first, and the others.
    """
    total = _tally(played)
    return {
        "episodes": total["episodes"],
        "seed": seed,
        "success_rate": total["success_rate"],
        "mean_steps": total["mean_steps"],
        "outcomes": total["outcomes"],
        "goal_blocked": {name: _tally([p for p in played if p[2] == flag]) for name, flag in LAYOUTS.items()},
        "first_success_seed": _first_success(played, seed) if total["outcomes"]["goal"] else None,
        "first_blocked_success_seed": next(
            (seed + i for i, (outcome, _, blocked) in enumerate(played) if outcome == "goal" and blocked), None
        ),
    }


def format_summary(summary: dict) -> str:
    """A :func:`summarize` result as a table: all episodes, then the blocked and the clear layouts."""
    rows = [("all", summary), *((f"goal {name}", summary["goal_blocked"][name]) for name in LAYOUTS)]
    lines = [f"{'':14s} {'episodes':>8s} {'success':>8s} {'steps':>6s} " + " ".join(f"{k:>9s}" for k in OUTCOMES)]
    for name, tally in rows:
        rate = "-" if tally["success_rate"] is None else f"{tally['success_rate']:.1%}"
        steps = "-" if tally["mean_steps"] is None else f"{tally['mean_steps']:.1f}"
        counts = " ".join(f"{tally['outcomes'][k]:>9d}" for k in OUTCOMES)
        lines.append(f"{name:14s} {tally['episodes']:>8d} {rate:>8s} {steps:>6s} {counts}")
    return "\n".join(lines)
