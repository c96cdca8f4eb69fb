"""benchmarks/ship_weights.py: a checkpoint ships as the registered variant its card names."""

import importlib.util
from pathlib import Path

import pytest
import torch

from edgenavmamba.training.callbacks import save_weights_checkpoint
from edgenavmamba.training.module import CheckpointError, DetectorModule
from edgenavmamba.weights import EDGE_STUDENT

ROOT = Path(__file__).resolve().parent.parent
spec = importlib.util.spec_from_file_location("ship_weights", ROOT / "benchmarks" / "ship_weights.py")
SHIP = importlib.util.module_from_spec(spec)
spec.loader.exec_module(SHIP)


def _checkpoint(tmp_path: Path, model: str, model_kwargs: dict) -> tuple[Path, DetectorModule]:
    torch.manual_seed(0)
    module = DetectorModule(model=model, model_kwargs=model_kwargs).eval()
    return save_weights_checkpoint(module, tmp_path / "trained.ckpt", {}), module


@pytest.mark.parametrize(
    ("trained_as", "model_kwargs", "ships_as"),
    [
        # how recipes/leads.yaml trained the edge student: the hybrid's config with three model_kwargs
        ("edgenavmamba_student_hybrid", {"use_ssm": False, "head_stride": 4, "head_box_bins": 16}, EDGE_STUDENT),
        # recipes/kd.yaml's teacher_head_stride_4
        ("edgenavmamba_teacher", {"head_stride": 4}, SHIP.SHIPPED_AS["teacher_stride4"][0]),
        # recipes/kd.yaml's teacher_dfl
        ("edgenavmamba_teacher", {"head_stride": 4, "head_box_bins": 16}, SHIP.SHIPPED_AS["teacher_dfl"][0]),
    ],
)
def test_a_checkpoint_trained_with_kwargs_ships_as_the_variant_they_spell(
    tmp_path: Path, trained_as: str, model_kwargs: dict, ships_as: str
) -> None:
    path, trained = _checkpoint(tmp_path, trained_as, model_kwargs)
    shipped = SHIP.as_variant(path, ships_as)
    assert shipped.hparams.model == ships_as and shipped.hparams.model_kwargs == {}
    image = torch.randn(1, 3, 224, 224, generator=torch.Generator().manual_seed(0))
    with torch.no_grad():
        torch.testing.assert_close(shipped.model(image), trained.model(image), rtol=0, atol=0)


def test_a_checkpoint_of_another_architecture_is_refused(tmp_path: Path) -> None:
    path, _ = _checkpoint(tmp_path, "edgenavmamba_student_hybrid", {})
    with pytest.raises(CheckpointError, match=f"trained.ckpt: its weights .* do not fit {EDGE_STUDENT}"):
        SHIP.as_variant(path, EDGE_STUDENT)
