"""Forward latency of the detectors: torch eager and onnxruntime, batch 1, one thread.

Every model is exported first (parity-checked against torch), then all of them are timed
round-robin in one process, so that the machine's noise falls on every row alike: read the
table as ratios.

    python benchmarks/latency.py           # writes benchmarks/results/latency.json
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import torch
from tqdm import tqdm

from edgenavmamba.export import INPUT_NAME, export_onnx, onnx_session
from edgenavmamba.measure import git_commit, round_robin, write_results
from edgenavmamba.models import DEFAULT_D_STATE, create_detector

RESULTS = Path(__file__).parent / "results"
DEFAULT_MODELS = [
    *(("edgenavmamba_student", d) for d in (1, 4, 16)),
    *(("edgenavmamba_teacher", d) for d in (1, 4, 16)),
    ("edgenavmamba_student_nossm", DEFAULT_D_STATE),
    ("edgenavmamba_student_unshared", DEFAULT_D_STATE),
    ("edgenavmamba_student_strided", DEFAULT_D_STATE),
    ("edgenavmamba_student_edge", DEFAULT_D_STATE),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--img-size", type=int, default=224)
    parser.add_argument("--repeats", type=int, default=50)
    parser.add_argument("--torch-repeats", type=int, default=15)
    parser.add_argument("--out", type=Path, default=RESULTS / "latency.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    torch.set_num_threads(1)
    size = (args.img_size, args.img_size)
    image = torch.randn(1, 3, *size)
    feed = {INPUT_NAME: image.numpy()}
    rows, torch_runners, ort_runners = {}, {}, {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, d_state in tqdm(DEFAULT_MODELS, desc="exporting"):
            key = f"{name}@d_state={d_state}"
            model = create_detector(name, d_state=d_state).eval()
            exported = export_onnx(model, Path(tmp) / f"{key}.onnx", size)
            session = onnx_session(exported.path, threads=1)
            rows[key] = {
                "model": name,
                "d_state": d_state,
                "default": d_state == DEFAULT_D_STATE,
                "onnx_nodes": exported.num_nodes,
                "onnx_max_abs_diff": exported.max_abs_diff,
                "onnx_file_mb": exported.path.stat().st_size / 2**20,
            }
            ort_runners[key] = lambda s=session: s.run(None, feed)

            def eager(m: torch.nn.Module = model) -> None:
                with torch.no_grad():
                    m(image)

            torch_runners[key] = eager
        ort_stats = round_robin(ort_runners, args.repeats, progress=True)
        torch_stats = round_robin(torch_runners, args.torch_repeats, progress=True)
    for key, row in rows.items():
        row["onnxruntime"] = ort_stats[key]
        row["torch_eager"] = torch_stats[key]
    write_results(
        args.out,
        {"benchmark": "latency", "threads": 1, "batch": 1, "input_size": list(size), "rows": list(rows.values())},
        commit=commit,
    )
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
