"""Navigation success per scenario: SB3's last-100-training-episodes rate, and held-out episodes.

    python benchmarks/navigation.py \
        --detectors onnx:edgenavmamba/weights/edgenavmamba_student_dfl.onnx oracle \
        --run three_boxes=runs/nav/three_boxes_stack8_blocked

Plays the shipped policies (``edgenavmamba/weights/ppo_SCENARIO.zip``; ``--policy SCENARIO=ZIP``
plays another) on held-out seeds. ``--run SCENARIO=RUN`` names the ``edgenav navigate train``
folder a policy came from (default ``runs/nav/SCENARIO``), for its training curve and PPO wall
time. Writes benchmarks/results/navigation.json, docs/success_rate.png (success against timesteps,
like the paper's Fig. 8), docs/three_boxes.gif (a successful three-box episode with the first
detector's boxes) and docs/three_boxes_blocked.gif (one whose goal was blocked at the start).
The two pictures go to docs/ only with the project's record (the default ``--out``); another
``--out`` writes the GIF only where ``--video`` says.

``--earlier FILE`` takes the training columns from an earlier record of the same policy (same
scenario and timesteps) when its run folder is not on this machine, and then keeps
docs/success_rate.png as it is.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.measure import git_commit, repo_relative, write_results
from edgenavmamba.navigation.logs import plot_success_curves, ppo_wall_seconds, training_curve
from edgenavmamba.navigation.rollout import EpisodeSetup, run_episodes_parallel, write_episode_gif
from edgenavmamba.navigation.train import load_policy
from edgenavmamba.weights import policy_zip

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
DOCS_VIDEO = ROOT / "docs" / "three_boxes.gif"


def is_project_record(out: Path) -> bool:
    """Whether ``out`` is the project's navigation.json, the record the docs' pictures belong to."""
    return out.resolve() == (RESULTS / "navigation.json").resolve()


TRAINING_COLUMNS = ("timesteps", "training_success_last_100", "ppo_wall_s")


def earlier_training_columns(path: Path) -> dict[tuple[str, int], dict]:
    """``(scenario, timesteps)`` -> the training columns of an earlier navigation record, with where
    they came from; a one-line error if the file is not such a record."""
    try:
        record = json.loads(path.read_text())
        source = {"file": repo_relative(str(path)), "commit": record["commit"], "date": record["date"]}
        found = {}
        for row in record["rows"]:
            if row.get("ppo_wall_s") and row.get("training_success_last_100") is not None:
                found[(row["scenario"], int(row["timesteps"]))] = {
                    **{key: row[key] for key in TRAINING_COLUMNS},
                    "run": row["run"],
                    "training_columns_from": row.get("training_columns_from", source),
                }
        return found
    except (OSError, ValueError, KeyError, TypeError) as error:
        message = f"{path}: not a navigation record ({error}); pass a benchmarks/results/navigation.json"
        raise EdgeNavError(message) from None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["one_box", "two_boxes", "three_boxes"])
    parser.add_argument("--runs", type=Path, default=ROOT / "runs" / "nav")
    parser.add_argument("--run", nargs="+", default=[], metavar="SCENARIO=RUN", help="the run a policy came from")
    parser.add_argument("--policy", nargs="+", default=[], metavar="SCENARIO=ZIP", help="default: the shipped one")
    parser.add_argument("--detectors", nargs="+", default=["oracle"], help="oracle and/or onnx:PATH")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--seed", type=int, default=100_000)
    parser.add_argument("--workers", type=int, default=2, help="episode processes (same result for any)")
    parser.add_argument("--actions", choices=["argmax", "sampled", "both"], default="argmax")
    parser.add_argument("--sampled-only-for", nargs="+", default=None, help="detectors that also get sampled rows")
    parser.add_argument(
        "--video",
        type=Path,
        default=None,
        help="the three-box GIF (default: docs/three_boxes.gif with the project's record, else none)",
    )
    parser.add_argument("--earlier", type=Path, default=None, help="a navigation record, for runs not on this machine")
    parser.add_argument("--out", type=Path, default=RESULTS / "navigation.json")
    args = parser.parse_args()
    try:
        earlier = earlier_training_columns(args.earlier) if args.earlier else {}
    except EdgeNavError as error:
        sys.exit(f"error: {error}")
    commit = git_commit()  # before the plot and the GIFs land in docs/
    project_record = is_project_record(args.out)
    video = args.video or (DOCS_VIDEO if project_record else None)
    rows, curves = [], {}
    runs, policies = dict(item.split("=", 1) for item in args.run), dict(item.split("=", 1) for item in args.policy)
    for scenario in args.scenarios:
        run = Path(runs.get(scenario, args.runs / scenario))
        zip_path = Path(policies.get(scenario, policy_zip(scenario)))
        policy = load_policy(zip_path)
        # The paper's metric and the wall time at the policy's own timesteps (a checkpoint may be shipped).
        curve = training_curve(run, until=policy.num_timesteps)
        training = {
            "run": repo_relative(str(run)),
            "timesteps": policy.num_timesteps,
            "training_success_last_100": curve[-1][1] if curve else None,
            "ppo_wall_s": ppo_wall_seconds(run, until=policy.num_timesteps) if curve else None,
        }
        if curve:
            curves[run.name] = training_curve(run)  # one curve per run, however many scenarios it plays
        elif (scenario, policy.num_timesteps) in earlier:
            training = earlier[(scenario, policy.num_timesteps)]
        for detector in args.detectors:
            modes = {"argmax": (False,), "sampled": (True,), "both": (False, True)}[args.actions]
            if args.sampled_only_for is not None and detector not in args.sampled_only_for:
                modes = tuple(m for m in modes if not m) or modes
            for sampled in modes:
                size = 96 if detector == "oracle" else 224
                setup = EpisodeSetup(str(zip_path), scenario, detector, size)
                start = time.perf_counter()
                result = run_episodes_parallel(setup, args.episodes, args.seed, args.workers, deterministic=not sampled)
                wall = time.perf_counter() - start
                if video is not None and scenario == "three_boxes" and detector == args.detectors[0] and not sampled:
                    # The GIF at 224 px, for people to look at.
                    gif = EpisodeSetup(setup.policy, scenario, detector, 224)
                    gif_policy, env = gif.build()
                    write_episode_gif(gif_policy, env, result["first_success_seed"] or args.seed, video)
                    if result["first_blocked_success_seed"] is not None:
                        blocked = video.with_name(video.stem + "_blocked.gif")
                        write_episode_gif(gif_policy, env, result["first_blocked_success_seed"], blocked)
                    env.close()
                rows.append(
                    {
                        "scenario": scenario,
                        "policy": repo_relative(str(zip_path)),
                        "detector": detector,
                        "actions": "sampled" if sampled else "argmax",
                        **training,
                        "eval_workers": args.workers,
                        "eval_wall_s": wall,
                        **result,
                    }
                )
                mode = "sampled" if sampled else "argmax"
                print(f"{scenario} / {detector} / {mode}: {result['success_rate']:.1%} over {args.episodes} episodes")
    if project_record and curves and not any("training_columns_from" in row for row in rows):
        plot_success_curves(curves, ROOT / "docs" / "success_rate.png")
    elif project_record:
        print("docs/success_rate.png kept: the training logs of its runs are not on this machine")
    write_results(args.out, {"benchmark": "navigation", "rows": rows}, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
