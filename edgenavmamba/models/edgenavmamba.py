"""EdgeNavMamba: a hierarchical Lite-Conv-SSM backbone with a dense box head.

Paper: "EdgeNavMamba: Mamba-Optimized Object Detection for Energy-Efficient Edge Devices", §IV-B.

Layout (timm style): small blocks, then the stage, then the model, then the builder and the
registered variants. Everything is NCHW; only the layers that mix channels per token
(LayerNorm, the out-projection) move channels last for a moment.

Shapes at 224x224 for the student: patch embedding 4x4 -> 56x56x32, then four stages at strides
4 / 8 / 16 / 32 with 32 / 64 / 128 / 256 channels, then a head that predicts boxes on the
stride-8 grid (28x28 cells), so several objects of one class can be found in one frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Literal

import torch
import torch.nn.functional as F
from timm.layers import LayerNorm2d
from timm.models import build_model_with_cfg, generate_default_cfgs, register_model
from torch import Tensor, nn

from edgenavmamba.errors import InputShapeError
from edgenavmamba.models.selective_scan import (
    NUM_DIRECTIONS,
    SCAN_BACKENDS,
    ScanBackend,
    elu_plus_one,
    selective_scan_2d,
    softplus,
)

__all__ = ["DEFAULT_D_STATE", "EdgeNavMamba", "LiteConvSSMBlock", "LiteSS2D", "S6Core"]

#: The default SSM state size. Chosen on measured latency; see docs/scan.md, "Choosing d_state".
DEFAULT_D_STATE = 1
#: Total stride of the backbone: input sides must be multiples of it.
MAX_STRIDE = 32

NormKind = Literal["layernorm", "batchnorm"]
ConvActivation = Literal["silu", "relu"]
HeadConv = Literal["separable", "dense"]
DeltaActivation = Literal["softplus", "elu_plus_one"]
#: Each activation with its inverse, for the delta bias init.
DELTA_ACTIVATIONS: dict[str, tuple[Callable[[Tensor], Tensor], Callable[[Tensor], Tensor]]] = {
    "softplus": (softplus, lambda dt: dt + torch.log(-torch.expm1(-dt))),
    "elu_plus_one": (elu_plus_one, lambda dt: torch.where(dt < 1, torch.log(dt), dt - 1)),
}


def map_norm(kind: NormKind, channels: int) -> nn.Module:
    """A norm over the channels of an NCHW map. BatchNorm folds into a scale and shift at inference;
    LayerNorm normalises each token, and onnxruntime needs two transposes around it."""
    if kind not in ("layernorm", "batchnorm"):
        raise ValueError(f"unknown norm {kind!r}; choose layernorm or batchnorm")
    return LayerNorm2d(channels) if kind == "layernorm" else nn.BatchNorm2d(channels)


def conv_activation(kind: ConvActivation) -> nn.Module:
    """The activation after the convolutions. SiLU as VMamba; ReLU folds into onnxruntime's int8
    convolutions, so a quantized conv's output needs no float pass before the next layer."""
    if kind not in ("silu", "relu"):
        raise ValueError(f"unknown conv activation {kind!r}; choose silu or relu")
    return nn.SiLU() if kind == "silu" else nn.ReLU()


