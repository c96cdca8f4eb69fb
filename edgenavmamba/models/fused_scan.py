"""The fused CPU selective scan: a C++ kernel compiled on first use.

The chunked backend materialises ``(length, dim, state)`` tensors for every decay, drive and
state, which makes ``d_state > 1`` slow and memory-hungry to train on a CPU. The kernel in
``csrc/selective_scan_cpu.cpp`` keeps each sequence's state in cache and recomputes it in
segments for the backward pass. It is built with :func:`torch.utils.cpp_extension.load` (a C++
compiler and ninja are needed) into torch's extension cache, once per machine. Where it cannot
be built, :func:`load_kernel` returns None and callers fall back to the chunked scan.

It is a training and evaluation backend only: exports trace the chunked scan.
"""

from __future__ import annotations

import functools
import logging
import warnings
from pathlib import Path
from types import ModuleType

import torch
from torch import Tensor

SOURCE = Path(__file__).with_name("csrc") / "selective_scan_cpu.cpp"
EXTENSION_NAME = "edgenavmamba_selective_scan_cpu"
# -march=native: the extension cache is per machine; -ffast-math lets gcc vectorise exp.
COMPILE_FLAGS = ["-O3", "-march=native", "-ffast-math", "-fopenmp"]


@functools.cache
def load_kernel() -> ModuleType | None:
    """The compiled kernel, or None (with one warning) when it cannot be built here."""
    # torch's CUDA build warns that it found no CUDA runtime; this extension needs none.
    logging.getLogger("torch.utils.cpp_extension").setLevel(logging.ERROR)
    try:
        from torch.utils.cpp_extension import load

        return load(
            name=EXTENSION_NAME,
            sources=[str(SOURCE)],
            extra_cflags=COMPILE_FLAGS,
            extra_ldflags=["-fopenmp"],
            verbose=False,
        )
    except Exception as error:  # no compiler, no ninja, a failed build: all mean "not here"
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        warnings.warn(f"the fused CPU scan could not be built ({first_line}); using the chunked scan", stacklevel=2)
        return None


def usable(*tensors: Tensor) -> bool:
    """Whether the fused kernel can run on these tensors now (eager, on the CPU, and built)."""
    if torch.jit.is_tracing() or torch.compiler.is_compiling() or torch.compiler.is_exporting():
        return False
    return all(t.device.type == "cpu" for t in tensors) and load_kernel() is not None


class _FusedScan(torch.autograd.Function):
    @staticmethod
    def forward(ctx, delta: Tensor, drive: Tensor, A: Tensor, B: Tensor, C: Tensor, order: Tensor) -> Tensor:
        y, checkpoints = load_kernel().forward(delta, drive, A, B, C, order)
        ctx.save_for_backward(delta, drive, A, B, C, order, checkpoints)
        return y

    @staticmethod
    def backward(ctx, grad_y: Tensor):
        delta, drive, A, B, C, order, checkpoints = ctx.saved_tensors
        grads = load_kernel().backward(grad_y.contiguous(), delta, drive, A, B, C, order, checkpoints)
        grad_delta, grad_drive, grad_A, grad_B, grad_C = grads
        # The kernel's gradients are per group; inputs that all groups share take their sum.
        if delta.shape[1] == 1:
            shared = (grad_delta, grad_drive, grad_B, grad_C)
            grad_delta, grad_drive, grad_B, grad_C = (g.sum(1, keepdim=True) for g in shared)
        grad_A = grad_A.sum(0)
        if A.shape[0] == 1:
            grad_A = grad_A.sum(0, keepdim=True)
        return grad_delta, grad_drive, grad_A, grad_B, grad_C, None


def fused_scan(delta: Tensor, drive: Tensor, A: Tensor, B: Tensor, C: Tensor, order: Tensor) -> Tensor:
    """``y_t = C_t . h_t`` with ``h_t = exp(delta_t A) h_{t-1} + drive_t B_t`` (no D term), each
    group of sequences reading its tokens in its own order.

    Args:
        delta, drive: ``(batch, 1 | groups, length, dim)`` in token order, ``drive = delta * u``;
            with 1, every group reads the same inputs.
        A: ``(1 | groups, dim, state)``.
        B, C: ``(batch, 1 | groups, length, state)``, like ``delta``.
        order: ``(groups, length)``: scan step ``t`` of group ``g`` reads token ``order[g, t]``.

    Returns:
        ``(batch, groups, length, dim)``: each group's output, in token order.
    """
    dtype = torch.promote_types(delta.dtype, torch.float32)
    inputs = [t.to(dtype).contiguous() for t in (delta, drive, A.transpose(1, 2), B, C)]
    return _FusedScan.apply(*inputs, order.to(device=delta.device, dtype=torch.int64).contiguous())
