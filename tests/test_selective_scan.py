"""Every scan backend against the float64 sequential loop, forward and gradients."""

import pytest
import torch

from edgenavmamba.export import export_onnx
from edgenavmamba.models import create_detector, fused_scan
from edgenavmamba.models.selective_scan import SCAN_BACKENDS, direction_order, selective_scan, selective_scan_2d

TOLERANCE = 1e-5
# Delta log-uniform over [1e-3, 3.0]: the initial range [1e-3, 0.1] and up to 30x beyond it.
LOG_DT = (-6.91, 1.10)


def rel_err(a: torch.Tensor, b: torch.Tensor) -> float:
    """Max absolute error relative to the reference's largest magnitude (absolute if that is 0)."""
    scale = b.double().abs().max().clamp(min=1e-30) if b.abs().max() > 0 else 1.0
    return ((a.double() - b.double()).abs().max() / scale).item()


def make_inputs(seed: int, u_shape, delta_shape, a_shape, bc_shape, d_shape) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    f64 = torch.float64
    u = torch.randn(u_shape, generator=g, dtype=f64)
    delta = torch.exp(torch.empty(delta_shape, dtype=f64).uniform_(*LOG_DT, generator=g))
    A = -torch.exp(torch.empty(a_shape, dtype=f64).uniform_(0.0, 2.8, generator=g))  # |A| in [1, 16]
    B = torch.randn(bc_shape, generator=g, dtype=f64)
    C = torch.randn(bc_shape, generator=g, dtype=f64)
    D = torch.randn(d_shape, generator=g, dtype=f64)
    return [u, delta, A, B, C, D]


def run_with_grads(fn, inputs: list[torch.Tensor], dtype: torch.dtype, seed: int = 1) -> list[torch.Tensor]:
    leaves = [t.detach().to(dtype).requires_grad_() for t in inputs]
    y = fn(*leaves)
    cotangent = torch.randn(y.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64)
    (y * cotangent.to(dtype)).sum().backward()
    return [y.detach(), *(t.grad for t in leaves)]


@pytest.fixture
def fast_backend(request) -> str:
    """The backend under test; the fused kernel is built on first use (about a minute) or skipped."""
    if request.param == "fused" and fused_scan.load_kernel() is None:
        pytest.skip("the fused CPU scan cannot be built here (no C++ compiler or ninja)")
    return request.param


FAST_BACKENDS = pytest.mark.parametrize("fast_backend", ["chunked", "fused"], indirect=True)


def assert_agree(fast: list[torch.Tensor], reference: list[torch.Tensor]) -> None:
    names = ["y", "grad u", "grad delta", "grad A", "grad B", "grad C", "grad D"]
    for name, a, b in zip(names, fast, reference, strict=True):
        assert torch.isfinite(a).all(), f"{name} is not finite"
        assert rel_err(a, b) <= TOLERANCE, f"{name}: relative error {rel_err(a, b):.2e}"


@FAST_BACKENDS
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("d_state", [1, 4, 16])
# 150 crosses the fused kernel's 64-step checkpoint segments
@pytest.mark.parametrize(("length", "chunk"), [(150, 16), (64, 8), (37, 8), (5, 16), (1, 4)])
def test_sequence_scan_matches_loop(
    fast_backend: str, dtype: torch.dtype, d_state: int, length: int, chunk: int
) -> None:
    batch, groups, dim = 2, 3, 5
    inputs = make_inputs(
        d_state * 100 + length,
        (batch, groups, dim, length),
        (batch, groups, dim, length),
        (groups, dim, d_state),
        (batch, groups, d_state, length),
        (groups, dim),
    )
    reference = run_with_grads(lambda *t: selective_scan(*t, backend="loop"), inputs, torch.float64)
    fast = run_with_grads(lambda *t: selective_scan(*t, backend=fast_backend, chunk_size=chunk), inputs, dtype)
    assert_agree(fast, reference)


@FAST_BACKENDS
@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
@pytest.mark.parametrize("shared", [True, False])
@pytest.mark.parametrize("d_state", [1, 4])
@pytest.mark.parametrize(
    ("height", "width", "chunk", "stride"),
    [(13, 11, 16, 1), (8, 8, 16, 1), (5, 7, 4, 1), (6, 3, 8, 1), (8, 8, 4, 2), (6, 10, 8, 2)],
)
def test_2d_scan_matches_loop(
    fast_backend: str, dtype, shared: bool, d_state: int, height: int, width: int, chunk: int, stride: int
) -> None:
    batch, dim, length = 2, 6, height * width
    per_dir = () if shared else (4,)
    inputs = make_inputs(
        height * width + d_state,
        (batch, dim, length),
        (batch, *per_dir, dim, length),
        (1 if shared else 4, dim, d_state),
        (batch, *per_dir, d_state, length),
        (1 if shared else 4, dim),
    )

    def scan(backend: str, **kwargs):
        return lambda u, delta, A, B, C, D: selective_scan_2d(
            u, delta, A, B, C, D, height, width, backend=backend, **kwargs
        )

    reference = run_with_grads(scan("loop", stride=stride), inputs, torch.float64)
    fast = run_with_grads(scan(fast_backend, chunk_size=chunk, stride=stride), inputs, dtype)
    assert_agree(fast, reference)


