"""Shapes generator throughput at 224x224 with 1 and 2 workers, and the full 5,500-image set.

    python benchmarks/dataset.py                          # throughput only
    python benchmarks/dataset.py --full-out data/shapes   # also the full set, by the CLI command

Writes benchmarks/results/dataset.json.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from edgenavmamba.data.generate import GenerateConfig, generate_dataset
from edgenavmamba.measure import git_commit, write_results

RESULTS = Path(__file__).parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-images", type=int, default=1000)
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2])
    parser.add_argument("--full-out", type=Path, default=None, help="also generate the full set here")
    parser.add_argument("--out", type=Path, default=RESULTS / "dataset.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    rows = []
    for workers in args.workers:
        with tempfile.TemporaryDirectory() as tmp:
            config = GenerateConfig(num_images=args.num_images, image_size=224, seed=0)
            start = time.perf_counter()
            generate_dataset(Path(tmp) / "shapes", config, workers=workers, progress=False)
            wall = time.perf_counter() - start
        rows.append(
            {"workers": workers, "images": args.num_images, "wall_s": wall, "images_per_s": args.num_images / wall}
        )
        print(f"{workers} worker(s): {args.num_images / wall:.1f} images/s")
    payload = {"benchmark": "dataset", "image_size": 224, "throughput": rows}
    if args.full_out is not None:
        command = [
            "edgenav", "dataset", "generate", "--out", str(args.full_out), "--num-images", "5500",
            "--image-size", "224", "--seed", "0", "--workers", "2", "--overwrite",
        ]  # fmt: skip
        start = time.perf_counter()
        subprocess.run(command, check=True, stdout=sys.stdout, stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - start
        summary = json.loads((args.full_out / "generation.json").read_text())
        payload["full_set"] = {
            "command": shlex.join(command),
            "wall_s": wall,
            "images": summary["images"],
            "objects": summary["objects"],
        }
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
