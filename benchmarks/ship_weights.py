"""Ship trained detectors as package data, and check the shipped ONNX student against its checkpoint.

    python benchmarks/ship_weights.py --data data/shapes \\
        --student runs/student/checkpoints/best.ckpt --teacher runs/teacher/checkpoints/best.ckpt

Writes into ``edgenavmamba/weights/``: ``edgenavmamba_student.onnx`` and ``edgenavmamba_student.ckpt``
(weights only), ``edgenavmamba_teacher.ckpt``, each with its model card; then evaluates the shipped
ONNX student and its checkpoint on the val split (``benchmarks/results/shipped_weights.json``).
Exits 1 when their mAPs differ by more than 0.005.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from edgenavmamba.evaluate import evaluate
from edgenavmamba.measure import write_results
from edgenavmamba.training.callbacks import export_checkpoint

ROOT = Path(__file__).resolve().parent.parent
WEIGHTS = ROOT / "edgenavmamba" / "weights"
RESULTS = ROOT / "benchmarks" / "results"
TOLERANCE = 0.005


def run_config(checkpoint: Path) -> str | None:
    """The LightningCLI config saved beside the run that wrote ``checkpoint`` (runs/NAME/version_*/)."""
    configs = sorted(checkpoint.parent.parent.glob("version_*/config.yaml"))
    return str(configs[-1]) if configs else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--student", type=Path, required=True)
    parser.add_argument("--teacher", type=Path, required=True)
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--out", type=Path, default=RESULTS / "shipped_weights.json")
    args = parser.parse_args()

    student_metrics = evaluate(args.student, args.data, args.image_size)
    teacher_metrics = evaluate(args.teacher, args.data, args.image_size)
    shipped = {}
    for name, checkpoint, metrics, formats in (
        ("edgenavmamba_student", args.student, student_metrics, ("onnx", "ckpt")),
        ("edgenavmamba_teacher", args.teacher, teacher_metrics, ("ckpt",)),
    ):
        card_metrics = {"val/map50": metrics["map50"], "val/map50_95": metrics["map50_95"]}
        for fmt in formats:
            path = WEIGHTS / f"{name}.{fmt}"
            export_checkpoint(checkpoint, path, fmt, args.image_size, card_metrics, run_config(checkpoint))
            shipped[path.name] = {"from": str(checkpoint), "bytes": path.stat().st_size}
            print(f"wrote {path}")

    onnx_metrics = evaluate(WEIGHTS / "edgenavmamba_student.onnx", args.data)
    ckpt_metrics = evaluate(WEIGHTS / "edgenavmamba_student.ckpt", args.data, args.image_size)
    delta = {k: abs(onnx_metrics[k] - ckpt_metrics[k]) for k in ("map50", "map50_95")}
    within = all(d <= TOLERANCE for d in delta.values())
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
          f"{delta['map50_95']:.4f}")  # fmt: skip
    return 0 if within else 1


if __name__ == "__main__":
    sys.exit(main())
