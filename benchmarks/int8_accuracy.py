"""mAP of the int8 student against its fp32 ONNX on one split (the accuracy side of int8).

    python benchmarks/int8_accuracy.py --data data/shapes \\
        --fp32 edgenavmamba/weights/edgenavmamba_student.onnx \\
        --int8 edgenavmamba/weights/edgenavmamba_student_int8.onnx

Writes benchmarks/results/int8_accuracy.json (file sizes too); latency is ``edgenav bench``'s.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edgenavmamba.evaluate import evaluate
from edgenavmamba.measure import git_commit, write_results
from edgenavmamba.models.profile import BYTES_PER_MB

RESULTS = Path(__file__).resolve().parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--fp32", type=Path, required=True)
    parser.add_argument("--int8", type=Path, required=True)
    parser.add_argument("--split", default="val", help="the split to score (val, or test when the data has one)")
    parser.add_argument("--out", type=Path, default=RESULTS / "int8_accuracy.json")
    args = parser.parse_args()
    commit = git_commit()  # the code that scored, whatever lands while it runs
    rows = []
    for precision, path in (("fp32", args.fp32), ("int8", args.int8)):
        result = evaluate(path, args.data, split=args.split)
        rows.append({"precision": precision, "file_mb": path.stat().st_size / BYTES_PER_MB, **result})
        print(f"{precision}: mAP@0.5 {result['map50']:.4f}, mAP@0.5:0.95 {result['map50_95']:.4f}")
    drop = {k: rows[0][k] - rows[1][k] for k in ("map50", "map50_95")}
    payload = {"benchmark": "int8_accuracy", "data": args.data, "split": args.split, "rows": rows, "drop": drop}
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
