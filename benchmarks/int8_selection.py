"""Which layers to quantize: one fp32 detector and its int8 copies at several ``--int8-min-intensity``
thresholds, timed side by side (round-robin, one thread).

    python benchmarks/int8_selection.py --model edgenavmamba/weights/edgenavmamba_student_dense_head.onnx \\
        --calib-data data/shapes --min-intensity 0 32 64 128 256 512 --repeats 500

Writes benchmarks/results/int8_selection_bench.json: the ``edgenav bench`` rows, the model's runs of
int8-able layers (:func:`edgenavmamba.edge.quantize.int8_runs`), and per threshold the layers
quantized and the Relus folded into them. The default threshold,
``edgenavmamba.edge.quantize.MIN_INT8_INTENSITY``, comes from this run; on another CPU, run it there.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from pathlib import Path

from edgenavmamba.edge.bench import run_bench
from edgenavmamba.edge.quantize import MIN_QUANTIZED_REDUCTION, int8_runs, quantize_int8
from edgenavmamba.edge.session import card_path
from edgenavmamba.measure import git_commit, write_results

RESULTS = Path(__file__).resolve().parent / "results"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, required=True, help="fp32 ONNX detector (with its model card)")
    parser.add_argument("--calib-data", required=True, help="YOLO dataset folder; its images/train calibrate")
    parser.add_argument("--min-intensity", type=int, nargs="+", default=[0, 32, 64, 128, 256, 512])
    parser.add_argument("--repeats", type=int, default=300)
    parser.add_argument("--out", type=Path, default=RESULTS / "int8_selection_bench.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    with tempfile.TemporaryDirectory(prefix="int8-selection-") as tmp:
        selection, files = [], []
        for min_intensity in args.min_intensity:
            path = quantize_int8(
                args.model,
                Path(tmp) / f"min_intensity_{min_intensity}_int8.onnx",
                args.calib_data,
                min_intensity=min_intensity,
            )
            card = json.loads(card_path(path).read_text())["quantization"]
            selection.append(
                {
                    "min_intensity": min_intensity,
                    "file": path.name,
                    "nodes_quantized": card["nodes_quantized"],
                    "relus_folded": card["relus_folded"],
                    "max_abs_box_diff_vs_fp32": card["max_abs_box_diff_vs_fp32"],
                }
            )
            files.append(path)
            print(
                f"min_intensity {min_intensity}: {card['nodes_quantized']} layers, {card['relus_folded']} Relus folded"
            )
        result = run_bench(models=[args.model, *files], threads=[1], repeats=args.repeats, progress=True)
    fp32 = result["rows"][0]["latency_ms_p50"]
    for entry, row in zip(selection, result["rows"][1:], strict=True):
        entry["latency_ms_p50"] = row["latency_ms_p50"]
        entry["vs_fp32"] = row["latency_ms_p50"] / fp32
        print(
            f"min_intensity {entry['min_intensity']}: p50 {row['latency_ms_p50']:.2f} ms, {entry['vs_fp32']:.3f} x fp32"
        )
    runs = [{"layers": list(r.layers), "macs": r.macs, "boundary_values": r.boundary_values,
             "intensity": r.intensity} for r in int8_runs(args.model)]  # fmt: skip
    result.update(benchmark="int8_selection", model=str(args.model), min_reduction=MIN_QUANTIZED_REDUCTION,
                  runs=runs, selection=selection)  # fmt: skip
    write_results(args.out, result, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