def test_strided_scan_visits_every_token_once() -> None:
    order = direction_order(6, 8, stride=2)
    assert order.shape == (4, 12)
    assert sorted(order.reshape(-1).tolist()) == list(range(48))
    rows, cols = order // 8, order % 8
    for g in range(4):  # sub-grid g holds the tokens at row offset g // 2 and column offset g % 2
        assert (rows[g] % 2 == g // 2).all() and (cols[g] % 2 == g % 2).all()
    with pytest.raises(ValueError, match="even map"):
        direction_order(5, 8, stride=2)


def test_strided_scan_reaches_only_its_own_sub_grid() -> None:
    """With no decay, a spike reaches the tokens after it in its own sub-grid's scan order only."""
    height, width, spike = 4, 6, 7  # token 7 = (row 1, col 1): sub-grid 3, scanned column-major reversed
    u = torch.zeros(1, 1, height * width, dtype=torch.float64)
    u[..., spike] = 1.0
    ones = torch.ones(1, 1, height * width, dtype=torch.float64)
    zero = torch.zeros(1, 1, 1, dtype=torch.float64)
    order = direction_order(height, width, stride=2)[3].tolist()
    expected = torch.zeros(height * width, dtype=torch.float64)
    expected[order[order.index(spike) :]] = 1.0
    for backend in SCAN_BACKENDS:
        y = selective_scan_2d(u, ones, zero, ones, ones, zero.view(1, 1), height, width, backend=backend, stride=2)
        torch.testing.assert_close(y.view(-1), expected)


def test_2d_scan_reads_each_direction_in_its_own_order() -> None:
    """A delta spike on one token must reach only the tokens after it in each scan order."""
    height, width = 3, 4
    u = torch.zeros(1, 1, height * width, dtype=torch.float64)
    u[..., 5] = 1.0
    delta = torch.ones(1, 1, height * width, dtype=torch.float64)
    A = torch.zeros(1, 1, 1, dtype=torch.float64)  # no decay: h is the running sum of inputs
    B = torch.ones(1, 1, height * width, dtype=torch.float64)
    C = torch.ones_like(B)
    D = torch.zeros(1, 1, dtype=torch.float64)
    for backend in SCAN_BACKENDS:
        y = selective_scan_2d(u, delta, A, B, C, D, height, width, backend=backend).view(height, width)
        # token 5 is (row 1, col 1); count in how many of the 4 orders each token comes at or after it
        rows = torch.arange(height).view(-1, 1).expand(height, width)
        cols = torch.arange(width).view(1, -1).expand(height, width)
        row_major = rows * width + cols
        col_major = cols * height + rows
        expected = (
            (row_major >= 5).double()
            + (row_major <= 5).double()
            + (col_major >= 1 * height + 1).double()
            + (col_major <= 1 * height + 1).double()
        )
        torch.testing.assert_close(y, expected)


@FAST_BACKENDS
def test_float32_survives_extreme_delta(fast_backend: str) -> None:
    """Delta far beyond training ranges must not overflow: decays underflow to zero, never to inf."""
    inputs = make_inputs(7, (1, 1, 4, 200), (1, 1, 4, 200), (1, 4, 16), (1, 1, 16, 200), (1, 4))
    inputs[1] = inputs[1] * 100.0
    reference = selective_scan(*inputs, backend="loop")
    fast = selective_scan(*(t.float() for t in inputs), backend=fast_backend, chunk_size=32)
    assert torch.isfinite(fast).all()
    assert rel_err(fast, reference) <= TOLERANCE


def test_unknown_backend_is_rejected() -> None:
    inputs = make_inputs(0, (1, 1, 2, 4), (1, 1, 2, 4), (1, 2, 1), (1, 1, 1, 4), (1, 2))
    with pytest.raises(ValueError, match="unknown scan backend 'cuda'"):
        selective_scan(*inputs, backend="cuda")


@FAST_BACKENDS
def test_fused_gradients_pass_gradcheck(fast_backend: str) -> None:
    """Finite differences agree with the hand-written backward (float64, two checkpoint segments)."""
    inputs = make_inputs(3, (1, 2, 3, 70), (1, 2, 3, 70), (2, 3, 2), (1, 2, 2, 70), (2, 3))
    leaves = [t.requires_grad_() for t in inputs]
    assert torch.autograd.gradcheck(lambda *t: selective_scan(*t, backend=fast_backend), leaves)


def test_fused_scan_falls_back_to_chunked_while_exporting(tmp_path) -> None:
    """Exports trace the chunked scan, so a model trained with the fused kernel still exports."""
    if fused_scan.load_kernel() is None:
        pytest.skip("the fused CPU scan cannot be built here")
    model = create_detector("edgenavmamba_tiny", num_classes=3, d_state=4, scan_backend="fused")
    exported = export_onnx(model, tmp_path / "fused.onnx", input_size=(64, 64))
    assert exported.max_abs_diff <= 1e-4


def test_a_kernel_that_cannot_be_built_falls_back_to_chunked(tmp_path, monkeypatch) -> None:
    """No compiler, or a failed build: one warning, then the chunked scan gives the same result."""
    broken = tmp_path / "broken.cpp"
    broken.write_text("this is not C++\n")
    monkeypatch.setattr(fused_scan, "SOURCE", broken)
    monkeypatch.setattr(fused_scan, "EXTENSION_NAME", "edgenavmamba_test_broken_kernel")
    monkeypatch.setenv("TORCH_EXTENSIONS_DIR", str(tmp_path / "extensions"))
    fused_scan.load_kernel.cache_clear()
    try:
        inputs = make_inputs(5, (1, 2, 3, 20), (1, 2, 3, 20), (2, 3, 2), (1, 2, 2, 20), (2, 3))
        with pytest.warns(UserWarning, match="could not be built"):
            y = selective_scan(*inputs, backend="fused")
        torch.testing.assert_close(y, selective_scan(*inputs, backend="chunked"))
    finally:
        fused_scan.load_kernel.cache_clear()  # the next test builds (or finds) the real kernel
