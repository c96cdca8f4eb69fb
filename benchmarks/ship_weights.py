"""Ship trained detectors as package data, and check each shipped ONNX file against its checkpoint.

    python benchmarks/ship_weights.py --data data/shapes --test \
        --edge-student runs/edge_student/checkpoints/best.ckpt \
        --out benchmarks/results/shipped_edge_weights.json
    python benchmarks/ship_weights.py --data data/shapes \
        --student runs/student/checkpoints/best.ckpt --teacher runs/teacher/checkpoints/best.ckpt

Each checkpoint is rebuilt as the registered variant it ships as (its weights must load strictly
into it, whatever variant and ``model_kwargs`` it was trained as), so every shipped file loads into
the variant its card names. Exports each detector given to its shipped files (the edge student:
ONNX and a weights-only checkpoint; the paper's student and the teacher: the checkpoint), each
with its model card, evaluates the ONNX file and the checkpoint on the val split (``--test``: each
checkpoint on the test split too, recorded on its card), and moves the files into
``edgenavmamba/weights/`` only when the two mAPs agree within 0.005 (else exit 1, nothing
shipped). The figures go to ``benchmarks/results/shipped_weights.json`` (or ``--out``).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path

import torch

from edgenavmamba.errors import EdgeNavError
from edgenavmamba.evaluate import evaluate
from edgenavmamba.measure import git_commit, write_results
from edgenavmamba.training.callbacks import export_model
from edgenavmamba.training.module import CheckpointError, DetectorModule, detector_hparams, load_detector_checkpoint
from edgenavmamba.weights import EDGE_STUDENT, WEIGHTS_DIR

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results"
TOLERANCE = 0.005
#: The shipped name of each detector this script takes and the files it ships; an ONNX file is
#: checked against its checkpoint. The other variants are rebuilt with edgenav fit / export.
SHIPPED_AS = {"edge_student": (EDGE_STUDENT, ("onnx", "ckpt")),
              "student": ("edgenavmamba_student", ("ckpt",)),
              "teacher": ("edgenavmamba_teacher", ("ckpt",)),
              "teacher_stride4": ("edgenavmamba_teacher_stride4", ("ckpt",)),
              "teacher_dfl": ("edgenavmamba_teacher_dfl", ("ckpt",))}  # fmt: skip
#: Checkpoints stored in float16 (half the bytes; loading casts back to float32). The teachers are
#: the zoo's largest files and are only fine-tuned or distilled from, never deployed; a stored copy
#: is evaluated and must agree with the float32 checkpoint it came from.
STORED_AS = {"teacher": torch.float16, "teacher_stride4": torch.float16, "teacher_dfl": torch.float16}


def run_config(checkpoint: Path) -> str | None:
    """The LightningCLI config saved beside the run that wrote ``checkpoint`` (runs/NAME/version_*/);
    for an already shipped checkpoint, the one its card names."""
    configs = sorted(checkpoint.parent.parent.glob("version_*/config.yaml"))
    if configs:
        return str(configs[-1])
    card = checkpoint.with_name(checkpoint.name + ".json")
    return json.loads(card.read_text()).get("training_config") if card.is_file() else None


def as_variant(checkpoint: Path, name: str) -> DetectorModule:
    """The checkpoint's detector as the registered variant ``name`` with no ``model_kwargs``."""
    trained = load_detector_checkpoint(checkpoint)
    module = DetectorModule(**{**detector_hparams(dict(trained.hparams)), "model": name, "model_kwargs": {}})
    try:
        module.model.load_state_dict(trained.model.state_dict())
    except RuntimeError as error:
        was = f"{trained.hparams.get('model')} with {trained.hparams.get('model_kwargs') or {}}"
        raise CheckpointError(
            f"{checkpoint}: its weights ({was}) do not fit {name}; pass the checkpoint of that architecture"
        ) from error
    return module.eval()


def _shipped_path(result: dict, file_name: str) -> dict:
    """``result`` naming the shipped file, not its staging copy or the checkpoint it was made from."""
    return {**result, "weights": str(Path("edgenavmamba/weights") / file_name)}


