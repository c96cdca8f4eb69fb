"""The EdgeNavMamba detector zoo: plain torch modules, registered in timm's model registry.

>>> import timm, edgenavmamba
>>> model = timm.create_model("edgenavmamba_student")
"""

from __future__ import annotations

import timm
from torch import nn

from edgenavmamba.errors import UnknownModelError
from edgenavmamba.models.edgenavmamba import DEFAULT_D_STATE, EdgeNavMamba, LiteConvSSMBlock, LiteSS2D, S6Core
from edgenavmamba.models.selective_scan import SCAN_BACKENDS, selective_scan

__all__ = [
    "DEFAULT_D_STATE",
    "SCAN_BACKENDS",
    "EdgeNavMamba",
    "LiteConvSSMBlock",
    "LiteSS2D",
    "S6Core",
    "create_detector",
    "list_detectors",
    "selective_scan",
]


def list_detectors() -> list[str]:
    """Names of the registered EdgeNavMamba variants."""
    return timm.list_models("edgenavmamba_*")


def create_detector(name: str, **kwargs) -> EdgeNavMamba:
    """Build a registered variant by name; unknown names get an error listing the known ones."""
    if name not in list_detectors():
        raise UnknownModelError(f"unknown model {name!r}; registered models: {', '.join(list_detectors())}")
    model: nn.Module = timm.create_model(name, **kwargs)
    return model  # type: ignore[return-value]
