"""EdgeNavMamba: Mamba object detection and box-state PPO navigation for edge robots.

The detector variants are registered with timm as soon as timm is imported, so that
``import edgenavmamba; timm.create_model("edgenavmamba_student")`` works whichever of the two is
imported first. Importing the package itself never imports torch or timm: the deployment runtime
(:mod:`edgenavmamba.edge`, ``edgenav run``) runs with onnxruntime, numpy and OpenCV only.
"""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys

__version__ = "0.1.0"


def _register_variants() -> None:
    import edgenavmamba.models  # noqa: F401  (registers the variants with timm)


class _RegisterWhenTimmLoads(importlib.abc.MetaPathFinder):
    """A one-shot import hook: once ``timm`` has been imported, import :mod:`edgenavmamba.models`."""

    def find_spec(self, name, path=None, target=None):
        if name != "timm":
            return None
        # Look the real spec up with this hook out of the way; it stays installed until timm has
        # actually been executed (a bare find_spec("timm") probe must not disarm it).
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec("timm")
        finally:
            sys.meta_path.insert(0, self)
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        loader_exec = spec.loader.exec_module
        finder = self

        def exec_module(module) -> None:
            loader_exec(module)
            if finder in sys.meta_path:
                sys.meta_path.remove(finder)
            if "edgenavmamba.models" not in sys.modules:
                _register_variants()

        spec.loader.exec_module = exec_module  # type: ignore[method-assign]
        return spec


if isinstance(sys.modules.get("timm"), type(sys)):
    _register_variants()
elif not any(isinstance(finder, _RegisterWhenTimmLoads) for finder in sys.meta_path):
    sys.meta_path.insert(0, _RegisterWhenTimmLoads())
