"""MiniWorld environments: box rooms for the detection dataset and for goal navigation.

Importing this package switches pyglet to headless rendering (before MiniWorld is imported),
adds the black box colour MiniWorld lacks and installs a fast texture loader. The envs know
nothing of training or of a particular detector.
"""

from edgenavmamba.envs.headless import configure_headless

configure_headless()

from edgenavmamba.envs.scene import CLASS_NAMES, BoxRoomEnv, BoxSpec, SceneSpec  # noqa: E402
from edgenavmamba.envs.textures import install_fast_texture_loader  # noqa: E402

install_fast_texture_loader()

__all__ = ["CLASS_NAMES", "BoxRoomEnv", "BoxSpec", "SceneSpec", "configure_headless"]
