"""Ship trained detectors as package data, and check the shipped ONNX student against its checkpoint.

    python benchmarks/ship_weights.py --data data/shapes \\
        --student runs/student/checkpoints/best.ckpt --teacher runs/teacher/checkpoints/best.ckpt

Exports the student and the teacher to ONNX and to weights-only checkpoints, each with its model
card, evaluates the ONNX student and its checkpoint on the val split, and moves the files into
``edgenavmamba/weights/`` only when the two mAPs agree within 0.005 (else exit 1, nothing shipped).
The figures go to ``benchmarks/results/shipped_weights.json``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from pathlib import Path

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.evaluate import evaluate
from edgenavmamba.measure import write_results
from edgenavmamba.training.callbacks import export_checkpoint
from edgenavmamba.weights import WEIGHTS_DIR

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
TOLERANCE = 0.005


def run_config(checkpoint: Path) -> str | None:
    """The LightningCLI config saved beside the run that wrote ``checkpoint`` (runs/NAME/version_*/)."""
    configs = sorted(checkpoint.parent.parent.glob("version_*/config.yaml"))
    return str(configs[-1]) if configs else None


def ship(args: argparse.Namespace) -> int:
    student_metrics = evaluate(args.student, args.data, args.image_size)
    teacher_metrics = evaluate(args.teacher, args.data, args.image_size)
    # Everything is written beside the shipped files first and moved in only once it checks out.
    staging = Path(tempfile.mkdtemp(prefix=".staging.", dir=WEIGHTS_DIR))
    try:
        files = []
        for name, checkpoint, metrics in (
            ("edgenavmamba_student", args.student, student_metrics),
            ("edgenavmamba_teacher", args.teacher, teacher_metrics),
        ):
            card_metrics = {"val/map50": metrics["map50"], "val/map50_95": metrics["map50_95"]}
            for fmt in ("onnx", "ckpt"):
                path = staging / f"{name}.{fmt}"
                export_checkpoint(checkpoint, path, fmt, args.image_size, card_metrics, run_config(checkpoint))
                files += [(path, checkpoint), (path.with_name(path.name + ".json"), checkpoint)]
        onnx_metrics = evaluate(staging / "edgenavmamba_student.onnx", args.data)
        ckpt_metrics = evaluate(staging / "edgenavmamba_student.ckpt", args.data, args.image_size)
        delta = {k: abs(onnx_metrics[k] - ckpt_metrics[k]) for k in ("map50", "map50_95")}
        within = all(d <= TOLERANCE for d in delta.values())
        shipped = {}
        if within:
            for path, checkpoint in files:
                os.replace(path, WEIGHTS_DIR / path.name)
                shipped[path.name] = {"from": str(checkpoint), "bytes": (WEIGHTS_DIR / path.name).stat().st_size}
                print(f"wrote {WEIGHTS_DIR / path.name}")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for result in (onnx_metrics, ckpt_metrics):  # name the shipped files, not the staging copies
        result["weights"] = str(Path("edgenavmamba/weights") / Path(result["weights"]).name)
    payload = {
        "benchmark": "shipped_weights",
        "data": args.data,
        "shipped": shipped,
        "student_onnx": onnx_metrics,
        "student_ckpt": ckpt_metrics,
        "teacher_ckpt": teacher_metrics,
        "abs_difference": delta,
        "tolerance": TOLERANCE,
        "within_tolerance": within,
    }
    write_results(args.out, payload)
    print(f"wrote {args.out}: ONNX vs checkpoint, |d mAP@0.5| {delta['map50']:.4f}, |d mAP@0.5:0.95| "
          f"{delta['map50_95']:.4f}" + ("" if within else "; outside the tolerance, nothing shipped"))  # fmt: skip
    return 0 if within else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--student", type=Path, required=True)
    parser.add_argument("--teacher", type=Path, required=True)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--out", type=Path, default=RESULTS / "shipped_weights.json")
    args = parser.parse_args()
    try:
        return ship(args)
    except EdgeNavError as error:
        print(f"ship_weights: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
