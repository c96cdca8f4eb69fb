"""Selective scan (S6), one API with swappable backends.

The recurrence, per channel ``d`` and state ``n`` along the sequence ``t``::

    h_t = exp(delta_t * A) * h_{t-1} + delta_t * B_t * u_t
    y_t = sum_n C_t[n] * h_t[n] + D * u_t

Two entry points share the backends:

* :func:`selective_scan` scans sequences, ``(batch, groups, dim, length)``.
* :func:`selective_scan_2d` scans a feature map in the four directions of LiteSS2D (rows, rows
  reversed, columns, columns reversed) and sums the results back onto the tokens. It takes
  inputs in token order and reorders them itself, so the chunked backend can fold the
  reordering into one gather per input.

Backends:

* ``"loop"`` - one Python step per token. The correctness oracle; slow, and it unrolls into
  tens of thousands of ONNX nodes. Use it in tests only.
* ``"chunked"`` - exact and vectorized. The sequence is cut into chunks of ``chunk_size``
  tokens. A short unrolled recurrence gives each chunk's local states from a zero start; a
  doubling (Hillis-Steele) scan carries the chunk-end states across chunks; each local state is
  then corrected by the carried state times the decay since its chunk began. Every factor is a
  decay in (0, 1] and every exponent is <= 0, so nothing overflows in float32 whatever delta is
  (cumsum-of-log formulations overflow once a chunk's cumulative decay passes ~88). The graph
  grows with ``log2(length / chunk_size)`` only, so it exports to a static ONNX graph.
* ``"fused"`` - a C++ CPU kernel (:mod:`.fused_scan`) that never materialises the
  ``(length, dim, state)`` tensors: the way to train ``d_state > 1`` on a CPU. It runs eagerly
  on CPU tensors; on a GPU, while tracing or exporting, or where it cannot be built, the chunked
  scan runs instead.
"""

from __future__ import annotations

import functools
from typing import Literal

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from edgenavmamba.models import fused_scan

ScanBackend = Literal["loop", "chunked", "fused"]
SCAN_BACKENDS: tuple[str, ...] = ("loop", "chunked", "fused")
NUM_DIRECTIONS = 4


def softplus(x: Tensor) -> Tensor:
    """``log(1 + exp(x))`` from elementwise ops: onnxruntime's Softplus kernel is several times slower."""
    return torch.relu(x) + torch.log1p(torch.exp(-torch.abs(x)))


def elu_plus_one(x: Tensor) -> Tensor:
    """``ELU(x) + 1``: ``exp(x)`` below 0, ``x + 1`` above. Positive and smooth like softplus, with
    the same exponential tail, but log-free: onnxruntime's Log is scalar code, about 6x its Exp."""
    return torch.relu(x) + torch.exp(torch.clamp(x, max=0.0))


def _check_backend(backend: str) -> None:
    if backend not in SCAN_BACKENDS:
        raise ValueError(f"unknown scan backend {backend!r}; choose one of {SCAN_BACKENDS}")


# --------------------------------------------------------------------------------------------
# Sequences
# --------------------------------------------------------------------------------------------
def selective_scan(
    u: Tensor,
    delta: Tensor,
    A: Tensor,
    B: Tensor,
    C: Tensor,
    D: Tensor | None = None,
    *,
    backend: ScanBackend = "chunked",
    chunk_size: int = 8,
) -> Tensor:
    """Scan ``groups`` independent sequences.

    Args:
        u: inputs, ``(batch, groups, dim, length)``.
        delta: positive step sizes (softplus already applied), same shape as ``u``.
        A: negative state matrix, ``(groups, dim, state)``; ``groups`` may be 1 (shared).
        B: input matrix per token, ``(batch, groups, state, length)``.
        C: output matrix per token, ``(batch, groups, state, length)``.
        D: skip connection, ``(groups, dim)`` or None.
        backend: ``"loop"`` (reference), ``"chunked"`` (fast, exportable) or ``"fused"`` (CPU kernel).
        chunk_size: tokens per chunk for the chunked backend.

    Returns:
        ``y`` with the shape of ``u``.
    """
    _check_backend(backend)
    if backend == "loop":
        y = _scan_loop(u, delta, A, B, C)
    elif backend == "fused" and fused_scan.usable(u, delta, A, B, C):
        groups, length = u.shape[1], u.shape[-1]
        order = torch.arange(length).expand(groups, length)
        y = fused_scan.fused_scan(*(t.transpose(-1, -2) for t in (delta, delta * u)), A, B.mT, C.mT, order).mT
    else:
        length = u.shape[-1]
        pad = (-length) % chunk_size
        # Padding goes after the last token, so (causally) it never reaches a real output.
        delta, du, B, C = (F.pad(t, (0, pad)) for t in (delta, delta * u, B, C))

        def to_chunks(t: Tensor) -> Tensor:  # (b, g, x, L) -> (chunk, g, num_chunks, b, x)
            return t.unflatten(3, (-1, chunk_size)).permute(4, 1, 3, 0, 2)

        delta, du, B, C = (to_chunks(t) for t in (delta, du, B, C))
        A_ = A.unsqueeze(1).unsqueeze(1)  # (g, 1, 1, dim, state)
        decay = torch.exp(delta.unsqueeze(-1) * A_)
        drive = du.unsqueeze(-1) * B.unsqueeze(-2)
        y = _chunked_core(decay, drive, C)
        y = y.permute(3, 1, 4, 2, 0).flatten(3)[..., :length]
    if D is not None:
        y = y + D.unsqueeze(-1) * u
    return y


