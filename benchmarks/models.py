"""Params, fp32 size and MACs (with and without the scan) of every registered variant.

python benchmarks/models.py            # writes benchmarks/results/models.json
"""

from __future__ import annotations

import argparse
from pathlib import Path

from tqdm import tqdm

from edgenavmamba.measure import git_commit, write_results
from edgenavmamba.models import DEFAULT_D_STATE, create_detector, list_detectors
from edgenavmamba.models.profile import profile_model

RESULTS = Path(__file__).parent / "results"

# Paper Table II, for the comparison columns.
PAPER = {"edgenavmamba_student": (639_000, 0.15e9), "edgenavmamba_teacher": (2_400_000, 0.47e9)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--img-size", type=int, default=224)
    parser.add_argument("--d-states", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--out", type=Path, default=RESULTS / "models.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    rows = []
    jobs = [(name, d) for name in list_detectors() for d in args.d_states]
    for name, d_state in tqdm(jobs, desc="profiling"):
        profile = profile_model(create_detector(name, d_state=d_state), name, (args.img_size, args.img_size))
        row = {**profile.to_dict(), "d_state": d_state, "default": d_state == DEFAULT_D_STATE}
        if name in PAPER:
            row["paper_params"], row["paper_macs"] = PAPER[name]
        rows.append(row)
    write_results(args.out, {"benchmark": "models", "default_d_state": DEFAULT_D_STATE, "rows": rows}, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
