"""Evaluation episodes of a policy on fixed seeds: success rate, episode length, outcomes, video."""

from __future__ import annotations

from collections import Counter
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


def run_episodes(policy, env, episodes: int, seed: int, video: str | Path | None = None, progress: bool = True) -> dict:
    """Play ``episodes`` episodes with seeds ``seed, seed + 1, ...``; deterministic actions.

    ``env`` is a :class:`~edgenavmamba.envs.navigation.BoxStateWrapper`. With ``video``, the first
    successful episode (else the first one) is written as a GIF.
    """
    from tqdm import tqdm

    outcomes: Counter[str] = Counter()
    lengths, frames_kept = [], None
    raw = env.unwrapped
    for episode in tqdm(range(episodes), desc="episodes", disable=not progress):
        state, info = env.reset(seed=seed + episode)
        frames, done, steps = [], False, 0
        while not done:
            if video is not None:
                frames.append(side_by_side(raw.render_obs(), raw.render_top_view(), env.boxes, env.goal))
            action, _ = policy.predict(state, deterministic=True)
            state, _, terminated, truncated, info = env.step(int(action))
            steps += 1
            done = terminated or truncated
        outcomes[info["outcome"]] += 1
        lengths.append(steps)
        if video is not None and (frames_kept is None or (info["is_success"] and not frames_kept[1])):
            frames_kept = (frames, info["is_success"])
    if video is not None and frames_kept:
        from PIL import Image

        images = [Image.fromarray(f) for f in frames_kept[0]]
        images[0].save(video, save_all=True, append_images=images[1:], duration=100, loop=0)
    return {
        "episodes": episodes,
        "seed": seed,
        "success_rate": outcomes["goal"] / episodes,
        "mean_steps": float(np.mean(lengths)),
        "outcomes": {k: outcomes.get(k, 0) for k in ("goal", "wrong_box", "wall", "timeout")},
    }