# --------------------------------------------------------------------------------------------
# Blocks
# --------------------------------------------------------------------------------------------
class S6Core(nn.Module):
    """The weights of one selective-scan core: token projections to (delta, B, C), A and D.

    Initialised as in Mamba / VMamba: ``A = -[1..N]``, ``D = 1``, and the delta bias the inverse
    activation of a step drawn log-uniform in ``[dt_min, dt_max]``. ``delta_activation`` is
    Mamba's softplus or the log-free :func:`~.selective_scan.elu_plus_one`.
    """

    def __init__(
        self,
        d_inner: int,
        d_state: int,
        dt_rank: int,
        dt_min: float = 1e-3,
        dt_max: float = 0.1,
        dt_init_floor: float = 1e-4,
        delta_activation: DeltaActivation = "softplus",
    ) -> None:
        super().__init__()
        if delta_activation not in DELTA_ACTIVATIONS:
            raise ValueError(f"unknown delta activation {delta_activation!r}; choose one of {tuple(DELTA_ACTIVATIONS)}")
        self.d_state = d_state
        self.dt_rank = dt_rank
        self.delta_activation = delta_activation
        inverse = DELTA_ACTIVATIONS[delta_activation][1]
        self.x_proj = nn.Linear(d_inner, dt_rank + 2 * d_state, bias=False)
        self.dt_proj = nn.Linear(dt_rank, d_inner, bias=True)
        self.A_log = nn.Parameter(torch.log(torch.arange(1, d_state + 1, dtype=torch.float32)).repeat(d_inner, 1))
        self.D = nn.Parameter(torch.ones(d_inner))

        nn.init.uniform_(self.dt_proj.weight, -(dt_rank**-0.5), dt_rank**-0.5)
        dt = torch.exp(torch.rand(d_inner) * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
        dt = dt.clamp(min=dt_init_floor)
        with torch.no_grad():
            self.dt_proj.bias.copy_(inverse(dt))

    def project(self, tokens: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """Per-token scan inputs: ``(b, d_inner, L)`` -> delta ``(b, d_inner, L)``, B and C ``(b, N, L)``."""
        x_dbl = self.x_proj.weight @ tokens
        dt_low, B, C = x_dbl.split([self.dt_rank, self.d_state, self.d_state], dim=1)
        activation = DELTA_ACTIVATIONS[self.delta_activation][0]
        delta = activation(self.dt_proj.weight @ dt_low + self.dt_proj.bias.unsqueeze(-1))
        return delta, B, C

    @property
    def A(self) -> Tensor:
        return -torch.exp(self.A_log)


class LiteSS2D(nn.Module):
    """Lite 2-D selective scan: the SSM branch of a Lite-Conv-SSM block.

    in-projection -> row-wise (1xk) and column-wise (kx1) depthwise convs -> SiLU -> scan expanding
    (4 directions) -> S6 -> scan merging (sum) -> LayerNorm -> out-projection.

    With ``shared_directions=True`` one S6 core serves all four directions ("Lite"). Its delta, B
    and C do not depend on the direction, so they are projected once per token and only reordered.
    ``shared_directions=False`` keeps four cores (the *unshared directions* ablation, as VMamba).
    ``scan_stride=2`` scans four interleaved sub-grids, one direction each (EfficientVMamba's
    ES2D): every token is scanned once instead of four times, for a quarter of the scan's work.
    """

    def __init__(
        self,
        dim: int,
        d_state: int = DEFAULT_D_STATE,
        expand: float = 2.0,
        conv_kernel: int = 3,
        dt_rank: int | None = None,
        shared_directions: bool = True,
        scan_backend: ScanBackend = "fused",
        scan_chunk_size: int = 8,
        scan_stride: int = 1,
        delta_activation: DeltaActivation = "softplus",
    ) -> None:
        super().__init__()
        if scan_backend not in SCAN_BACKENDS:
            raise ValueError(f"unknown scan backend {scan_backend!r}; choose one of {SCAN_BACKENDS}")
        if scan_stride not in (1, 2):
            raise ValueError(f"scan_stride must be 1 or 2, got {scan_stride}")
        d_inner = int(expand * dim)
        self.d_inner = d_inner
        self.d_state = d_state
        self.shared_directions = shared_directions
        self.scan_backend: ScanBackend = scan_backend
        self.scan_chunk_size = scan_chunk_size
        self.scan_stride = scan_stride
        pad = conv_kernel // 2
        self.in_proj = nn.Conv2d(dim, d_inner, 1, bias=False)
        self.row_conv = nn.Conv2d(d_inner, d_inner, (1, conv_kernel), padding=(0, pad), groups=d_inner)
        self.col_conv = nn.Conv2d(d_inner, d_inner, (conv_kernel, 1), padding=(pad, 0), groups=d_inner)
        self.act = nn.SiLU()
        dt_rank = dt_rank or math.ceil(dim / 16)
        num_cores = 1 if shared_directions else NUM_DIRECTIONS
        self.cores = nn.ModuleList(
            S6Core(d_inner, d_state, dt_rank, delta_activation=delta_activation) for _ in range(num_cores)
        )
        # LayerNorm per token: the merged scan output's scale varies along the sequence, and
        # BatchNorm here cost 0.10 mAP@0.5 in a 2-epoch run (docs/edge.md, "The students").
        self.out_norm = nn.LayerNorm(d_inner)
        self.out_proj = nn.Linear(d_inner, dim, bias=False)

    def forward(self, x: Tensor) -> Tensor:
        batch, dim, height, width = x.shape
        tokens = self.act(self.col_conv(self.row_conv(self.in_proj(x)))).flatten(2)
        if self.shared_directions:
            delta, B, C = self.cores[0].project(tokens)
        else:
            projections = [core.project(tokens) for core in self.cores]
            delta, B, C = (torch.stack(parts, dim=1) for parts in zip(*projections, strict=True))
        A = torch.stack([core.A for core in self.cores])
        D = torch.stack([core.D for core in self.cores])
        # The recurrence runs in float32 even under bf16 autocast: low-precision decays compound.
        with torch.autocast(tokens.device.type, enabled=False):
            y = selective_scan_2d(
                *(t.float() for t in (tokens, delta, A, B, C, D)),
                height,
                width,
                backend=self.scan_backend,
                chunk_size=self.scan_chunk_size,
                stride=self.scan_stride,
                channels_last=True,
            )
        y = self.out_proj(self.out_norm(y))
        return y.transpose(1, 2).reshape(batch, dim, height, width)


class DepthwiseSeparable(nn.Sequential):
    """Depthwise 3x3 -> BN -> pointwise -> BN -> activation (SiLU or ReLU)."""

    def __init__(self, in_dim: int, out_dim: int, act: ConvActivation = "silu") -> None:
        super().__init__(
            nn.Conv2d(in_dim, in_dim, 3, padding=1, groups=in_dim, bias=False),
            nn.BatchNorm2d(in_dim),
            nn.Conv2d(in_dim, out_dim, 1, bias=False),
            nn.BatchNorm2d(out_dim),
            conv_activation(act),
        )


class ConvBnAct(nn.Sequential):
    """Dense 3x3 conv -> BN -> activation: the head's block when ``head_conv="dense"``."""

    def __init__(self, in_dim: int, out_dim: int, act: ConvActivation = "silu") -> None:
        super().__init__(
            nn.Conv2d(in_dim, out_dim, 3, padding=1, bias=False), nn.BatchNorm2d(out_dim), conv_activation(act)
        )


class ConvBranch(nn.Sequential):
    """Local features: ``depth`` depthwise-separable convs (MedMamba's two 3x3 convs, factorised)."""

    def __init__(self, dim: int, depth: int = 2, act: ConvActivation = "silu") -> None:
        super().__init__(*(DepthwiseSeparable(dim, dim, act) for _ in range(depth)))


def concat_shuffled(parts: Sequence[Tensor]) -> Tensor:
    """Concatenate equal-width maps along channels and shuffle them (ShuffleNet, ``len(parts)``
    groups): channel ``k * len(parts) + i`` is channel ``k`` of part ``i``. One stack, where
    concatenating and then shuffling moves the data twice."""
    return torch.stack(list(parts), dim=2).flatten(1, 2)


class LiteConvSSMBlock(nn.Module):
    """Half the channels take the SSM branch (norm -> LiteSS2D), half the conv branch; the halves
    are concatenated, channel-shuffled and added to the input (as MedMamba's SS_Conv_SSM).

    ``use_ssm=False`` is the *no-SSM* ablation: the SSM branch is removed and one conv branch
    spans all channels, which keeps the parameter count close to the full block's.
    """

    def __init__(
        self,
        dim: int,
        d_state: int = DEFAULT_D_STATE,
        expand: float = 2.0,
        shared_directions: bool = True,
        use_ssm: bool = True,
        conv_depth: int = 2,
        scan_backend: ScanBackend = "fused",
        scan_chunk_size: int = 8,
        scan_stride: int = 1,
        norm_layer: NormKind = "layernorm",
        delta_activation: DeltaActivation = "softplus",
        conv_act: ConvActivation = "silu",
    ) -> None:
        super().__init__()
        if not use_ssm:
            self.norm, self.ssm = None, None
            self.conv = ConvBranch(dim, conv_depth, conv_act)
            return
        if dim % 2:
            raise ValueError(f"block width must be even to split between the branches, got {dim}")
        half = dim // 2
        self.norm = map_norm(norm_layer, half)
        self.ssm = LiteSS2D(
            half,
            d_state=d_state,
            expand=expand,
            shared_directions=shared_directions,
            scan_backend=scan_backend,
            scan_chunk_size=scan_chunk_size,
            scan_stride=scan_stride,
            delta_activation=delta_activation,
        )
        self.conv = ConvBranch(half, conv_depth, conv_act)

    def forward(self, x: Tensor) -> Tensor:
        if self.ssm is None:
            return x + self.conv(x)
        global_half, local_half = x.chunk(2, dim=1)
        return x + concat_shuffled([self.ssm(self.norm(global_half)), self.conv(local_half)])


class PatchEmbed(nn.Sequential):
    """Stride-4 patch embedding as two 3x3 stride-2 convs (VMamba v2's stem), then a norm.

    Overlapping patches keep the edges of small, far boxes that a 4x4 patchify would cut.
    """

    def __init__(
        self, in_chans: int, dim: int, norm_layer: NormKind = "layernorm", act: ConvActivation = "silu"
    ) -> None:
        super().__init__(
            nn.Conv2d(in_chans, dim // 2, 3, stride=2, padding=1, bias=False),
            nn.BatchNorm2d(dim // 2),
            conv_activation(act),
            nn.Conv2d(dim // 2, dim, 3, stride=2, padding=1),
            map_norm(norm_layer, dim),
        )


class PatchMerging(nn.Sequential):
    """Halve H and W, double C: a norm, then a 2x2 stride-2 conv (= concat 2x2 + linear)."""

    def __init__(self, dim: int, out_dim: int, norm_layer: NormKind = "layernorm") -> None:
        super().__init__(map_norm(norm_layer, dim), nn.Conv2d(dim, out_dim, 2, stride=2, bias=False))


class EdgeNavMambaStage(nn.Module):
    """Optional patch merging, then one Lite-Conv-SSM block per ``use_ssm`` flag (``False``: conv only)."""

    def __init__(self, in_dim: int, dim: int, use_ssm: Sequence[bool], downsample: bool, **block_kwargs) -> None:
        super().__init__()
        norm_layer = block_kwargs.get("norm_layer", "layernorm")
        self.downsample = PatchMerging(in_dim, dim, norm_layer) if downsample else nn.Identity()
        self.blocks = nn.Sequential(*(LiteConvSSMBlock(dim, use_ssm=flag, **block_kwargs) for flag in use_ssm))

    def forward(self, x: Tensor) -> Tensor:
        return self.blocks(self.downsample(x))


def _ssm_per_block(use_ssm: bool | Sequence[bool | Sequence[bool]], depths: Sequence[int]) -> list[list[bool]]:
    """``use_ssm`` spelled out: one flag per block of each stage."""
    stages = [use_ssm] * len(depths) if isinstance(use_ssm, bool) else list(use_ssm)
    if len(stages) != len(depths):
        raise ValueError(f"use_ssm takes one bool or {len(depths)} entries (one per stage), got {use_ssm}")
    flags = [
        [stage] * depth if isinstance(stage, bool) else list(stage) if isinstance(stage, Sequence) else [stage]
        for stage, depth in zip(stages, depths, strict=True)
    ]
    if any(len(f) != d or not all(isinstance(x, bool) for x in f) for f, d in zip(flags, depths, strict=True)):
        raise ValueError(f"use_ssm: each stage takes one bool or one per block (depths {tuple(depths)}), got {use_ssm}")
    return flags


#: The grids a head can predict on.
HEAD_STRIDES = (8, 4)
#: Pixels per bin of a box-side distribution (``box_bins``): 16 bins reach 120 px from the cell.
BOX_BIN_PX = 8


class DetectionHead(nn.Module):
    """Dense anchor-free head on the stride-8 grid, fed by a light top-down FPN.

    The paper's head ("depthwise + pointwise convolutions, pooling and a linear layer") finds one
    object per image; real scenes hold several boxes of a class, so every cell of the stride-8 grid
    predicts an objectness logit, class logits and distances to the four box sides (FCOS style).
    Outputs ``(batch, cells, 4 + 1 + num_classes)``: ``x1, y1, x2, y2`` normalised to [0, 1], then
    the objectness logit, then the class logits.

    ``anchor_shift`` lets each cell move the point its four distances start from by up to one cell
    (two more output channels, ``tanh``-bounded, zero at initialisation). Without it a box must
    hold its cell's centre, so a sliver narrower than a cell, cut by the frame between two cell
    centres, cannot be drawn tightly by any cell.

    ``stride=4`` predicts on the stride-4 grid (56 x 56 cells at 224 x 224) instead: the tower's
    stride-8 map, upsampled, is fused once more with stage 1's map. Cell centres lie 2 px from the
    frame and 4 px apart, for the slivers and small boxes the stride-8 grid draws loosely; the
    tower stays at stride 8, so the finer grid costs one block and the prediction at 56 x 56.

    ``box_bins`` > 0 predicts each side's distance as a distribution over ``box_bins`` bins of
    :data:`BOX_BIN_PX` pixels (GFL / YOLOv8), decoded as its expectation; the distribution focal
    loss (:func:`~edgenavmamba.training.losses.distribution_focal_loss`) trains it. The output
    layout is unchanged; ``forward(..., with_box_logits=True)`` also returns the bins' logits,
    ``(batch, cells, 4, box_bins)``, for that loss.
    """

    def __init__(
        self,
        in_dims: Sequence[int],
        num_classes: int,
        head_dim: int,
        tower_depth: int = 3,
        conv: HeadConv = "separable",
        act: ConvActivation = "silu",
        anchor_shift: bool = False,
        stride: int = 8,
        box_bins: int = 0,
    ) -> None:
        super().__init__()
        if box_bins == 1 or box_bins < 0:
            raise ValueError(f"box_bins must be 0 (one distance per side) or at least 2, got {box_bins}")
        if box_bins and anchor_shift:
            raise ValueError("box_bins and anchor_shift do not combine: the bins start at the cell centre")
        if conv not in ("separable", "dense"):
            raise ValueError(f"unknown head conv {conv!r}; choose separable or dense")
        if stride not in HEAD_STRIDES:
            raise ValueError(f"head stride must be one of {HEAD_STRIDES}, got {stride}")
        self.num_classes = num_classes
        self.stride = stride
        block = DepthwiseSeparable if conv == "separable" else ConvBnAct
        # Lateral 1x1 convs for the stride-8/16/32 maps (stages 2-4).
        self.lateral = nn.ModuleList(nn.Conv2d(d, head_dim, 1, bias=False) for d in in_dims[1:])
        self.fuse = nn.ModuleList(block(head_dim, head_dim, act) for _ in in_dims[1:-1])
        self.tower = nn.Sequential(*(block(head_dim, head_dim, act) for _ in range(tower_depth)))
        if stride == 4:  # stage 1's stride-4 map, fused with the tower's
            self.fine_lateral = nn.Conv2d(in_dims[0], head_dim, 1, bias=False)
            self.fine_fuse = block(head_dim, head_dim, act)
        self.anchor_shift = anchor_shift
        self.box_bins = box_bins
        self.box_channels = 4 * box_bins if box_bins else 4
        extra = 2 if anchor_shift else 0
        self.predict = nn.Conv2d(head_dim, self.box_channels + 1 + num_classes + extra, 1)
        nn.init.constant_(self.predict.bias[self.box_channels], -4.0)  # few cells hold an object: p=0.02
        if box_bins:  # the bins' values, in pixels (a buffer, so exports fold it in)
            self.register_buffer("bin_px", torch.arange(box_bins, dtype=torch.float32) * BOX_BIN_PX, persistent=False)
        if anchor_shift:  # the shift channels come last and start at zero: the unshifted head's boxes
            nn.init.zeros_(self.predict.weight[5 + num_classes :])
            nn.init.zeros_(self.predict.bias[5 + num_classes :])

    def forward(
        self, features: Sequence[Tensor], image_size: tuple[int, int], with_box_logits: bool = False
    ) -> Tensor | tuple[Tensor, Tensor | None]:
        maps = [lateral(f) for lateral, f in zip(self.lateral, features[1:], strict=True)]
        x = maps[-1]
        for fuse, lateral_map in zip(reversed(self.fuse), reversed(maps[:-1]), strict=True):
            x = fuse(lateral_map + F.interpolate(x, size=lateral_map.shape[-2:], mode="nearest"))
        x = self.tower(x)
        if self.stride == 4:
            fine = self.fine_lateral(features[0])
            x = self.fine_fuse(fine + F.interpolate(x, size=fine.shape[-2:], mode="nearest"))
        raw = self.predict(x)
        predictions = self.decode(raw, image_size)
        if not with_box_logits:
            return predictions
        if not self.box_bins:
            return predictions, None
        batch, _, rows, cols = raw.shape
        logits = raw[:, : self.box_channels].reshape(batch, 4, self.box_bins, rows * cols)
        return predictions, logits.permute(0, 3, 1, 2)

    def decode(self, raw: Tensor, image_size: tuple[int, int]) -> Tensor:
        rows, cols = raw.shape[-2:]
        img_h, img_w = image_size
        ys = (torch.arange(rows, dtype=raw.dtype, device=raw.device) + 0.5) * self.stride / img_h
        xs = (torch.arange(cols, dtype=raw.dtype, device=raw.device) + 0.5) * self.stride / img_w
        if self.box_bins:  # each side: the expected bin, in pixels, then normalised
            bins = raw[:, : self.box_channels].reshape(raw.shape[0], 4, self.box_bins, rows, cols)
            # The softmax's expectation, normalised once per side: onnxruntime's Softmax over a
            # middle axis took 6x as long as these elementwise ops and two sums.
            weights = (bins - bins.amax(2, keepdim=True)).exp()
            px = (weights * self.bin_px.to(raw.dtype).view(1, 1, -1, 1, 1)).sum(2) / weights.sum(2)
            ltrb = px / raw.new_tensor([img_w, img_h] * 2).view(1, 4, 1, 1)
        else:
            scale = raw.new_tensor([self.stride / img_w, self.stride / img_h] * 2).view(1, 4, 1, 1)
            ltrb = F.softplus(raw[:, :4]) * scale
        cx, cy = xs.view(1, 1, cols), ys.view(1, rows, 1)
        scores_start = self.box_channels
        scores_end = scores_start + 1 + self.num_classes
        if self.anchor_shift:
            cell = raw.new_tensor([self.stride / img_w, self.stride / img_h]).view(1, 2, 1, 1)
            shift = torch.tanh(raw[:, scores_end:]) * cell
            cx, cy = cx + shift[:, 0], cy + shift[:, 1]
        boxes = torch.stack([cx - ltrb[:, 0], cy - ltrb[:, 1], cx + ltrb[:, 2], cy + ltrb[:, 3]], dim=1)
        out = torch.cat([boxes, raw[:, scores_start:scores_end]], dim=1)
        return out.flatten(2).transpose(1, 2)


# --------------------------------------------------------------------------------------------
# Model
# --------------------------------------------------------------------------------------------
class EdgeNavMamba(nn.Module):
    """The EdgeNavMamba detector: patch embedding, four stages, dense box head.

    ``forward_features`` returns the per-stage maps (strides 4, 8, 16, 32), which distillation and
    profilers use; ``forward_head`` turns them into predictions; ``forward`` does both.

    ``scan_backend`` (see :mod:`.selective_scan`): ``"fused"``, the default, runs the C++ CPU
    kernel where it can (eager, CPU tensors, built) and the chunked scan elsewhere: on GPUs and
    in every export. ``"chunked"`` always runs the chunked scan; ``"loop"`` is the test oracle.

    ``scan_strides`` sets each stage's scan: 1 scans every token in four directions (the paper's
    LiteSS2D), 2 scans interleaved sub-grids one direction each (see :class:`LiteSS2D`). The last
    stage's map can be odd, so it always scans with stride 1.

    ``use_ssm`` is one flag for every block, or one entry per stage, each a flag for the stage or
    one per block: ``False`` replaces a block's SSM branch by a conv branch over all its channels
    (the *no-SSM* ablation, or a hybrid with conv-only blocks in stage 1, where the map is largest
    and the scan costs most).

    ``norm_layer`` (LayerNorm, as VMamba, or BatchNorm) is the norm of the feature maps: after the
    patch embedding, before patch merging and before each SSM branch (LiteSS2D's own output norm
    stays LayerNorm); ``delta_activation`` (softplus, as Mamba, or ELU + 1) maps
    the S6 step. Both cost less in onnxruntime; after 2 epochs ELU + 1 kept the strided student's
    accuracy and BatchNorm did not (docs/ablations.md).

    ``conv_act`` is the activation of the conv layers (stem, conv branches, head; the gate before
    each scan stays SiLU), and ``head_conv`` the head's blocks: depthwise-separable, or dense 3x3
    convs. ReLU and dense convs are what int8 speeds up in onnxruntime (docs/edge.md, "int8").
    ``head_anchor_shift`` lets each head cell move its anchor point, ``head_stride`` 4 puts
    the head on the stride-4 grid, and ``head_box_bins`` predicts each box side as a distribution
    over bins (see :class:`DetectionHead`).
    """

    def __init__(
        self,
        num_classes: int = 3,
        in_chans: int = 3,
        dims: Sequence[int] = (32, 64, 128, 256),
        depths: Sequence[int] = (2, 2, 4, 2),
        d_state: int = DEFAULT_D_STATE,
        expand: float = 2.0,
        shared_directions: bool = True,
        use_ssm: bool | Sequence[bool | Sequence[bool]] = True,
        head_dim: int = 64,
        head_depth: int = 3,
        conv_depth: int = 2,
        scan_backend: ScanBackend = "fused",
        scan_chunk_size: int = 8,
        scan_strides: Sequence[int] = (1, 1, 1, 1),
        norm_layer: NormKind = "layernorm",
        delta_activation: DeltaActivation = "softplus",
        conv_act: ConvActivation = "silu",
        head_conv: HeadConv = "separable",
        head_anchor_shift: bool = False,
        head_stride: int = 8,
        head_box_bins: int = 0,
    ) -> None:
        super().__init__()
        if len(dims) != 4 or len(depths) != 4 or len(scan_strides) != 4:
            raise ValueError(
                f"dims, depths and scan_strides need four entries (one per stage), got {dims}, {depths}, {scan_strides}"
            )
        ssm_blocks = _ssm_per_block(use_ssm, depths)
        if scan_strides[3] != 1:
            # At inputs that are multiples of 32, only the last map can have an odd side.
            raise ValueError(f"the last stage cannot take a strided scan (its map may be odd), got {scan_strides}")
        self.num_classes = num_classes
        self.in_chans = in_chans
        self.dims = tuple(dims)
        self.patch_embed = PatchEmbed(in_chans, dims[0], norm_layer, conv_act)
        block_kwargs = dict(
            d_state=d_state,
            expand=expand,
            shared_directions=shared_directions,
            conv_depth=conv_depth,
            scan_backend=scan_backend,
            scan_chunk_size=scan_chunk_size,
            norm_layer=norm_layer,
            delta_activation=delta_activation,
            conv_act=conv_act,
        )
        self.stages = nn.ModuleList(
            EdgeNavMambaStage(
                dims[max(i - 1, 0)],
                dims[i],
                ssm_blocks[i],
                downsample=i > 0,
                scan_stride=scan_strides[i],
                **block_kwargs,
            )
            for i in range(4)
        )
        self.head = DetectionHead(
            dims, num_classes, head_dim, head_depth, head_conv, conv_act, head_anchor_shift, head_stride, head_box_bins
        )
        self.feature_info = [dict(num_chs=d, reduction=4 * 2**i, module=f"stages.{i}") for i, d in enumerate(dims)]

    def set_scan_backend(self, backend: ScanBackend) -> None:
        """Switch every LiteSS2D to another scan backend (weights are unchanged)."""
        if backend not in SCAN_BACKENDS:
            raise ValueError(f"unknown scan backend {backend!r}; choose one of {SCAN_BACKENDS}")
        for module in self.modules():
            if isinstance(module, LiteSS2D):
                module.scan_backend = backend

    def check_input(self, x: Tensor) -> None:
        if x.ndim != 4 or x.shape[1] != self.in_chans or x.shape[2] % MAX_STRIDE or x.shape[3] % MAX_STRIDE:
            raise InputShapeError(
                f"expected images of shape (batch, {self.in_chans}, H, W) with H and W multiples of "
                f"{MAX_STRIDE}, e.g. (1, {self.in_chans}, 224, 224); got {tuple(x.shape)}"
            )

    def forward_features(self, x: Tensor) -> list[Tensor]:
        self.check_input(x)
        x = self.patch_embed(x)
        features = []
        for stage in self.stages:
            x = stage(x)
            features.append(x)
        return features

    def forward_head(
        self, features: Sequence[Tensor], image_size: tuple[int, int], with_box_logits: bool = False
    ) -> Tensor | tuple[Tensor, Tensor | None]:
        """Predictions ``(batch, cells, 4 + 1 + classes)``; ``with_box_logits``, also the box-side
        bins' logits for the distribution focal loss (None without ``head_box_bins``)."""
        return self.head(features, image_size, with_box_logits)

    def forward(self, x: Tensor) -> Tensor:
        return self.forward_head(self.forward_features(x), (x.shape[-2], x.shape[-1]))


# --------------------------------------------------------------------------------------------
# Builder and registered variants
# --------------------------------------------------------------------------------------------
def _create_edgenavmamba(variant: str, pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    return build_model_with_cfg(EdgeNavMamba, variant, pretrained, **kwargs)


def _cfg(**kwargs) -> dict:
    return {
        "num_classes": 3,
        "input_size": (3, 224, 224),
        "mean": (0.485, 0.456, 0.406),
        "std": (0.229, 0.224, 0.225),
        "first_conv": "patch_embed.0",
        "classifier": "head.predict",
        "license": "apache-2.0",
        **kwargs,
    }


default_cfgs = generate_default_cfgs(
    {
        "edgenavmamba_teacher": _cfg(),
        "edgenavmamba_teacher_stride4": _cfg(),
        "edgenavmamba_student": _cfg(),
        "edgenavmamba_student_nossm": _cfg(),
        "edgenavmamba_student_unshared": _cfg(),
        "edgenavmamba_student_strided": _cfg(),
        "edgenavmamba_student_edge": _cfg(),
        "edgenavmamba_student_hybrid": _cfg(),
        "edgenavmamba_student_nossm_stride4": _cfg(),
        "edgenavmamba_student_dfl": _cfg(),
        "edgenavmamba_student_dfl_narrow": _cfg(),
        "edgenavmamba_teacher_dfl": _cfg(),
        "edgenavmamba_student_dense_head": _cfg(),
        "edgenavmamba_tiny": _cfg(),
    }
)

_STUDENT = dict(dims=(32, 64, 128, 256), depths=(2, 2, 4, 2), head_dim=96)
_TEACHER = dict(dims=(64, 128, 256, 512), depths=(2, 2, 4, 2), head_dim=192)
#: Per-stage scan strides of the strided student.
STRIDED_SCANS = (2, 2, 2, 1)
_EDGE = dict(scan_strides=STRIDED_SCANS, norm_layer="batchnorm", delta_activation="elu_plus_one")
#: The hybrid student: strided ELU + 1 scans in stages 2-4, a conv-only stage 1.
_HYBRID = dict(scan_strides=STRIDED_SCANS, delta_activation="elu_plus_one", use_ssm=(False, True, True, True))
#: Box sides as distributions over 16 bins of 8 px (DetectionHead), trained with the DFL term.
_DFL = dict(head_box_bins=16)
#: The edge students' body: conv-only blocks, the head on the stride-4 map (small boxes).
_NOSSM_STRIDE4 = dict(use_ssm=False, head_stride=4)
#: The dense-head student: the hybrid with ReLU and dense 3x3 head convs, for int8.
_DENSE_HEAD = dict(**_HYBRID, conv_act="relu", head_conv="dense", head_dim=48)


@register_model
def edgenavmamba_teacher(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """Teacher: the student's design at twice the width (paper Table II: 2.4M params, 0.47 G)."""
    return _create_edgenavmamba("edgenavmamba_teacher", pretrained, **{**_TEACHER, **kwargs})


@register_model
def edgenavmamba_teacher_stride4(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The teacher with its head on the stride-4 map, as the edge student's: the teacher for
    students on that grid (``edgenav ablate --config recipes/kd.yaml --only teacher_head_stride_4``)."""
    args = {**_TEACHER, "head_stride": 4, **kwargs}
    return _create_edgenavmamba("edgenavmamba_teacher_stride4", pretrained, **args)


@register_model
def edgenavmamba_student(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """Student: depths [2, 2, 4, 2], dims (32, 64, 128, 256) (paper Table II: 639k params, 0.15 G)."""
    return _create_edgenavmamba("edgenavmamba_student", pretrained, **{**_STUDENT, **kwargs})


@register_model
def edgenavmamba_student_nossm(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """Ablation: the student with the SSM branch removed (conv branch only)."""
    return _create_edgenavmamba("edgenavmamba_student_nossm", pretrained, **{**_STUDENT, "use_ssm": False, **kwargs})


@register_model
def edgenavmamba_student_unshared(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """Ablation: the student with four S6 cores per LiteSS2D, one per direction (as VMamba)."""
    args = {**_STUDENT, "shared_directions": False, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_unshared", pretrained, **args)


@register_model
def edgenavmamba_student_strided(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The student with strided scans in stages 1-3 (EfficientVMamba's ES2D): each token is
    scanned once instead of four times there. The deployed students build on it (docs/edge.md, "The students")."""
    args = {**_STUDENT, "scan_strides": STRIDED_SCANS, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_strided", pretrained, **args)


@register_model
def edgenavmamba_student_edge(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """Ablation: the strided student with BatchNorm for the feature-map LayerNorms and ELU + 1 for
    softplus, the cheapest graph in onnxruntime; less accurate after 2 epochs, from BatchNorm (docs/ablations.md)."""
    args = {**_STUDENT, **_EDGE, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_edge", pretrained, **args)


@register_model
def edgenavmamba_student_hybrid(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The strided student with ELU + 1 and stage 1 conv-only: the edge default until the
    no-SSM stride-4 student replaced it (docs/edge.md, "The students")."""
    args = {**_STUDENT, **_HYBRID, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_hybrid", pretrained, **args)


@register_model
def edgenavmamba_student_nossm_stride4(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The no-SSM student with its head on the stride-4 map: the edge default until the DFL head
    (``edgenavmamba_student_dfl``). At 24 epochs it beats every SSM student on test mAP over 3
    seeds, and is faster (docs/ablations.md, "The leads at 24 epochs")."""
    args = {**_STUDENT, **_NOSSM_STRIDE4, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_nossm_stride4", pretrained, **args)


@register_model
def edgenavmamba_student_dfl(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The no-SSM stride-4 student with each box side a distribution (DFL): the edge default
    (``edgenavmamba/weights/edgenavmamba_student_dfl.*``). It lifts test mAP@0.5:0.95 over one
    distance per side at the same recipe and seeds (docs/ablations.md, "Box sides as distributions")."""
    args = {**_STUDENT, **_NOSSM_STRIDE4, **_DFL, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_dfl", pretrained, **args)


@register_model
def edgenavmamba_student_dfl_narrow(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The DFL student with stage 4 at 192 channels in place of 256: 581,492 params, under the
    moonshot's 645k, as accurate on test mAP@0.5:0.95 at 24 epochs (``lead_dfl_narrow`` in
    recipes/leads.yaml; stage 4 holds most of the parameters and few of the MACs), and the most
    accurate student at 32 (``lead_dfl_narrow_32_epochs``)."""
    args = {**_STUDENT, "dims": (32, 64, 128, 192), **_NOSSM_STRIDE4, **_DFL, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_dfl_narrow", pretrained, **args)


@register_model
def edgenavmamba_teacher_dfl(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The stride-4 teacher with the DFL head of the edge student it teaches
    (``edgenav ablate --config recipes/kd.yaml --only teacher_dfl``)."""
    args = {**_TEACHER, "head_stride": 4, **_DFL, **kwargs}
    return _create_edgenavmamba("edgenavmamba_teacher_dfl", pretrained, **args)


@register_model
def edgenavmamba_student_dense_head(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """The hybrid with ReLU and a dense 3x3 head at 48 channels: the student that int8 speeds up
    (rebuilt by ``edgenav ablate --only student_hybrid_dense_head``; docs/edge.md, "The dense-head student")."""
    args = {**_STUDENT, **_DENSE_HEAD, **kwargs}
    return _create_edgenavmamba("edgenavmamba_student_dense_head", pretrained, **args)


@register_model
def edgenavmamba_tiny(pretrained: bool = False, **kwargs) -> EdgeNavMamba:
    """A few-thousand-parameter variant for tests."""
    args = {"dims": (8, 16, 32, 64), "depths": (1, 1, 1, 1), "head_dim": 16, "head_depth": 1, "conv_depth": 1, **kwargs}
    return _create_edgenavmamba("edgenavmamba_tiny", pretrained, **args)
