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

# Gymnasium 1.x has no entry-point plugins: registering here makes
# gym.make("edgenavmamba.envs:EdgeNav/ThreeBoxes-v0") work (gymnasium imports this module first).
import gymnasium  # noqa: E402

for _name, _scenario in (("OneBox", "one_box"), ("TwoBoxes", "two_boxes"), ("ThreeBoxes", "three_boxes")):
    if f"EdgeNav/{_name}-v0" not in gymnasium.registry:
        gymnasium.register(
            f"EdgeNav/{_name}-v0",
            entry_point="edgenavmamba.envs.navigation:make_goal_env",
            kwargs={"scenario": _scenario},
        )
