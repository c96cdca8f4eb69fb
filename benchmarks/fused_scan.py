"""Training step time of the student with the chunked and the fused CPU scan, per d_state.

A detection training step (forward, backward, Adam) of ``edgenavmamba_student`` at batch 32 and
224 px, on every core, for each ``d_state`` and scan backend; the ratio is chunked / fused,
measured side by side in one run. This is what decides whether ``d_state > 1`` can be trained on
a CPU at all.

    python benchmarks/fused_scan.py        # writes benchmarks/results/fused_scan.json
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

import torch
from tqdm import tqdm
from train_speed import synthetic_batch  # benchmarks/ is on sys.path when run as a script

from edgenavmamba.measure import git_commit, latency_stats, write_results
from edgenavmamba.models import fused_scan
from edgenavmamba.training import DetectorModule

RESULTS = Path(__file__).parent / "results"
BACKENDS = ("chunked", "fused")


def step_seconds(d_state: int, backend: str, images, targets, repeats: int) -> float:
    torch.manual_seed(0)
    module = DetectorModule(model="edgenavmamba_student", model_kwargs={"d_state": d_state, "scan_backend": backend})
    module.train()
    optimizer = torch.optim.Adam(module.trainable_parameters(), lr=1e-4)

    def step() -> None:
        loss = module.detection_loss(module.model(images), targets, images)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    return latency_stats(step, repeats=repeats, warmup=1)["p50_ms"] / 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d-states", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS / "fused_scan.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    if fused_scan.load_kernel() is None:
        raise SystemExit("error: the fused CPU scan cannot be built here (it needs a C++ compiler and ninja)")
    images, targets = synthetic_batch(args.batch_size, args.image_size)
    rows = []
    for d_state in tqdm(args.d_states, desc="d_state"):
        seconds = {backend: step_seconds(d_state, backend, images, targets, args.repeats) for backend in BACKENDS}
        rows.append(
            {
                "d_state": d_state,
                "chunked_seconds_per_step": seconds["chunked"],
                "fused_seconds_per_step": seconds["fused"],
                "speedup": seconds["chunked"] / seconds["fused"],
            }
        )
        tqdm.write(f"d_state {d_state}: chunked {seconds['chunked']:.2f} s, fused {seconds['fused']:.2f} s per step")
    payload = {
        "benchmark": "fused_scan",
        "model": "edgenavmamba_student",
        "batch_size": args.batch_size,
        "image_size": args.image_size,
        "threads": torch.get_num_threads(),
        "cpus": os.cpu_count(),
        "rows": rows,
    }
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
