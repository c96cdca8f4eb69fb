"""Checkpoints load with ``weights_only``: tensors and plain values, never pickled code."""

from pathlib import Path

import pytest
import torch

from edgenavmamba.ablate import _load_checkpoint
from edgenavmamba.cli import main
from edgenavmamba.training import DetectorModule, load_detector_checkpoint
from edgenavmamba.training.module import CheckpointError, load_checkpoint_file


class WritesAFile:
    """Unpickling this creates ``target``: the payload of a hostile checkpoint."""

    def __init__(self, target: Path) -> None:
        self.target = target

    def __reduce__(self) -> tuple:
        return (open, (str(self.target), "w"))


def save(path: Path, **extra: object) -> Path:
    module = DetectorModule(model="edgenavmamba_tiny")
    torch.save({"state_dict": module.state_dict(), "hyper_parameters": dict(module.hparams), "epoch": 0, **extra}, path)
    return path


def test_a_checkpoint_with_a_pickled_object_is_refused_and_its_payload_never_runs(tmp_path: Path, capsys) -> None:
    target = tmp_path / "written_by_the_payload"
    evil = save(tmp_path / "evil.ckpt", callbacks={"x": WritesAFile(target)})
    with pytest.raises(CheckpointError, match=r"evil\.ckpt: refused to unpickle"):
        load_detector_checkpoint(evil)
    with pytest.raises(CheckpointError, match="refused to unpickle"):  # edgenav ablate's resume check
        _load_checkpoint(evil)
    assert main(["export", "--weights", str(evil), "--out", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(evil) in err and "only tensors and plain values" in err
    assert not target.exists() and not (tmp_path / "x.onnx").exists()


def test_checkpoints_with_paths_in_their_hyperparameters_still_load(tmp_path: Path) -> None:
    # A fit from Python with YoloDataModule(data=Path(...)) saves the Path in the checkpoint.
    ckpt = save(tmp_path / "paths.ckpt", datamodule_hyper_parameters={"data": tmp_path / "shapes"})
    assert load_checkpoint_file(ckpt)["datamodule_hyper_parameters"]["data"] == tmp_path / "shapes"
    assert isinstance(load_detector_checkpoint(ckpt), DetectorModule)
    assert _load_checkpoint(ckpt)["epoch"] == 0
