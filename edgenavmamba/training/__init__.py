"""Training: LightningModules for the detectors and the distilled student, losses and callbacks."""

from edgenavmamba.training.module import DetectorModule, DistillationModule, load_detector_checkpoint

__all__ = ["DetectorModule", "DistillationModule", "load_detector_checkpoint"]
