"""Navigation env throughput: env steps per second with the oracle and with the ONNX student in the
loop, for 1 and 2 SubprocVecEnv workers (random actions, so the figure is the env's, not PPO's).

    python benchmarks/nav_throughput.py --detector edgenavmamba/weights/edgenavmamba_student.onnx

Writes benchmarks/results/nav_throughput.json. All configurations run in one process, one after
another, so their ratios are comparable.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from edgenavmamba.measure import git_commit, write_results

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"


def env_maker(scenario: str, detector: str, image_size: int):
    def make():
        from edgenavmamba.envs.navigation import make_goal_env
        from edgenavmamba.navigation.providers import make_provider

        return make_goal_env(scenario, image_size=(image_size, image_size), provider=make_provider(detector))

    return make


def steps_per_second(scenario: str, detector: str, image_size: int, workers: int, steps: int, seed: int) -> float:
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    makers = [env_maker(scenario, detector, image_size) for _ in range(workers)]
    env = SubprocVecEnv(makers, start_method="forkserver") if workers > 1 else DummyVecEnv(makers)
    try:
        env.seed(seed)
        env.reset()
        rng = np.random.default_rng(seed)
        for _ in range(10):  # warm up (first renders compile display lists)
            env.step(rng.integers(0, 3, size=workers))
        start = time.perf_counter()
        for _ in range(steps // workers):
            env.step(rng.integers(0, 3, size=workers))
        return (steps // workers) * workers / (time.perf_counter() - start)
    finally:
        env.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="three_boxes")
    parser.add_argument("--detector", required=True, help="the ONNX student")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=RESULTS / "nav_throughput.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    # The oracle renders at the training size (96 px); the detector needs its input size (224 px).
    setups = [("oracle", "oracle", 96), ("onnx student", f"onnx:{args.detector}", 224)]
    rows = []
    for label, detector, size in setups:
        for workers in args.workers:
            rate = steps_per_second(args.scenario, detector, size, workers, args.steps, args.seed)
            rows.append({"boxes_from": label, "image_size": size, "workers": workers, "steps_per_s": rate})
            print(f"{label:13s} {size:3d} px, {workers} worker(s): {rate:7.1f} env steps/s")
    write_results(args.out, {"benchmark": "nav_throughput", "scenario": args.scenario, "rows": rows}, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
