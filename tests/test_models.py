"""The detector zoo: registry, shapes, parameter budgets and the ablation variants."""

import pytest
import timm
import torch
from timm.layers import LayerNorm2d
from torchvision.ops import box_iou

import edgenavmamba  # noqa: F401  (registers the variants with timm)
from edgenavmamba.errors import InputShapeError, UnknownModelError
from edgenavmamba.models import EdgeNavMamba, LiteSS2D, S6Core, create_detector, list_detectors
from edgenavmamba.models.profile import count_params, profile_model
from edgenavmamba.models.selective_scan import elu_plus_one

VARIANTS = [
    "edgenavmamba_teacher",
    "edgenavmamba_teacher_stride4",
    "edgenavmamba_student",
    "edgenavmamba_student_nossm",
    "edgenavmamba_student_unshared",
    "edgenavmamba_student_strided",
    "edgenavmamba_student_edge",
    "edgenavmamba_student_hybrid",
    "edgenavmamba_student_nossm_stride4",
    "edgenavmamba_student_dfl",
    "edgenavmamba_student_dfl_narrow",
    "edgenavmamba_teacher_dfl",
    "edgenavmamba_student_dense_head",
    "edgenavmamba_tiny",
]


def test_every_variant_is_registered_with_timm() -> None:
    assert set(VARIANTS) <= set(list_detectors())
    model = timm.create_model("edgenavmamba_tiny")
    assert isinstance(model, EdgeNavMamba)


