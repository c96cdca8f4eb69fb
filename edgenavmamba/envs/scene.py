"""A rectangular MiniWorld room holding red, blue and black boxes.

:class:`BoxRoomEnv` builds its world from a :class:`SceneSpec`: either a fixed one (tests, known
poses) or one drawn per reset by a sampler from the env's own seeded generator, so the same seed
gives the same scene. The dataset generator and the navigation env both stand on it.

MiniWorld conventions: the floor is the x-z plane, y is up; an entity with yaw ``dir`` faces
``(cos dir, 0, -sin dir)``. Images come out top row first.
"""

from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
from miniworld.entity import COLORS, Box
from miniworld.miniworld import MiniWorldEnv
from miniworld.params import DEFAULT_PARAMS

from edgenavmamba.edge.state import CLASS_NAMES  # ("red", "blue", "black"), shared with the edge runtime

# MiniWorld has no black. Not pure black: the boxes keep visible shading on their faces.
BLACK = np.array([0.06, 0.06, 0.06])
COLORS.setdefault("black", BLACK)

# Textures without strong red, blue or black (brick, lava, water and the black-and-white floor tiles
# would teach the detector the wrong colours). Names are MiniWorld's, without the _N suffix.
FLOOR_TEXTURES = (
    "asphalt", "cardboard", "concrete", "concrete_tiles", "grass", "marble", "rock", "wood", "wood_planks",
)  # fmt: skip
WALL_TEXTURES = (
    "cardboard", "cinder_blocks", "concrete", "drywall", "marble", "stucco", "white", "wood", "wood_planks",
)  # fmt: skip
CEILING_TEXTURES = ("ceiling_tile_noborder", "ceiling_tiles", "concrete", "concrete_tiles", "drywall", "white")


@dataclass
class BoxSpec:
    """One box: class index into :data:`CLASS_NAMES`, size (x, y, z) in metres, optional pose."""

    class_id: int
    size: tuple[float, float, float] = (0.8, 0.8, 0.8)
    pos: tuple[float, float] | None = None  # (x, z) on the floor; None: a random free spot
    yaw: float | None = None  # radians; None: random


@dataclass
class AgentView:
    """Place the agent to look at box ``target`` from ``distance`` metres, turned by ``offset`` radians."""

    target: int
    distance: float
    offset: float


@dataclass
class SceneSpec:
    """Everything that defines one scene."""

    room: tuple[float, float] = (8.0, 8.0)  # (width along x, depth along z) in metres
    floor_tex: str = "concrete"
    wall_tex: str = "drywall"
    ceil_tex: str = "ceiling_tiles"
    boxes: list[BoxSpec] = field(default_factory=list)
    agent_pos: tuple[float, float] | None = None  # (x, z); None: see ``view``
    agent_yaw: float | None = None
    view: AgentView | None = None  # used when agent_pos is None; None: a random free pose


def randomization_params():
    """MiniWorld's domain-randomization ranges, with wider camera ranges (robots differ)."""
    params = DEFAULT_PARAMS.copy()
    # MiniWorld's +-0.2 per channel turns black into navy or green: keep the class colours.
    params.set("obj_color_bias", [0, 0, 0], [-0.04, -0.04, -0.04], [0.04, 0.04, 0.04])
    params.set("light_color", [0.7, 0.7, 0.7], [0.55, 0.55, 0.55], [0.8, 0.8, 0.8])
    params.set("cam_pitch", 0, -8, 5)
    params.set("cam_fov_y", 60, 50, 70)
    params.set("cam_height", 1.5, 1.2, 1.6)
    return params


