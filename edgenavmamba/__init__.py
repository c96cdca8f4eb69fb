"""EdgeNavMamba: Mamba object detection and box-state PPO navigation for edge robots.

Importing the package registers the detector variants with timm, so that
``import edgenavmamba; timm.create_model("edgenavmamba_student")`` works. The deployment runtime
(``edgenavmamba.edge``) is installed without torch; there the registration is skipped.
"""

from importlib.util import find_spec

__version__ = "0.1.0"

if find_spec("torch") is not None and find_spec("timm") is not None:
    from edgenavmamba import models  # noqa: F401  (registers the variants)