@pytest.mark.parametrize("name", VARIANTS)
def test_output_and_feature_shapes(name: str) -> None:
    model = create_detector(name).eval()
    images = torch.randn(2, 3, 64, 96)
    with torch.no_grad():
        features = model.forward_features(images)
        predictions = model.forward_head(features, (64, 96))
    assert [f.shape[1] for f in features] == list(model.dims)
    assert [tuple(f.shape[-2:]) for f in features] == [(64 // s, 96 // s) for s in (4, 8, 16, 32)]
    # the head's grid (stride 8, or 4), 4 box coordinates + objectness + 3 class logits per cell
    stride = model.head.stride
    assert stride == (4 if "stride4" in name or "_dfl" in name else 8)
    assert predictions.shape == (2, (64 // stride) * (96 // stride), 4 + 1 + 3)
    torch.testing.assert_close(model(images), predictions)


def test_boxes_are_ordered_corners_around_their_cell() -> None:
    model = create_detector("edgenavmamba_tiny").eval()
    with torch.no_grad():
        boxes = model(torch.randn(1, 3, 64, 64))[0, :, :4]
    assert (boxes[:, 2] > boxes[:, 0]).all() and (boxes[:, 3] > boxes[:, 1]).all()


@pytest.mark.parametrize(
    ("name", "low", "high"), [("edgenavmamba_student", 600e3, 660e3), ("edgenavmamba_teacher", 2.2e6, 2.6e6)]
)
def test_parameter_budget_matches_paper(name: str, low: float, high: float) -> None:
    assert low <= count_params(create_detector(name)) <= high


def test_the_stride_4_teacher_is_the_teacher_with_the_edge_students_head_grid() -> None:
    teacher, stride4 = create_detector("edgenavmamba_teacher"), create_detector("edgenavmamba_teacher_stride4")
    assert (teacher.head.stride, stride4.head.stride) == (8, 4)
    assert stride4.head.stride == create_detector("edgenavmamba_student_nossm_stride4").head.stride
    # the same backbone; the head's extra stride-4 input is the only difference
    backbone = {k: v.shape for k, v in teacher.state_dict().items() if not k.startswith("head.")}
    assert backbone == {k: v.shape for k, v in stride4.state_dict().items() if not k.startswith("head.")}
    assert count_params(stride4) == 2_493_928  # recipes/kd.yaml's teacher_head_stride_4


def test_the_dfl_variants_are_the_stride_4_networks_with_box_bins() -> None:
    # the architecture recipes/leads.yaml's lead_dfl rows train (the hybrid with model_kwargs)
    trained = create_detector("edgenavmamba_student_hybrid", use_ssm=False, head_stride=4, head_box_bins=16)
    student = create_detector("edgenavmamba_student_dfl")
    shapes = {k: v.shape for k, v in trained.state_dict().items()}
    assert {k: v.shape for k, v in student.state_dict().items()} == shapes
    assert count_params(student) == 738_420
    narrow = create_detector("edgenavmamba_student_dfl_narrow")  # lead_dfl_narrow's architecture
    as_trained = create_detector(
        "edgenavmamba_student_hybrid", use_ssm=False, head_stride=4, head_box_bins=16, dims=[32, 64, 128, 192]
    )
    assert {k: v.shape for k, v in narrow.state_dict().items()} == {
        k: v.shape for k, v in as_trained.state_dict().items()
    }
    assert count_params(narrow) == 581_492 < 645_000  # a quarter of the peer's 2.58M
    teacher = create_detector("edgenavmamba_teacher_dfl")
    assert (teacher.head.stride, teacher.head.box_bins) == (4, 16)
    as_trained = create_detector("edgenavmamba_teacher", head_stride=4, head_box_bins=16)  # kd.yaml's teacher_dfl
    assert count_params(teacher) == count_params(as_trained)


@pytest.mark.parametrize(("name", "paper_macs"), [("edgenavmamba_student", 0.15e9), ("edgenavmamba_teacher", 0.47e9)])
def test_macs_without_scan_within_20_percent_of_paper(name: str, paper_macs: float) -> None:
    profile = profile_model(create_detector(name), name, (224, 224))
    assert 0.8 * paper_macs <= profile.macs_no_scan <= 1.2 * paper_macs
    assert profile.macs_with_scan > profile.macs_no_scan


def test_unshared_has_three_extra_s6_weight_sets_per_liteSS2D() -> None:
    shared = create_detector("edgenavmamba_student")
    unshared = create_detector("edgenavmamba_student_unshared")
    pairs = list(
        zip(
            (m for m in shared.modules() if isinstance(m, LiteSS2D)),
            (m for m in unshared.modules() if isinstance(m, LiteSS2D)),
            strict=True,
        )
    )
    assert pairs
    for a, b in pairs:
        assert len(a.cores) == 1 and len(b.cores) == 4
        core_params = count_params(a.cores[0])
        assert all(count_params(core) == core_params for core in b.cores)
        assert count_params(b) - count_params(a) == 3 * core_params
    assert count_params(unshared) - count_params(shared) == sum(3 * count_params(a.cores[0]) for a, _ in pairs)
    images = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        assert unshared.eval()(images).shape == shared.eval()(images).shape


def test_nossm_has_no_ssm_parameters() -> None:
    model = create_detector("edgenavmamba_student_nossm")
    assert not any(isinstance(m, (LiteSS2D, S6Core)) for m in model.modules())
    assert not any("ssm" in n or "A_log" in n or "cores" in n for n, _ in model.named_parameters())


def test_use_ssm_per_stage_makes_conv_only_stages() -> None:
    model = create_detector("edgenavmamba_tiny", use_ssm=[False, True, True, True])
    ssm_per_stage = [sum(isinstance(m, LiteSS2D) for m in stage.modules()) for stage in model.stages]
    assert ssm_per_stage == [0, 1, 1, 1]  # tiny: one block per stage
    assert model(torch.randn(1, 3, 64, 64)).shape[-1] == 4 + 1 + 3
    student = create_detector("edgenavmamba_student", use_ssm=[[False, True], True, True, True])
    assert [block.ssm is None for block in student.stages[0].blocks] == [True, False]
    for bad in ([True, False], [1, 0, 1, 1], [[False, True], True, True, True]):  # tiny stages have one block
        with pytest.raises(ValueError, match="use_ssm"):
            create_detector("edgenavmamba_tiny", use_ssm=bad)


def test_strided_student_scans_a_quarter_of_the_tokens_with_the_same_weights() -> None:
    student, strided = create_detector("edgenavmamba_student"), create_detector("edgenavmamba_student_strided")
    assert count_params(strided) == count_params(student)
    strides = [m.scan_stride for m in strided.modules() if isinstance(m, LiteSS2D)]
    assert strides == [2] * 8 + [1] * 2  # stages 1-3 strided; the last map may be odd
    full, fast = profile_model(student, "student"), profile_model(strided, "strided")
    assert fast.macs_no_scan == full.macs_no_scan and fast.macs_with_scan < full.macs_with_scan
    with pytest.raises(ValueError, match="last stage"):
        create_detector("edgenavmamba_tiny", scan_strides=(2, 2, 2, 2))


def test_edge_student_swaps_norms_and_delta_activation_only() -> None:
    student, edge = create_detector("edgenavmamba_student"), create_detector("edgenavmamba_student_edge")
    assert count_params(edge) == count_params(student)
    # BatchNorm on the feature maps; LiteSS2D's output norm stays a per-token LayerNorm.
    assert not any(isinstance(m, LayerNorm2d) for m in edge.modules())
    lite = [m for m in edge.modules() if isinstance(m, LiteSS2D)]
    assert all(isinstance(m.out_norm, torch.nn.LayerNorm) for m in lite)
    assert isinstance(edge.patch_embed[-1], torch.nn.BatchNorm2d)
    cores = [m for m in edge.modules() if isinstance(m, S6Core)]
    assert cores and all(core.delta_activation == "elu_plus_one" for core in cores)
    # The delta bias starts at the activation's inverse of a step in [dt_min, dt_max], as Mamba's.
    for core in cores:
        steps = elu_plus_one(core.dt_proj.bias)
        assert (steps >= 1e-4 - 1e-9).all() and (steps <= 0.1 + 1e-6).all()


def test_elu_plus_one_is_positive_smooth_and_exponential_below_zero() -> None:
    x = torch.linspace(-20, 5, 1001, dtype=torch.float64, requires_grad=True)
    y = elu_plus_one(x)
    assert (y > 0).all()
    torch.testing.assert_close(y[x < 0], torch.exp(x[x < 0]))
    torch.testing.assert_close(y[x >= 0], x[x >= 0] + 1)
    (grad,) = torch.autograd.grad(y.sum(), x)
    assert (grad[1:] - grad[:-1]).abs().max() < 0.05  # no jump at 0: the slope is 1 from both sides


def test_unknown_norm_or_delta_activation_is_rejected() -> None:
    with pytest.raises(ValueError, match="unknown norm"):
        create_detector("edgenavmamba_tiny", norm_layer="groupnorm")
    with pytest.raises(ValueError, match="unknown delta activation"):
        create_detector("edgenavmamba_tiny", delta_activation="relu")


def test_relu_and_dense_head_change_only_the_conv_layers() -> None:
    model = create_detector("edgenavmamba_tiny", conv_act="relu", head_conv="dense", head_dim=8)
    # ReLU after every conv layer; LiteSS2D's gate before the scan stays SiLU.
    silu = [name for name, m in model.named_modules() if isinstance(m, torch.nn.SiLU)]
    assert silu and all(name.endswith("ssm.act") for name in silu)
    assert any(isinstance(m, torch.nn.ReLU) for m in model.patch_embed)
    blocks = [*model.head.fuse.modules(), *model.head.tower.modules()]
    head_convs = [m for m in blocks if isinstance(m, torch.nn.Conv2d)]
    assert head_convs and all(c.kernel_size == (3, 3) and c.groups == 1 and c.in_channels == 8 for c in head_convs)
    assert model(torch.randn(1, 3, 64, 64)).shape == (1, 8 * 8, 4 + 1 + 3)
    with pytest.raises(ValueError, match="unknown conv activation"):
        create_detector("edgenavmamba_tiny", conv_act="gelu")
    with pytest.raises(ValueError, match="unknown head conv"):
        create_detector("edgenavmamba_tiny", head_conv="deformable")


def test_the_anchor_shift_starts_as_the_plain_head_and_draws_a_sliver_no_cell_centre_holds() -> None:
    torch.manual_seed(0)
    plain = create_detector("edgenavmamba_tiny").eval()
    shifted = create_detector("edgenavmamba_tiny", head_anchor_shift=True).eval()
    state = shifted.state_dict()
    for name, value in plain.state_dict().items():
        state[name] = value if value.shape == state[name].shape else torch.cat([value, state[name][len(value) :]])
    shifted.load_state_dict(state)
    images = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        torch.testing.assert_close(shifted(images), plain(images))  # zero shift at initialisation

    # A sliver 4 px wide midway between the cell centres at x = 12 and 20 (stride 8), as the frame
    # cuts a box: the plain head's cells can at best draw [12, 18] or [14, 20] (IoU 0.67).
    sliver = torch.tensor([[14.0, 0.0, 18.0, 40.0]]) / 64
    ious = {}
    for head in (plain.head, shifted.head):
        raw = torch.zeros(1, head.predict.out_channels, 8, 8, requires_grad=True)
        optimizer = torch.optim.Adam([raw], lr=0.05)
        for _ in range(400):  # the best box the cell at x = 12, y = 20 can draw
            box = head.decode(raw, (64, 64))[0, 2 * 8 + 1, :4]
            loss = (box - sliver[0]).abs().sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        ious[head.anchor_shift] = box_iou(box.detach()[None], sliver).item()
    assert ious[True] > 0.95 and ious[False] < 0.7


def test_a_stride_4_head_draws_the_sliver_the_stride_8_cells_cannot() -> None:
    torch.manual_seed(0)
    coarse = create_detector("edgenavmamba_tiny").eval()
    fine = create_detector("edgenavmamba_tiny", head_stride=4).eval()
    assert fine(torch.randn(1, 3, 64, 64)).shape == (1, 16 * 16, 4 + 1 + 3)
    with pytest.raises(ValueError, match="head stride must be one of"):
        create_detector("edgenavmamba_tiny", head_stride=2)
    # A sliver 2 px wide, as the frame cuts a box: it holds the stride-4 centre at x = 14 (cell 3
    # of its row) but no stride-8 centre (12, 20), whose cells draw at best [12, 15] (IoU 0.67).
    sliver = torch.tensor([[13.0, 0.0, 15.0, 40.0]]) / 64
    ious = {}
    for head, cell in ((coarse.head, 2 * 8 + 1), (fine.head, 4 * 16 + 3)):
        side = 64 // head.stride
        raw = torch.zeros(1, head.predict.out_channels, side, side, requires_grad=True)
        optimizer = torch.optim.Adam([raw], lr=0.05)
        for _ in range(400):
            box = head.decode(raw, (64, 64))[0, cell, :4]
            loss = (box - sliver[0]).abs().sum()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        ious[head.stride] = box_iou(box.detach()[None], sliver).item()
    assert ious[4] > 0.95 and ious[8] < 0.7


def test_the_edge_variant_loads_the_shipped_edge_student() -> None:
    from edgenavmamba.training.module import load_checkpoint_file
    from edgenavmamba.weights import EDGE_STUDENT, EDGE_STUDENT_CKPT

    state = load_checkpoint_file(EDGE_STUDENT_CKPT)["state_dict"]
    weights = {k.removeprefix("model."): v for k, v in state.items() if k.startswith("model.")}
    model = create_detector(EDGE_STUDENT)
    model.load_state_dict(weights)  # strict: the registered variant is the shipped architecture
    assert count_params(model) == sum(
        v.numel() for k, v in weights.items() if "running" not in k and "num_batches" not in k
    )


def test_d_state_is_a_constructor_knob() -> None:
    model = create_detector("edgenavmamba_tiny", d_state=4)
    cores = [m for m in model.modules() if isinstance(m, S6Core)]
    assert cores and all(core.A_log.shape[-1] == 4 for core in cores)


EDGE_KNOBS = {"scan_strides": (2, 2, 2, 1), "norm_layer": "batchnorm", "delta_activation": "elu_plus_one"}


@pytest.mark.parametrize("kwargs", [{}, EDGE_KNOBS], ids=["paper", "edge"])
def test_scan_backends_agree_inside_the_model(kwargs: dict) -> None:
    torch.manual_seed(0)
    model = create_detector("edgenavmamba_tiny", d_state=2, **kwargs).eval()
    images = torch.randn(1, 3, 64, 64)
    with torch.no_grad():
        outputs = {}
        for backend in ("fused", "chunked", "loop"):
            model.set_scan_backend(backend)
            outputs[backend] = model(images)
    torch.testing.assert_close(outputs["fused"], outputs["loop"], rtol=1e-5, atol=1e-5)
    torch.testing.assert_close(outputs["chunked"], outputs["loop"], rtol=1e-5, atol=1e-5)


def test_training_step_gives_finite_gradients() -> None:
    model = create_detector("edgenavmamba_tiny").train()
    model(torch.randn(2, 3, 64, 64)).square().mean().backward()
    grads = [p.grad for p in model.parameters() if p.requires_grad]
    assert all(g is not None and torch.isfinite(g).all() for g in grads)


@pytest.mark.parametrize("shape", [(1, 1, 224, 224), (1, 3, 100, 224), (3, 224, 224)])
def test_wrong_input_shape_names_the_expected_shape(shape: tuple[int, ...]) -> None:
    model = create_detector("edgenavmamba_tiny")
    with pytest.raises(InputShapeError, match=r"expected images of shape \(batch, 3, H, W\).*multiples of 32"):
        model(torch.randn(shape))


def test_unknown_model_lists_the_registered_names() -> None:
    with pytest.raises(UnknownModelError, match=r"registered models: .*edgenavmamba_student"):
        create_detector("edgenavmamba_huge")
