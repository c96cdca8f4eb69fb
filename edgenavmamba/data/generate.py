"""Generate the MiniWorld Shapes detection set: red, blue and black boxes with exact labels.

Each image ``i`` has its own seed, drawn from ``(seed, i)``, and is rendered by a fresh reset of
the worker's env, so the output does not depend on the number of workers. Labels are the tight
box of each object's visible part, from an instance-ID render (:mod:`edgenavmamba.envs.labels`);
objects with fewer than ``min_visible_pixels`` visible pixels, or a visible side shorter than
``min_visible_side`` pixels, get no label.

The set is written to ``OUT.partial`` and moved to ``OUT`` only when complete, so an interrupted
run never leaves a half-written set where a good one was.
"""

from __future__ import annotations

import json
import math
import multiprocessing as mp
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from edgenavmamba.errors import EdgeNavError

#: Boxes per image: 0 (background) to 3.
BOX_COUNT_PROBS = (0.05, 0.25, 0.35, 0.35)


@dataclass(frozen=True)
class GenerateConfig:
    """Everything that determines the generated set."""

    num_images: int = 5500
    image_size: int = 224
    seed: int = 0
    val_fraction: float = 0.1
    test_fraction: float = 0.1  # a held-out split, only ever reported (never read by fit)
    domain_rand: bool = True
    min_visible_pixels: int = 12
    min_visible_side: int = 3
    look_at_prob: float = 0.85  # look at one box (else a random pose: boxes anywhere, or none in view)
    occlusion_prob: float = 0.3  # with 2+ boxes: line two up with the camera, one hiding the other


def image_seed(seed: int, index: int) -> int:
    return int(np.random.SeedSequence([seed, index]).generate_state(1)[0])


def split_indices(config: GenerateConfig) -> dict[str, set[int]]:
    """Fixed ``val_fraction`` and ``test_fraction`` of the indices, drawn from the seed.

    Val takes the first indices of one permutation and test the next ones, so adding a test split
    leaves val as it was and takes its images from train.
    """
    for name, fraction in (("--val-fraction", config.val_fraction), ("--test-fraction", config.test_fraction)):
        if not 0 <= fraction < 1:
            raise EdgeNavError(f"{name} must be in [0, 1), got {fraction}")
    num_val = round(config.num_images * config.val_fraction)
    num_test = round(config.num_images * config.test_fraction)
    if num_val + num_test >= config.num_images:
        raise EdgeNavError(
            f"--val-fraction {config.val_fraction} and --test-fraction {config.test_fraction} leave no training "
            f"images out of {config.num_images}"
        )
    order = np.random.default_rng([config.seed, 2**31 - 1]).permutation(config.num_images).tolist()
    return {"val": set(order[:num_val]), "test": set(order[num_val : num_val + num_test])}


def split_of(index: int, splits: dict[str, set[int]]) -> str:
    return next((name for name, indices in splits.items() if index in indices), "train")


def sample_scene(rng: np.random.Generator, config: GenerateConfig):
    """A room with 0-3 boxes and an agent pose like those met while navigating."""
    from edgenavmamba.envs.scene import (
        CEILING_TEXTURES,
        CLASS_NAMES,
        FLOOR_TEXTURES,
        WALL_TEXTURES,
        AgentView,
        BoxSpec,
        SceneSpec,
        choose,
        sample_box_sizes,
    )

    count = int(rng.choice(len(BOX_COUNT_PROBS), p=BOX_COUNT_PROBS))
    room = (float(rng.uniform(4.0, 12.0)), float(rng.uniform(4.0, 12.0)))
    boxes = [BoxSpec(int(rng.integers(len(CLASS_NAMES))), size) for size in sample_box_sizes(rng, count)]
    view, agent_pos, agent_yaw = None, None, None
    if count >= 2 and rng.uniform() < config.occlusion_prob:
        agent_pos, agent_yaw = _line_up(rng, room, boxes)
    if agent_pos is None and count and rng.uniform() < config.look_at_prob:
        # Distances log-uniform from near (the box may overflow the frame; nearer, it drops below
        # it) to far; offsets up to about the half field of view (0.52 rad), so boxes are often
        # cut by the frame edge.
        distance = float(math.exp(rng.uniform(math.log(1.3), math.log(8.0))))
        offset = float(rng.uniform(-0.5, 0.5))
        view = AgentView(target=int(rng.integers(count)), distance=distance, offset=offset)
    if config.domain_rand:
        textures = {
            "floor_tex": choose(rng, FLOOR_TEXTURES),
            "wall_tex": choose(rng, WALL_TEXTURES),
            "ceil_tex": choose(rng, CEILING_TEXTURES),
        }
    else:
        textures = {}
    return SceneSpec(room=room, boxes=boxes, view=view, agent_pos=agent_pos, agent_yaw=agent_yaw, **textures)


