"""Pick a navigation run's checkpoint on validation episodes (never the report seeds).

    python benchmarks/select_policy.py --run runs/nav/three_boxes_stack8 --every 100000 \\
        --out benchmarks/results/policy_selection.json

Plays every ``--every``-th checkpoint of an ``edgenav navigate train`` run on ``--episodes``
validation seeds (from 50,000; reports play 100,000 on) with oracle boxes and argmax actions, under
the run's own rules, and names the best (ties go to the earlier checkpoint). Ship it with
``python benchmarks/ship_policies.py --policy SCENARIO=CHECKPOINT``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from edgenavmamba.measure import git_commit, repo_relative, write_results
from edgenavmamba.navigation.rollout import EpisodeSetup, run_episodes_parallel

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--every", type=int, default=100_000, help="timesteps between the checkpoints played")
    parser.add_argument("--scenario", default=None, help="default: the run's")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=50_000, help="first validation seed")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "policy_selection.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    config = json.loads((args.run / "config.json").read_text())
    scenario = args.scenario or config["scenario"]
    rules = config["env"].get("wrong_box_ends", "reach")
    checkpoints = sorted(args.run.glob("checkpoints/ppo_*_steps.zip"), key=lambda p: int(p.stem.split("_")[1]))
    chosen = [p for p in checkpoints if int(p.stem.split("_")[1]) % args.every == 0]
    rows = []
    for path in chosen:
        setup = EpisodeSetup(str(path), scenario, "oracle", 96, rules)
        result = run_episodes_parallel(setup, args.episodes, args.seed, args.workers, progress=False)
        rows.append({"checkpoint": repo_relative(str(path)), "timesteps": int(path.stem.split("_")[1]), **result})
        print(f"{path.name}: {result['success_rate']:.1%} on {args.episodes} validation episodes")
    best = max(rows, key=lambda r: (r["success_rate"], -r["timesteps"]))
    print(f"best on validation: {best['checkpoint']} ({best['success_rate']:.1%})")
    write_results(args.out, {"benchmark": "policy_selection", "run": repo_relative(str(args.run)),
                             "scenario": scenario, "detector": "oracle", "actions": "argmax",
                             "best": best["checkpoint"], "rows": rows}, commit=commit)  # fmt: skip


if __name__ == "__main__":
    main()
