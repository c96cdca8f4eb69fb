"""Accuracy of detectors on the splits of one dataset: mAP, per-class AP and recall by box side.

    python benchmarks/detector_accuracy.py --data data/shapes \\
        --weights edge_student=edgenavmamba/weights/edgenavmamba_student_dfl.onnx:val,test \\
                  teacher=edgenavmamba/weights/edgenavmamba_teacher.ckpt:val \\
        --out benchmarks/results/detector_accuracy.json

Each ``--weights`` entry is ``LABEL=PATH[:SPLITS]`` (splits default to val). Score a detector on
test only if its training split did not hold those images: the shipped checkpoints trained before
the test split existed saw them, so they are scored on val.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.evaluate import evaluate
from edgenavmamba.measure import git_commit, repo_relative, write_results


def parse_entry(text: str) -> tuple[str, Path, list[str]]:
    label, sep, rest = text.partition("=")
    if not sep or not label or not rest:
        raise EdgeNavError(f"--weights {text!r}: expected LABEL=PATH[:SPLITS], e.g. edge=model.onnx:val,test")
    path, _, splits = rest.partition(":")
    return label, Path(path), [s for s in (splits or "val").split(",") if s]


def card_of(path: Path) -> dict:
    card = path.with_name(path.name + ".json")
    return json.loads(card.read_text()) if card.is_file() else {}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--weights", nargs="+", required=True, metavar="LABEL=PATH[:SPLITS]")
    parser.add_argument("--out", type=Path, default=Path("runs/detector_accuracy.json"))
    args = parser.parse_args()
    commit = git_commit()  # the code that scored, whatever lands while it runs
    try:
        rows = []
        for entry in args.weights:
            label, path, splits = parse_entry(entry)
            card = card_of(path)
            for split in splits:
                result = evaluate(path, args.data, split=split)
                result["weights"] = repo_relative(str(path))
                rows.append({"label": label, "variant": card.get("variant"), "card_val": card.get("val_metrics"),
                             "training_config": card.get("training_config"), **result})  # fmt: skip
                print(f"{label} {split}: mAP@0.5 {result['map50']:.4f}  mAP@0.5:0.95 {result['map50_95']:.4f}")
    except EdgeNavError as error:
        print(f"detector_accuracy: error: {error}", file=sys.stderr)
        return 2
    write_results(args.out, {"benchmark": "detector_accuracy", "data": args.data, "rows": rows}, commit=commit)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
