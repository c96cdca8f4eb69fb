"""Headless rendering for MiniWorld.

MiniWorld's documented ``PYOPENGL_PLATFORM=egl`` fails here with ``NoSuchDisplayException``;
pyglet's own headless mode (Mesa EGL) works. It must be switched on before pyglet opens a display,
that is before ``import miniworld``. ``PYGLET_HEADLESS`` goes into the environment too, so that
worker processes inherit it. Set ``PYGLET_HEADLESS=False`` to render into a window instead.

Triton (pulled in by ``torch._dynamo``, which torchvision imports) segfaults when it loads after
Mesa's GL driver: both carry LLVM. So triton, where installed, is loaded first.
"""

from __future__ import annotations

import contextlib
import os

_FALSE = {"0", "false", "no", "off"}


def configure_headless() -> bool:
    """Turn pyglet's headless mode on unless ``PYGLET_HEADLESS`` says otherwise; return whether it is on."""
    os.environ.setdefault("PYGLET_HEADLESS", "True")
    headless = os.environ["PYGLET_HEADLESS"].strip().lower() not in _FALSE
    with contextlib.suppress(ImportError):
        import triton  # noqa: F401  (before Mesa's LLVM, see above)
    import pyglet

    pyglet.options["headless"] = headless
    return headless
