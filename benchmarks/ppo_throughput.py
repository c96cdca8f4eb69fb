"""PPO training throughput against the number of env workers: does more workers than cores pay?

    python benchmarks/ppo_throughput.py --config nav/variants/three_boxes_stack8_blocked.yaml \\
        --n-envs 2 4 8 16 --updates 8 --out benchmarks/results/ppo_throughput.json

Each row trains the config's PPO from scratch for ``--updates`` updates of the config's rollout
(``n_steps x n_envs`` steps, kept equal across rows by setting ``n_steps``), with oracle boxes, no
evaluation and one learner thread, in a temporary folder. Steps/s is SB3's ``time/fps`` at the last
update: every rollout's env steps and all but the last update's learning, from the first reset.
The rows run one after another in one process, so their ratios compare. Writes ``--out``
(default runs/ppo_throughput.json).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import tempfile
import time
from pathlib import Path

from edgenavmamba.measure import git_commit, write_results
from edgenavmamba.navigation.config import load_nav_config
from edgenavmamba.navigation.train import train_policy

ROOT = Path(__file__).resolve().parent.parent


def last_fps(run: Path) -> float:
    """SB3's ``time/fps`` in the run's last logged update."""
    with open(run / "logs" / "progress.csv", newline="") as handle:
        rows = [row for row in csv.DictReader(handle) if row.get("time/fps")]
    return float(rows[-1]["time/fps"])


def throughput_row(config_path: str, n_envs: int, updates: int) -> dict:
    config = load_nav_config(config_path)
    rollout = config.ppo.n_steps * config.n_envs
    if rollout % n_envs:
        raise SystemExit(f"{n_envs} workers do not divide the config's {rollout}-step rollout")
    config = dataclasses.replace(
        config,
        n_envs=n_envs,
        total_timesteps=updates * rollout,
        ppo=dataclasses.replace(config.ppo, n_steps=rollout // n_envs),
        eval=dataclasses.replace(config.eval, every_steps=10 * updates * rollout, episodes=1),
    )
    with tempfile.TemporaryDirectory(prefix="ppo_throughput_") as folder:
        start = time.perf_counter()
        train_policy(config, folder, progress=False)
        wall = time.perf_counter() - start
        fps = last_fps(Path(folder))
    print(f"{n_envs:2d} workers: {fps:6.1f} steps/s ({wall:.0f} s with start-up)")
    return {"n_envs": n_envs, "n_steps": rollout // n_envs, "timesteps": updates * rollout,
            "steps_per_s": fps, "wall_s": wall}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default="nav/variants/three_boxes_stack8_blocked.yaml")
    parser.add_argument("--n-envs", type=int, nargs="+", default=[2, 4, 8, 16])
    parser.add_argument("--updates", type=int, default=8)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "ppo_throughput.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    rows = [throughput_row(args.config, n_envs, args.updates) for n_envs in args.n_envs]
    payload = {"benchmark": "ppo_throughput", "config": args.config, "learner_threads": 1, "rows": rows}
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
