"""Where int8 loses accuracy: the detector quantized whole, then with one module kept float at a time.

    python benchmarks/int8_sensitivity.py --data data/shapes \\
        --fp32 edgenavmamba/weights/edgenavmamba_student_dfl.onnx \\
        --keep-float patch_embed stages.0 stages.1 stages.2 stages.3 head head.predict \\
        --calibration minmax percentile --out benchmarks/results/int8_sensitivity.json

Every int8 copy quantizes every layer that fuses (``--int8-min-intensity 0``), as the shipped one
does, and is scored on ``--split`` (val: this chooses how to quantize, so it never reads test).
A module whose float copy wins back most of the drop is the one to keep float
(``edgenav export --int8 --int8-keep-float MODULE``).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from tqdm import tqdm

from edgenavmamba.edge.quantize import CALIBRATION_METHODS, quantize_int8
from edgenavmamba.evaluate import evaluate
from edgenavmamba.measure import git_commit, repo_relative, write_results

RESULTS = Path(__file__).resolve().parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True)
    parser.add_argument("--fp32", type=Path, required=True)
    parser.add_argument("--keep-float", nargs="*", default=[], metavar="MODULE", help="one row each")
    parser.add_argument("--calibration", nargs="+", default=["minmax"], choices=sorted(CALIBRATION_METHODS))
    parser.add_argument("--split", default="val")
    parser.add_argument("--out", type=Path, default=Path("runs") / "int8_sensitivity.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    fp32 = evaluate(args.fp32, args.data, split=args.split)
    variants = [(method, None) for method in args.calibration] + [("minmax", m) for m in args.keep_float]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for method, module in tqdm(variants, desc="int8 copies"):
            out = Path(tmp) / f"{method}_{module or 'none'}_int8.onnx"
            keep = (module,) if module else ()
            quantize_int8(args.fp32, out, args.data, min_intensity=0, keep_float=keep, calibration=method)
            result = evaluate(out, args.data, split=args.split)
            rows.append({"calibration": method, "kept_float": module, "map50": result["map50"],
                         "map50_95": result["map50_95"], "drop_map50": fp32["map50"] - result["map50"],
                         "drop_map50_95": fp32["map50_95"] - result["map50_95"]})  # fmt: skip
            tqdm.write(f"{method}, {module or 'all quantized'}: drop {rows[-1]['drop_map50_95']:.4f} mAP@0.5:0.95")
    payload = {"benchmark": "int8_sensitivity", "data": args.data, "split": args.split,
               "fp32": {"weights": repo_relative(str(args.fp32)), "map50": fp32["map50"],
                        "map50_95": fp32["map50_95"]}, "rows": rows}  # fmt: skip
    write_results(args.out, payload, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