def ship(args: argparse.Namespace) -> int:
    given = {key: getattr(args, key) for key in SHIPPED_AS if getattr(args, key) is not None}
    commit = git_commit()  # before anything lands beside the shipped files
    # Everything is written beside the shipped files first and moved in only once it checks out.
    staging = Path(tempfile.mkdtemp(prefix=".staging.", dir=WEIGHTS_DIR))
    checks: dict[str, dict] = {}
    tests: dict[str, dict] = {}
    try:
        files = []
        for key, checkpoint in given.items():
            name, formats = SHIPPED_AS[key]
            metrics = evaluate(checkpoint, args.data, args.image_size)
            card_metrics = {"val/map50": metrics["map50"], "val/map50_95": metrics["map50_95"]}
            if args.test:  # held out: reported on the card, never used to choose
                test = evaluate(checkpoint, args.data, args.image_size, split="test")
                card_metrics.update({"test/map50": test["map50"], "test/map50_95": test["map50_95"]})
                card_metrics["test/recall_by_side"] = test["recall_by_side"]
                metrics["test"] = test
            dtype, config = STORED_AS.get(key, torch.float32), run_config(checkpoint)
            module = as_variant(checkpoint, name)
            for fmt in formats:
                path = staging / f"{name}.{fmt}"
                export_model(module, path, fmt, args.image_size, card_metrics, config, dtype, commit)
                files += [(path, checkpoint), (path.with_name(path.name + ".json"), checkpoint)]
            if "onnx" not in formats:
                checks[key] = {"ckpt": metrics}
                if dtype != torch.float32:  # the stored copy against the float32 checkpoint it came from
                    stored = evaluate(staging / f"{name}.ckpt", args.data, args.image_size)
                    delta = {k: abs(stored[k] - metrics[k]) for k in ("map50", "map50_95")}
                    checks[key].update(stored=stored, stored_dtype=str(dtype).removeprefix("torch."),
                                       abs_difference=delta,
                                       within_tolerance=all(d <= TOLERANCE for d in delta.values()))  # fmt: skip
                continue
            if "test" in metrics:
                tests[key] = metrics["test"]
            onnx_metrics = evaluate(staging / f"{name}.onnx", args.data)
            ckpt_metrics = evaluate(staging / f"{name}.ckpt", args.data, args.image_size)
            delta = {k: abs(onnx_metrics[k] - ckpt_metrics[k]) for k in ("map50", "map50_95")}
            checks[key] = {"onnx": onnx_metrics, "ckpt": ckpt_metrics, "abs_difference": delta,
                           "within_tolerance": all(d <= TOLERANCE for d in delta.values())}  # fmt: skip
        within = all(check.get("within_tolerance", True) for check in checks.values())
        shipped = {}
        if within:
            for path, checkpoint in files:
                os.replace(path, WEIGHTS_DIR / path.name)
                shipped[path.name] = {"from": str(checkpoint), "bytes": (WEIGHTS_DIR / path.name).stat().st_size}
                print(f"wrote {WEIGHTS_DIR / path.name}")
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    payload = {"benchmark": "shipped_weights", "data": args.data, "shipped": shipped, "tolerance": TOLERANCE,
               "within_tolerance": within}  # fmt: skip
    for key, check in checks.items():
        name = SHIPPED_AS[key][0]
        # A float32 checkpoint ships as a weights-only copy of the same tensors: its figures are the file's.
        payload[f"{key}_ckpt"] = check["ckpt"] if "stored" in check else _shipped_path(check["ckpt"], f"{name}.ckpt")
        if "stored" in check:  # the shipped float16 file, against its float32 source above
            payload[f"{key}_stored"] = _shipped_path(check["stored"], f"{name}.ckpt")
            payload[f"{key}_stored_dtype"] = check["stored_dtype"]
            payload[f"{key}_abs_difference"] = check["abs_difference"]
        if key in tests:
            payload[f"{key}_test"] = _shipped_path(tests[key], f"{name}.ckpt")
        if "onnx" in check:
            payload[f"{key}_onnx"] = _shipped_path(check["onnx"], f"{name}.onnx")
            payload[f"{key}_abs_difference"] = check["abs_difference"]
            print(f"{SHIPPED_AS[key][0]}: ONNX vs checkpoint, |d mAP@0.5| {check['abs_difference']['map50']:.4f}, "
                  f"|d mAP@0.5:0.95| {check['abs_difference']['map50_95']:.4f}")  # fmt: skip
    if "student_abs_difference" in payload:  # the layout the README's table reads
        payload["abs_difference"] = payload.pop("student_abs_difference")
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}" + ("" if within else "; a shipped file is outside the tolerance, nothing shipped"))
    return 0 if within else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--edge-student", type=Path, help=f"checkpoint to ship as {EDGE_STUDENT} (the edge student)")
    parser.add_argument("--student", type=Path, help="checkpoint to ship as edgenavmamba_student (the paper's)")
    parser.add_argument("--teacher", type=Path, help="checkpoint to ship as edgenavmamba_teacher")
    parser.add_argument("--teacher-stride4", type=Path, help="checkpoint to ship as edgenavmamba_teacher_stride4")
    parser.add_argument("--teacher-dfl", type=Path, help="checkpoint to ship as edgenavmamba_teacher_dfl")
    parser.add_argument("--image-size", type=int, default=224)
    parser.add_argument("--test", action="store_true", help="also score each checkpoint on the data's test split")
    parser.add_argument("--out", type=Path, default=RESULTS / "shipped_weights.json")
    args = parser.parse_args()
    if not any(getattr(args, key) for key in SHIPPED_AS):
        parser.error("give at least one of " + ", ".join(f"--{key.replace('_', '-')}" for key in SHIPPED_AS))
    try:
        return ship(args)
    except EdgeNavError as error:
        print(f"ship_weights: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
