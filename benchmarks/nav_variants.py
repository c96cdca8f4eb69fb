"""Navigation policy variants side by side at equal timesteps: memory, network and task rules.

    python benchmarks/nav_variants.py --timesteps 500000 \\
        --variant paper=runs/nav/three_boxes_paper stack8=runs/nav/three_boxes_stack8 \\
        --out benchmarks/results/nav_variants.json

Each ``NAME=RUN`` is an ``edgenav navigate train --out RUN`` folder. Its checkpoint at
``--timesteps`` plays the same held-out episodes (seeds from 100000; training selects on 50000 on)
with oracle boxes and argmax actions, under the rules it was trained with. The PPO wall time and
steps/s are read from the run's logs up to that checkpoint; runs on one machine only compare.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from edgenavmamba.measure import git_commit, write_results
from edgenavmamba.navigation.logs import checkpoint_at, plot_success_curves, ppo_wall_seconds, training_curve
from edgenavmamba.navigation.rollout import EpisodeSetup, run_episodes_parallel

ROOT = Path(__file__).resolve().parent.parent


def variant_row(name: str, run: Path, timesteps: int, episodes: int, seed: int, workers: int) -> dict:
    config = json.loads((run / "config.json").read_text())
    checkpoint = checkpoint_at(run, timesteps)
    steps = int(checkpoint.stem.split("_")[1])
    rules = config["env"].get("wrong_box_ends", "reach")
    setup = EpisodeSetup(str(checkpoint), config["scenario"], "oracle", 96, rules)
    start = time.perf_counter()
    result = run_episodes_parallel(setup, episodes, seed, workers)
    curve = training_curve(run, until=steps)
    wall = ppo_wall_seconds(run, until=steps)
    print(f"{name}: {result['success_rate']:.1%} over {episodes} episodes ({time.perf_counter() - start:.0f} s)")
    return {
        "variant": name,
        "run": run.name,
        "scenario": config["scenario"],
        "memory": config["memory"],
        "net_arch": config["policy"]["net_arch"],
        "n_envs": config["n_envs"],
        "wrong_box_ends": rules,
        "oracle": config["oracle"],
        "timesteps": steps,
        "ppo_wall_s": wall,
        "steps_per_s": steps / wall if wall else None,
        "training_success_last_100": curve[-1][1] if curve else None,
        "detector": "oracle",
        "actions": "argmax",
        **result,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variant", nargs="+", required=True, metavar="NAME=RUN")
    parser.add_argument("--timesteps", type=int, required=True, help="compare every run at this checkpoint")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=100_000)
    parser.add_argument("--workers", type=int, default=2, help="episode processes (same result for any)")
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "nav_variants.json")
    parser.add_argument("--plot", type=Path, default=None, help="training success curves of the variants (PNG)")
    args = parser.parse_args()
    commit = git_commit()  # before the plot lands in docs/
    variants = [item.split("=", 1) for item in args.variant]
    rows = [
        variant_row(name, Path(run), args.timesteps, args.episodes, args.seed, args.workers) for name, run in variants
    ]
    if args.plot:
        plot_success_curves({name: training_curve(Path(run)) for name, run in variants}, args.plot, mark=args.timesteps)
    write_results(args.out, {"benchmark": "nav_variants", "rows": rows}, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
