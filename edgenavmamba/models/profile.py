"""Model figures: parameters, fp32 size and multiply-accumulates in two conventions.

* ``macs_no_scan`` counts convolutions and matrix products only (torch's FlopCounterMode, MACs =
  FLOPs / 2), the convention of thop / fvcore and so of the paper's "G".
* ``macs_with_scan`` adds the selective scan counted as VMamba does: ``9 * L * D * N`` per
  direction, plus ``L * D`` for the skip term.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from edgenavmamba.models.edgenavmamba import LiteSS2D
from edgenavmamba.models.selective_scan import NUM_DIRECTIONS

BYTES_PER_MB = 2**20


@dataclass(frozen=True)
class ModelProfile:
    """Figures for one model at one input size."""

    name: str
    params: int
    size_mb: float
    macs_no_scan: int
    macs_with_scan: int
    input_size: tuple[int, int]

    def to_dict(self) -> dict:
        return asdict(self)


def count_params(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def fp32_size_mb(model: nn.Module) -> float:
    """Parameters and persistent buffers at 4 bytes each, in MB of 2^20 bytes."""
    numel = sum(t.numel() for t in model.state_dict().values() if t.is_floating_point())
    return numel * 4 / BYTES_PER_MB


def scan_macs(d_inner: int, d_state: int, length: int, stride: int = 1) -> int:
    """VMamba's count for one LiteSS2D call: four directions of ``9 L D N + L D``, where a strided
    scan's directions each cover ``L / stride**2`` tokens."""
    steps = length // stride**2
    return NUM_DIRECTIONS * (9 * steps * d_inner * d_state + steps * d_inner)


def profile_model(model: nn.Module, name: str, input_size: tuple[int, int] = (224, 224)) -> ModelProfile:
    """Measure ``model`` with one forward pass of a single image."""
    calls: list[int] = []

    def record(module: nn.Module, args: tuple, _output: object) -> None:
        assert isinstance(module, LiteSS2D)
        height, width = args[0].shape[-2:]
        calls.append(scan_macs(module.d_inner, module.d_state, height * width, module.scan_stride))

    scans = [m for m in model.modules() if isinstance(m, LiteSS2D)]
    hooks = [m.register_forward_hook(record) for m in scans]
    # The scan's MACs are counted above, whatever runs it: the chunked scan (plain torch ops) spares
    # a profile the fused kernel's compile on first use (~50 s; `edgenav info` trains nothing).
    backends = [m.scan_backend for m in scans]
    for m in scans:
        m.scan_backend = "chunked"
    counter = FlopCounterMode(display=False)
    was_training = model.training
    model.eval()
    try:
        with counter, torch.no_grad():
            model(torch.zeros(1, 3, *input_size))
    finally:
        model.train(was_training)
        for m, backend in zip(scans, backends, strict=True):
            m.scan_backend = backend
        for hook in hooks:
            hook.remove()
    macs = counter.get_total_flops() // 2
    return ModelProfile(
        name=name,
        params=count_params(model),
        size_mb=round(fp32_size_mb(model), 3),
        macs_no_scan=int(macs),
        macs_with_scan=int(macs + sum(calls)),
        input_size=tuple(input_size),
    )
