"""The chunked selective scan against the sequential loop, at the student's first-stage shape.

Four directions over a 56x56 map (L = 3136 tokens), d_inner 32, batch 1, one thread, torch
eager; forward, and forward + backward. Also the scan alone in onnxruntime (one thread) and its
graph size, and the float32 chunked scan's error against the float64 loop.

    python benchmarks/scan.py              # writes benchmarks/results/scan.json
"""

from __future__ import annotations

import argparse
import contextlib
import io
import tempfile
from pathlib import Path

import torch
from tqdm import tqdm

from edgenavmamba.export import onnx_session
from edgenavmamba.measure import git_commit, latency_stats, write_results
from edgenavmamba.models.selective_scan import selective_scan_2d

RESULTS = Path(__file__).parent / "results"


def scan_inputs(d_inner: int, d_state: int, side: int, dtype: torch.dtype, seed: int = 0) -> tuple[torch.Tensor, ...]:
    """Random inputs with delta log-uniform over 30x the initial range [1e-3, 0.1]."""
    g = torch.Generator().manual_seed(seed)
    length = side * side
    u = torch.randn(1, d_inner, length, generator=g)
    delta = torch.exp(torch.empty(1, d_inner, length).uniform_(-6.9, 1.1, generator=g))
    A = -torch.arange(1, d_state + 1, dtype=torch.float32).repeat(1, d_inner, 1)
    B = torch.randn(1, d_state, length, generator=g)
    C = torch.randn(1, d_state, length, generator=g)
    D = torch.ones(1, d_inner)
    return tuple(t.to(dtype) for t in (u, delta, A, B, C, D))


class _Scan(torch.nn.Module):
    def __init__(self, A: torch.Tensor, D: torch.Tensor, side: int, chunk: int) -> None:
        super().__init__()
        self.register_buffer("A", A)
        self.register_buffer("D", D)
        self.side, self.chunk = side, chunk

    def forward(self, u: torch.Tensor, delta: torch.Tensor, B: torch.Tensor, C: torch.Tensor) -> torch.Tensor:
        return selective_scan_2d(u, delta, self.A, B, C, self.D, self.side, self.side, chunk_size=self.chunk)


def onnx_scan(inputs: tuple[torch.Tensor, ...], side: int, chunk: int, repeats: int) -> dict:
    import onnx

    u, delta, A, B, C, D = inputs
    module = _Scan(A, D, side, chunk)
    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        path = Path(tmp) / "scan.onnx"
        torch.onnx.export(module, (u, delta, B, C), path, dynamo=True, external_data=False, verbose=False)
        nodes = len(onnx.load(str(path)).graph.node)
        session = onnx_session(path, threads=1)
        feed = {i.name: t.numpy() for i, t in zip(session.get_inputs(), (u, delta, B, C), strict=True)}
        stats = latency_stats(lambda: session.run(None, feed), repeats=repeats)
    return {"onnx_nodes": nodes, "onnx_ms": stats}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--d-states", type=int, nargs="+", default=[1, 4, 16])
    parser.add_argument("--side", type=int, default=56, help="feature-map side (56 = stage 1 at 224)")
    parser.add_argument("--d-inner", type=int, default=32)
    parser.add_argument("--chunk", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--loop-repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=RESULTS / "scan.json")
    args = parser.parse_args()
    commit = git_commit()  # the code measured, whatever lands while it runs
    torch.set_num_threads(1)
    rows = []
    for d_state in tqdm(args.d_states, desc="d_state"):
        inputs = scan_inputs(args.d_inner, d_state, args.side, torch.float32)

        def run(backend: str, grad: bool = False, tensors: tuple[torch.Tensor, ...] = inputs) -> torch.Tensor:
            u, delta, A, B, C, D = (t.detach().requires_grad_(grad) for t in tensors)
            y = selective_scan_2d(u, delta, A, B, C, D, args.side, args.side, backend=backend, chunk_size=args.chunk)
            if grad:
                y.square().sum().backward()
            return y

        with torch.no_grad():
            fast = latency_stats(lambda: run("chunked"), repeats=args.repeats)
            loop = latency_stats(lambda: run("loop"), repeats=args.loop_repeats, warmup=1)
            reference = run("loop", tensors=scan_inputs(args.d_inner, d_state, args.side, torch.float64))
            rel_err = float((run("chunked").double() - reference).abs().max() / reference.abs().max())
        fast_bwd = latency_stats(lambda: run("chunked", grad=True), repeats=max(3, args.repeats // 4), warmup=1)
        loop_bwd = latency_stats(lambda: run("loop", grad=True), repeats=args.loop_repeats, warmup=1)
        rows.append(
            {
                "d_state": d_state,
                "shape": {"directions": 4, "d_inner": args.d_inner, "length": args.side**2, "batch": 1},
                "chunk_size": args.chunk,
                "chunked_forward_ms": fast,
                "loop_forward_ms": loop,
                "forward_speedup": loop["p50_ms"] / fast["p50_ms"],
                "chunked_forward_backward_ms": fast_bwd,
                "loop_forward_backward_ms": loop_bwd,
                "forward_backward_speedup": loop_bwd["p50_ms"] / fast_bwd["p50_ms"],
                "fp32_max_rel_err_vs_fp64_loop": rel_err,
                **onnx_scan(inputs, args.side, args.chunk, args.repeats),
            }
        )
        tqdm.write(f"d_state {d_state}: forward {rows[-1]['forward_speedup']:.1f}x faster than the loop")
    write_results(args.out, {"benchmark": "scan", "threads": 1, "rows": rows}, commit=commit)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