def _scan_loop(u: Tensor, delta: Tensor, A: Tensor, B: Tensor, C: Tensor) -> Tensor:
    batch, groups, dim, length = u.shape
    h = u.new_zeros(batch, groups, dim, A.shape[-1])
    ys = []
    for t in range(length):
        dt = delta[..., t].unsqueeze(-1)
        h = torch.exp(dt * A) * h + (dt * u[..., t].unsqueeze(-1)) * B[..., t].unsqueeze(-2)
        ys.append((h * C[..., t].unsqueeze(-2)).sum(-1))
    return torch.stack(ys, dim=-1)


def _chunked_core(decay: Tensor, drive: Tensor, C: Tensor | None) -> Tensor:
    """The chunked scan in chunk-major layout (step k of every chunk is one contiguous slab).

    Args:
        decay: ``exp(delta * A)``, ``(chunk, groups, num_chunks, batch, dim, state)``.
        drive: ``delta * B * u``, same shape.
        C: ``(chunk, groups, num_chunks, batch, state)``, or None for the states themselves.

    Returns:
        ``y`` without the D term, ``(chunk, groups, num_chunks, batch, dim)``; with ``C=None``, the
        states ``h``, shaped like ``drive``.

    When gradients are needed (training) a hand-written backward runs instead of autograd's: it is
    one more scan, backwards in time, where autograd would replay every unrolled step.
    """
    if torch.is_grad_enabled() and not torch.compiler.is_compiling() and not torch.compiler.is_exporting():
        return _ChunkedScan.apply(decay, drive, C)
    states = _chunked_states(decay, drive)
    return states if C is None else _read_out(states, C)


def _read_out(states: Tensor, C: Tensor) -> Tensor:
    """``y = sum_n C[n] * h[n]``."""
    if states.shape[-1] == 1:
        return states.squeeze(-1) * C
    return (states * C.unsqueeze(-2)).sum(-1)


def _chunked_states(decay: Tensor, drive: Tensor, inplace: bool = False) -> Tensor:
    """Every state ``h_t = decay_t * h_{t-1} + drive_t`` (from ``h = 0``), in the chunk layout.

    ``inplace`` writes into preallocated buffers (eager, no autograd); big temporaries dominate
    the CPU time otherwise. The functional form is for autograd and export.
    """
    decays, drives = decay.split(1, dim=0), drive.split(1, dim=0)

    # 1. Each chunk's end state from a zero start, and its total decay.
    end, chunk_decay = drives[0], decays[0]
    if inplace:
        end, chunk_decay = end.clone(), chunk_decay.clone()
    for a, b in zip(decays[1:], drives[1:], strict=True):
        if inplace:
            end.mul_(a).add_(b)
            chunk_decay.mul_(a)
        else:
            end = a * end + b
            chunk_decay = chunk_decay * a
    # 2. The true state entering each chunk.
    h = _shift_chunks(_carry_across_chunks(end, chunk_decay), 1, 0.0)
    # 3. Re-run each chunk from it.
    if inplace:
        states = torch.empty_like(drive)
        for k, (a, b) in enumerate(zip(decays, drives, strict=True)):
            h = torch.addcmul(b, a, h, out=states[k : k + 1])
        return states
    states = []
    for a, b in zip(decays, drives, strict=True):
        h = a * h + b
        states.append(h)
    return torch.cat(states, dim=0)