def _line_up(rng: np.random.Generator, room: tuple[float, float], boxes: list) -> tuple:
    """Place boxes 0 and 1 on one ray from the camera, 0 in front: 1 is partly or fully hidden.

    Returns the agent's ``(x, z), yaw``, or ``(None, None)`` if the line does not fit the room.
    """
    margin = 0.9
    yaw = float(rng.uniform(-math.pi, math.pi))
    ray = np.array([math.cos(yaw), -math.sin(yaw)])  # MiniWorld: yaw t faces (cos t, -sin t) in (x, z)
    side = np.array([-ray[1], ray[0]])
    front = np.array([rng.uniform(margin, room[0] - margin), rng.uniform(margin, room[1] - margin)])
    back = front + ray * rng.uniform(1.3, 3.0) + side * rng.uniform(-0.5, 0.5)
    agent = front - ray * rng.uniform(1.5, 4.0) + side * rng.uniform(-0.4, 0.4)
    points = (front, back, agent)
    if not all(margin <= p[0] <= room[0] - margin and margin <= p[1] <= room[1] - margin for p in points):
        return None, None
    boxes[0].pos, boxes[1].pos = (float(front[0]), float(front[1])), (float(back[0]), float(back[1]))
    heading = math.atan2(-(back - agent)[1], (back - agent)[0]) + float(rng.uniform(-0.15, 0.15))
    return (float(agent[0]), float(agent[1])), heading


# --------------------------------------------------------------------------------------------
# Workers: one env per process (MiniWorld envs in one process share GL display list 1).
# --------------------------------------------------------------------------------------------
_worker: dict = {}


def _init_worker(config: GenerateConfig, out: str) -> None:
    from edgenavmamba.envs import BoxRoomEnv

    env = BoxRoomEnv(
        image_size=(config.image_size, config.image_size),
        scene_sampler=lambda rng: sample_scene(rng, config),
        domain_rand=config.domain_rand,
    )
    _worker.update(env=env, config=config, out=Path(out), splits=split_indices(config))


def render_sample(env, config: GenerateConfig, index: int) -> tuple[np.ndarray, list[tuple]]:
    """Image ``index`` (RGB) and its label rows ``(class, cx, cy, w, h)``."""
    from edgenavmamba.envs.labels import visible_boxes

    image, _ = env.reset(seed=image_seed(config.seed, index))
    size = config.image_size
    rows = []
    for box in visible_boxes(env, config.min_visible_pixels, config.min_visible_side):
        x1, y1, x2, y2 = box.normalized_xyxy(size, size)
        rows.append((box.class_id, (x1 + x2) / 2, (y1 + y2) / 2, x2 - x1, y2 - y1))
    return image, rows


def _generate_one(index: int) -> tuple[int, str, list[int]]:
    import cv2

    from edgenavmamba.data.yolo import format_label_lines

    env, config, out = _worker["env"], _worker["config"], _worker["out"]
    image, rows = render_sample(env, config, index)
    split = split_of(index, _worker["splits"])
    name = f"{index:06d}"
    cv2.imwrite(str(out / "images" / split / f"{name}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    (out / "labels" / split / f"{name}.txt").write_text(format_label_lines(rows))
    return index, split, [r[0] for r in rows]


def generate_dataset(
    out: str | Path, config: GenerateConfig, workers: int = 1, overwrite: bool = False, progress: bool = True
) -> dict:
    """Render ``config.num_images`` images into the YOLO folder ``out``; return a summary."""
    from tqdm import tqdm

    from edgenavmamba.data.yolo import write_data_yaml
    from edgenavmamba.envs.scene import CLASS_NAMES

    out = Path(out)
    if config.num_images < 1:
        raise EdgeNavError(f"--num-images must be at least 1, got {config.num_images}")
    if out.exists() and any(out.iterdir()) and not overwrite:
        raise EdgeNavError(f"{out} exists and is not empty; pass --overwrite to replace it, or choose another --out")
    split_names = ("train", "val", "test") if split_indices(config)["test"] else ("train", "val")
    partial = out.with_name(out.name + ".partial")
    shutil.rmtree(partial, ignore_errors=True)
    for kind in ("images", "labels"):
        for split in split_names:
            (partial / kind / split).mkdir(parents=True, exist_ok=True)

    os.environ.setdefault("PYGLET_HEADLESS", "True")
    start = time.perf_counter()
    counts = {split: {name: 0 for name in CLASS_NAMES} for split in split_names}
    images = dict.fromkeys(split_names, 0)
    indices = range(config.num_images)
    bar = tqdm(total=config.num_images, desc="rendering", unit="img", disable=not progress)
    if workers <= 1:
        _init_worker(config, str(partial))
        results = map(_generate_one, indices)
        pool = None
    else:
        # spawn: fork deadlocks once a GL context exists in the parent. A worker that dies
        # breaks the executor (an error here) instead of being respawned forever.
        pool = ProcessPoolExecutor(workers, mp.get_context("spawn"), _init_worker, (config, str(partial)))
        results = pool.map(_generate_one, indices, chunksize=16)
    try:
        for _index, split, classes in results:
            images[split] += 1
            for c in classes:
                counts[split][CLASS_NAMES[c]] += 1
            bar.update()
    except BrokenProcessPool as error:
        raise EdgeNavError(f"a render worker died ({error}); {partial} is incomplete, {out} is untouched") from error
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
        _worker.clear()
    wall = time.perf_counter() - start
    write_data_yaml(partial, list(CLASS_NAMES), test="test" in split_names)
    summary = {
        "config": asdict(config),
        "images": images,
        "objects": counts,
        "wall_time_s": round(wall, 2),
        "images_per_s": round(config.num_images / wall, 2),
        "workers": workers,
    }
    (partial / "generation.json").write_text(json.dumps(summary, indent=2) + "\n")
    if out.exists():
        shutil.rmtree(out)
    partial.rename(out)
    return summary