class BoxRoomEnv(MiniWorldEnv):
    """A MiniWorld room with boxes, built from a fixed :class:`SceneSpec` or a per-reset sampler.

    Several envs can live in one process: MiniWorld compiles every env's static scene into GL
    display list 1, so that two envs would render each other's rooms; this env recompiles the list
    whenever it renders after another env did.

    Args:
        image_size: ``(width, height)`` of the rendered observation.
        scene: a fixed scene, used on every reset.
        scene_sampler: draws a scene from the env's seeded generator on every reset.
        domain_rand: MiniWorld's domain randomization (light, sky, box colour bias, camera).
        max_episode_steps: MiniWorld's step limit.
    """

    def __init__(
        self,
        image_size: tuple[int, int] = (224, 224),
        scene: SceneSpec | None = None,
        scene_sampler: Callable[[np.random.Generator], SceneSpec] | None = None,
        domain_rand: bool = False,
        max_episode_steps: int = 1500,
    ) -> None:
        # MiniWorldEnv.__init__ calls reset(), which needs these.
        self.scene = scene
        self.scene_sampler = scene_sampler
        self.scene_spec: SceneSpec | None = None
        self.boxes: list[Box] = []
        with contextlib.redirect_stdout(io.StringIO()):  # MiniWorld prints its MSAA fallback
            super().__init__(
                max_episode_steps=max_episode_steps,
                obs_width=image_size[0],
                obs_height=image_size[1],
                window_width=256,  # the top view (videos); MiniWorld's 800x600 costs memory per env
                window_height=256,
                params=randomization_params(),
                domain_rand=domain_rand,
            )

    _compiled_for: BoxRoomEnv | None = None  # whose scene display list 1 holds now

    def _render_static(self) -> None:
        super()._render_static()
        BoxRoomEnv._compiled_for = self

    def _render_world(self, frame_buffer, render_agent):
        if BoxRoomEnv._compiled_for is not self:
            self._render_static()
        return super()._render_world(frame_buffer, render_agent)

    def _gen_world(self) -> None:
        if self.scene is not None:
            spec = self.scene
        elif self.scene_sampler is not None:
            spec = self.scene_sampler(self.np_random)
        else:
            spec = SceneSpec(boxes=[BoxSpec(i) for i in range(len(CLASS_NAMES))])
        self.scene_spec = spec
        width, depth = spec.room
        self.add_rect_room(0, width, 0, depth, floor_tex=spec.floor_tex, wall_tex=spec.wall_tex, ceil_tex=spec.ceil_tex)
        self.boxes = []
        for box_spec in spec.boxes:
            box = Box(color=CLASS_NAMES[box_spec.class_id], size=np.asarray(box_spec.size, dtype=float))
            box.class_id = box_spec.class_id
            pos = None if box_spec.pos is None else np.array([box_spec.pos[0], 0.0, box_spec.pos[1]])
            self.place_entity(box, pos=pos, dir=box_spec.yaw)
            self.boxes.append(box)
        self._place_agent(spec)

    def _place_agent(self, spec: SceneSpec) -> None:
        if len(self.wall_segs) == 0:
            self._gen_static_data()  # collision data, which place_entity would build on first use
        if spec.agent_pos is not None:
            pos = np.array([spec.agent_pos[0], 0.0, spec.agent_pos[1]])
            if not self.intersect(self.agent, pos, self.agent.radius):
                self.place_agent(pos=pos, dir=spec.agent_yaw)
                return
        if spec.view is not None and spec.view.target < len(self.boxes):
            target = self.boxes[spec.view.target]
            for _ in range(50):
                bearing = self.np_random.uniform(-math.pi, math.pi)
                pos = target.pos - spec.view.distance * np.array([math.cos(bearing), 0.0, -math.sin(bearing)])
                if self._inside_room(pos, self.agent.radius) and not self.intersect(self.agent, pos, self.agent.radius):
                    self.place_agent(pos=pos, dir=bearing + spec.view.offset)
                    return
        self.place_agent(dir=spec.agent_yaw)

    def _inside_room(self, pos: np.ndarray, margin: float) -> bool:
        room = self.rooms[0]
        inside_x = room.min_x + margin <= pos[0] <= room.max_x - margin
        return inside_x and room.min_z + margin <= pos[2] <= room.max_z - margin


def box_to_world(points: np.ndarray, box: Box) -> np.ndarray:
    """Box-local points to world coordinates (MiniWorld's ``glRotatef(yaw, 0, 1, 0)`` then translate)."""
    c, s = math.cos(box.dir), math.sin(box.dir)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    rotated = np.stack([c * x + s * z, y, -s * x + c * z], axis=1)
    return rotated + np.asarray(box.pos)


def sample_box_sizes(rng: np.random.Generator, count: int, low: float = 0.35, high: float = 1.1) -> list:
    """Near-cubic boxes: a base side, each axis within 25% of it."""
    sizes = []
    for _ in range(count):
        side = rng.uniform(low, high)
        sizes.append(tuple(float(side * rng.uniform(0.75, 1.25)) for _ in range(3)))
    return sizes


def choose(rng: np.random.Generator, options: Sequence[str]) -> str:
    return options[int(rng.integers(len(options)))]