def _previous_position(x: Tensor) -> Tensor:
    """``x`` shifted one sequence position on: position ``j * chunk + k`` holds ``x`` at the position
    before it (zero at the first)."""
    last_of_previous_chunk = _shift_chunks(x[-1:], 1, 0.0)
    return torch.cat([last_of_previous_chunk, x[:-1]], dim=0)


def _reverse_time(x: Tensor) -> Tensor:
    return x.flip(0, 2)


class _ChunkedScan(torch.autograd.Function):
    """The chunked scan with its adjoint: ``g_t = dL/dh_t = C_t dy_t + decay_{t+1} g_{t+1}``, then
    ``dL/ddrive_t = g_t``, ``dL/ddecay_t = g_t h_{t-1}`` and ``dL/dC_t = sum_d dy_t h_t``. With
    ``C=None`` the output is the states, and ``dL/dh_t`` through the output is the incoming gradient."""

    @staticmethod
    def forward(ctx, decay: Tensor, drive: Tensor, C: Tensor | None) -> Tensor:
        states = _chunked_states(decay, drive, inplace=True)
        ctx.save_for_backward(decay, C, states)
        return states if C is None else _read_out(states, C)

    @staticmethod
    def backward(ctx, grad_out: Tensor) -> tuple[Tensor, Tensor, Tensor | None]:
        decay, C, states = ctx.saved_tensors
        if C is None:
            direct, grad_C = grad_out, None
        else:
            grad_y = grad_out.unsqueeze(-1)  # (..., dim, 1)
            direct = grad_y * C.unsqueeze(-2)  # dL/dh_t through y_t alone
            grad_C = (grad_y * states).sum(-2)
        # Backwards in time the recurrence is a forward scan whose decay at t is decay_{t+1}.
        next_decay = _previous_position(_reverse_time(decay))
        grad_states = _reverse_time(_chunked_states(next_decay, _reverse_time(direct), inplace=True))
        grad_decay = grad_states * _previous_position(states)
        return grad_decay, grad_states, grad_C


def _shift_chunks(x: Tensor, shift: int, fill: float) -> Tensor:
    """Shift along the chunk axis (2) of ``(1, groups, num_chunks, batch, dim, state)``."""
    return F.pad(x[:, :, :-shift], (0, 0, 0, 0, 0, 0, shift, 0), value=fill)


def _carry_across_chunks(end: Tensor, decay: Tensor) -> Tensor:
    """Inclusive scan of ``h_j = decay_j * h_{j-1} + end_j`` along the chunk axis, by doubling."""
    count = end.shape[2]
    shift = 1
    while shift < count:
        end = end + decay * _shift_chunks(end, shift, 0.0)
        if 2 * shift < count:
            decay = decay * _shift_chunks(decay, shift, 1.0)
        shift *= 2
    return end


# --------------------------------------------------------------------------------------------
# Four-direction 2-D scan (LiteSS2D)
# --------------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=64)
def direction_order(height: int, width: int, stride: int = 1) -> np.ndarray:
    """Token ids in scan order for each direction, ``(4, height * width // stride**2)``; cached
    per map size (every forward asks), so the array is read-only.

    0: row-major, 1: row-major reversed, 2: column-major, 3: column-major reversed.

    With ``stride`` 2 the scan is strided (EfficientVMamba's ES2D): the map is cut into four
    interleaved sub-grids (every other row and column, from offsets (0, 0), (0, 1), (1, 0), (1, 1))
    and sub-grid ``g`` is scanned in direction ``g`` only, so every token is scanned once, not four
    times.
    """
    if stride == 1:
        ids = np.arange(height * width)
        columns = ids.reshape(height, width).T.reshape(-1)
        order = np.stack([ids, ids[::-1], columns, columns[::-1]])
    elif stride == 2:
        if height % 2 or width % 2:
            raise ValueError(f"a strided scan needs an even map, got {height} x {width}")
        grid = np.arange(height * width).reshape(height, width)
        sub_orders = direction_order(height // 2, width // 2)
        order = np.stack([grid[g // 2 :: 2, g % 2 :: 2].reshape(-1)[sub] for g, sub in enumerate(sub_orders)])
    else:
        raise ValueError(f"scan stride must be 1 or 2, got {stride}")
    order.setflags(write=False)
    return order


def scans_per_token(stride: int) -> int:
    """How many of the four direction scans visit each token."""
    return NUM_DIRECTIONS // stride**2


@functools.lru_cache(maxsize=64)
def _chunk_indices(height: int, width: int, chunk: int, stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Gather indices between token order and the chunk layout ``(chunk, 4, num_chunks)``.

    ``expand[k, g, j]`` is the token at position ``j * chunk + k`` of direction ``g`` (positions
    past the end point at an extra token, id ``L``); ``merge[v, t]`` is where the ``v``-th visit
    of token ``t`` lands in the flattened chunk layout (four visits per token, or one when the
    scan is strided). Built in numpy, so that tracing for export sees constants.
    """
    length = height * width
    order = direction_order(height, width, stride)
    steps = order.shape[1]
    num_chunks = -(-steps // chunk)
    padded = np.pad(order, ((0, 0), (0, num_chunks * chunk - steps)), constant_values=length)
    expand = padded.reshape(NUM_DIRECTIONS, num_chunks, chunk).transpose(2, 0, 1)
    j, k = np.arange(steps) // chunk, np.arange(steps) % chunk
    flat_position = k * (NUM_DIRECTIONS * num_chunks) + np.arange(NUM_DIRECTIONS)[:, None] * num_chunks + j
    visits = scans_per_token(stride)
    merge = np.empty((visits, length), dtype=np.int64)
    # Directions visit disjoint tokens when strided; otherwise direction g is the g-th visit.
    visit = np.arange(NUM_DIRECTIONS)[:, None].repeat(steps, 1) % visits
    merge[visit, order] = flat_position
    return np.ascontiguousarray(expand), merge


def selective_scan_2d(
    u: Tensor,
    delta: Tensor,
    A: Tensor,
    B: Tensor,
    C: Tensor,
    D: Tensor,
    height: int,
    width: int,
    *,
    backend: ScanBackend = "chunked",
    chunk_size: int = 8,
    stride: int = 1,
    channels_last: bool = False,
) -> Tensor:
    """Scan a feature map in four directions and merge (sum) the results back onto the tokens.

    Args:
        u: tokens in row-major order, ``(batch, dim, L)`` with ``L = height * width``.
        delta: ``(batch, dim, L)`` when one core serves all directions, or ``(batch, 4, dim, L)``
            with one core per direction (all in token order).
        A: ``(1 | 4, dim, state)``.
        B, C: ``(batch, state, L)`` or ``(batch, 4, state, L)``, like ``delta``.
        D: ``(1 | 4, dim)``.
        stride: 1 scans every token in all four directions; 2 scans each of four interleaved
            sub-grids in one direction (see :func:`direction_order`), a quarter of the work.
        channels_last: return ``(batch, L, dim)``, the layout the chunked scan ends in and the
            next LayerNorm wants, instead of ``(batch, dim, L)``.

    Returns:
        ``(batch, dim, L)`` (or ``(batch, L, dim)``): the sum over the directions that visit a token of
        their outputs there.
    """
    _check_backend(backend)
    per_direction = delta.ndim == 4
    order_np = direction_order(height, width, stride)
    skip_scale = _skip_scale(D, order_np, stride)  # (dim, 1 | L)
    if backend == "loop":
        order = torch.from_numpy(order_np.copy()).to(u.device)

        def expand(t: Tensor) -> Tensor:  # -> (b, 4, x, steps) in scan order
            return torch.stack([(t if t.ndim == 3 else t[:, g])[..., order[g]] for g in range(NUM_DIRECTIONS)], dim=1)

        y = _scan_loop(expand(u), expand(delta), A, expand(B), expand(C))
        merged = torch.zeros_like(u)
        for g in range(NUM_DIRECTIONS):
            merged[..., order[g]] += y[:, g]
        merged = merged + skip_scale * u
        return merged.transpose(1, 2) if channels_last else merged
    if backend == "fused" and fused_scan.usable(u, delta, A, B, C):
        y = _fused_scan_2d(u, delta, A, B, C, order_np) + (skip_scale * u).transpose(1, 2)
        return y if channels_last else y.transpose(1, 2)

    expand_np, merge_np = _chunk_indices(height, width, chunk_size, stride)
    length = height * width
    padded = order_np.shape[1] % chunk_size != 0
    layout = expand_np.shape
    if per_direction:  # direction g reads its own inputs: offset its ids into the flattened (4, L) axis
        expand_np = expand_np + np.arange(NUM_DIRECTIONS).reshape(1, -1, 1) * (length + padded)
    # int32 halves these constants in an exported file (Gather takes int32 or int64 indices). The
    # gathers beat an index-free layout of flips and transposes by 10-14% in onnxruntime
    # (benchmarks/results/scan_layout_bench.json).
    expand_index = torch.from_numpy(expand_np.reshape(-1).astype(np.int32)).to(u.device)
    merge_index = torch.from_numpy(merge_np.reshape(-1).astype(np.int32)).to(u.device)

    # Decays and drives are computed channels first, where onnxruntime broadcasts A (per channel)
    # and B (per token) over long rows, then moved token-major so that every gather moves whole
    # rows. With one core they do not depend on the direction: computed once per token, reordered.
    if per_direction:  # (b, 4, x, L) -> (b, 4, d, N, L) -> (4, L, b, d, N)
        decay = torch.exp(delta.unsqueeze(3) * A.unsqueeze(0).unsqueeze(-1)).permute(1, 4, 0, 2, 3)
        drive = ((delta * u.unsqueeze(1)).unsqueeze(3) * B.unsqueeze(2)).permute(1, 4, 0, 2, 3)
    else:  # (b, x, L) -> (b, d, N, L) -> (L, b, d, N)
        decay = torch.exp(delta.unsqueeze(2) * A[0].unsqueeze(-1)).permute(3, 0, 1, 2)
        drive = ((delta * u).unsqueeze(2) * B.unsqueeze(1)).permute(3, 0, 1, 2)
    token_axis = 1 if per_direction else 0

    def gather(t: Tensor) -> Tensor:  # token-major -> (chunk, 4, num_chunks, b, ...)
        if padded:  # one extra token for the positions past the end of each sequence
            t = F.pad(t, (0, 0) * (t.ndim - 1 - token_axis) + (0, 1))
        return t.flatten(0, token_axis).index_select(0, expand_index).unflatten(0, layout)

    def merge(t: Tensor) -> Tensor:  # (chunk, 4, num_chunks, b, ...) -> token order, (L, b, ...)
        t = t.flatten(0, 2).index_select(0, merge_index)
        return t.unflatten(0, (-1, length)).sum(0) if scans_per_token(stride) > 1 else t

    if per_direction:  # each direction reads out with its own C, before the merge
        y = merge(_chunked_core(gather(decay), gather(drive), gather(C.permute(1, 3, 0, 2)))).permute(1, 2, 0)
    else:  # one C per token: read out once, after the merge, channels first
        states = merge(_chunked_core(gather(decay), gather(drive), None)).permute(1, 2, 3, 0)  # (b, d, N, L)
        y = states.squeeze(2) * C if states.shape[2] == 1 else (states * C.unsqueeze(1)).sum(2)
    y = y + skip_scale * u  # (b, d, L)
    return y.transpose(1, 2) if channels_last else y


def _skip_scale(D: Tensor, order: np.ndarray, stride: int) -> Tensor:
    """The skip term's factor on ``u``, ``(dim, 1)`` or per token ``(dim, L)``: the sum of ``D``
    over the scans that visit a token (every visit sees the same ``u``)."""
    if D.shape[0] == 1 or stride == 1:
        return (D.sum(0) * (scans_per_token(stride) // D.shape[0])).unsqueeze(-1)
    # One core per direction and one direction per token: each token takes its own core's D.
    group = np.empty(order.size, dtype=np.int64)
    for g, tokens in enumerate(order):
        group[tokens] = g
    return D.T[:, torch.from_numpy(group).to(D.device)]


def _fused_scan_2d(u: Tensor, delta: Tensor, A: Tensor, B: Tensor, C: Tensor, order: np.ndarray) -> Tensor:
    """The four directions through the fused kernel, which reads each direction's tokens in its
    own order from the token-order inputs (no reordered copies); the directions are summed.
    Returns ``(batch, L, dim)``."""

    def token_major(t: Tensor) -> Tensor:  # (b, x, L) or (b, 4, x, L) -> (b, 1 | 4, L, x)
        return (t.unsqueeze(1) if t.ndim == 3 else t).transpose(-1, -2)

    drive = delta * (u if delta.ndim == 3 else u.unsqueeze(1))
    y = fused_scan.fused_scan(
        token_major(delta), token_major(drive), A, token_major(B), token_major(C), torch.from_numpy(order.copy())
    )
    return y.sum(1)
