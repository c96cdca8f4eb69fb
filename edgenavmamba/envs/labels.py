"""Exact boxes of the *visible* part of each box in the agent's view.

Two independent methods:

* :func:`visible_boxes` (the labeller) renders an instance-ID pass: lighting, textures and
  multisampling off, the room in white and box ``i`` in the flat colour ``(0, 0, i + 1)``. The
  tight box around each ID's pixels is the box of its visible part; occluded and off-screen parts
  have no pixels. One extra render per frame.
* :func:`visible_boxes_by_projection` (the check) projects points sampled on each box's faces with
  the camera's own matrices (``gluPerspective`` / ``gluLookAt`` redone in numpy) and keeps those
  that pass a depth test against :meth:`render_depth`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from miniworld.opengl import FrameBuffer
from pyglet.gl import (
    GL_COLOR_BUFFER_BIT,
    GL_DEPTH_BUFFER_BIT,
    GL_FLAT,
    GL_LIGHTING,
    GL_MODELVIEW,
    GL_MULTISAMPLE,
    GL_PROJECTION,
    GL_TEXTURE_2D,
    glClear,
    glClearColor,
    glClearDepth,
    glDisable,
    glLoadIdentity,
    glMatrixMode,
    glShadeModel,
    gluLookAt,
    gluPerspective,
)

from edgenavmamba.envs.scene import BoxRoomEnv, box_to_world

Z_NEAR, Z_FAR = 0.04, 100.0
#: Default minimum visible size: fewer pixels, or a side shorter than this, and the box is dropped.
MIN_VISIBLE_PIXELS = 12
MIN_VISIBLE_SIDE = 3


@dataclass(frozen=True)
class VisibleBox:
    """The visible part of one box, in pixels: ``x1, y1`` inclusive, ``x2, y2`` exclusive."""

    index: int  # position in env.boxes
    class_id: int
    x1: int
    y1: int
    x2: int
    y2: int
    pixels: int

    def normalized_xyxy(self, width: int, height: int) -> tuple[float, float, float, float]:
        return self.x1 / width, self.y1 / height, self.x2 / width, self.y2 / height


def render_instance_ids(env: BoxRoomEnv) -> np.ndarray:
    """``(H, W)`` int array: the index in ``env.boxes`` seen at each pixel, -1 for anything else."""
    height, width = env.obs_fb.height, env.obs_fb.width
    if getattr(env, "_id_fb", None) is None or env._id_fb.width != width:
        env._id_fb = FrameBuffer(width, height, 1)
    fb = env._id_fb
    env.shadow_window.switch_to()
    fb.bind()
    glDisable(GL_MULTISAMPLE)
    glClearColor(0.0, 0.0, 0.0, 1.0)
    glClearDepth(1.0)
    glClear(GL_COLOR_BUFFER_BIT | GL_DEPTH_BUFFER_BIT)
    _set_camera(env, width, height)
    glDisable(GL_LIGHTING)
    glDisable(GL_TEXTURE_2D)
    glShadeModel(GL_FLAT)
    for room in env.rooms:
        room._render()  # textures off: flat white
    colours = [box.color_vec for box in env.boxes]
    try:
        for i, box in enumerate(env.boxes):
            box.color_vec = np.array([0.0, 0.0, (i + 1) / 255.0])
            box.render()
    finally:
        for box, colour in zip(env.boxes, colours, strict=True):
            box.color_vec = colour
    image = fb.resolve()
    ids = image[..., 2].astype(np.int64) - 1
    ids[(image[..., 0] != 0) | (image[..., 1] != 0) | (ids >= len(env.boxes))] = -1
    return ids


def _set_camera(env: BoxRoomEnv, width: int, height: int) -> None:
    glMatrixMode(GL_PROJECTION)
    glLoadIdentity()
    gluPerspective(env.agent.cam_fov_y, width / float(height), Z_NEAR, Z_FAR)
    glMatrixMode(GL_MODELVIEW)
    glLoadIdentity()
    eye = env.agent.cam_pos
    gluLookAt(*eye, *(eye + env.agent.cam_dir), 0.0, 1.0, 0.0)


def boxes_from_ids(
    ids: np.ndarray,
    class_ids: list[int],
    min_pixels: int = MIN_VISIBLE_PIXELS,
    min_side: int = MIN_VISIBLE_SIDE,
) -> list[VisibleBox]:
    """Tight pixel boxes per instance; instances below the minimum visible size are dropped."""
    found = []
    for index, class_id in enumerate(class_ids):
        ys, xs = np.nonzero(ids == index)
        if len(xs) < min_pixels:
            continue
        box = VisibleBox(index, class_id, int(xs.min()), int(ys.min()), int(xs.max()) + 1, int(ys.max()) + 1, len(xs))
        if box.x2 - box.x1 >= min_side and box.y2 - box.y1 >= min_side:
            found.append(box)
    return found


def visible_boxes(
    env: BoxRoomEnv, min_pixels: int = MIN_VISIBLE_PIXELS, min_side: int = MIN_VISIBLE_SIDE
) -> list[VisibleBox]:
    """The visible part of every box in the current view, by instance-ID rendering."""
    return boxes_from_ids(render_instance_ids(env), [b.class_id for b in env.boxes], min_pixels, min_side)


# --------------------------------------------------------------------------------------------
# The independent check: projection and depth test
# --------------------------------------------------------------------------------------------
def camera_matrices(env: BoxRoomEnv, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """``(view, projection)`` 4x4 matrices equal to MiniWorld's ``gluLookAt`` / ``gluPerspective``."""
    eye = np.asarray(env.agent.cam_pos, dtype=float)
    forward = np.asarray(env.agent.cam_dir, dtype=float)
    forward = forward / np.linalg.norm(forward)
    side = np.cross(forward, [0.0, 1.0, 0.0])
    side /= np.linalg.norm(side)
    up = np.cross(side, forward)
    view = np.eye(4)
    view[0, :3], view[1, :3], view[2, :3] = side, up, -forward
    view[:3, 3] = -view[:3, :3] @ eye
    f = 1.0 / math.tan(math.radians(env.agent.cam_fov_y) / 2)
    projection = np.zeros((4, 4))
    projection[0, 0] = f / (width / height)
    projection[1, 1] = f
    projection[2, 2] = (Z_FAR + Z_NEAR) / (Z_NEAR - Z_FAR)
    projection[2, 3] = 2 * Z_FAR * Z_NEAR / (Z_NEAR - Z_FAR)
    projection[3, 2] = -1.0
    return view, projection


def project(points: np.ndarray, view: np.ndarray, projection: np.ndarray, width: int, height: int):
    """World points -> pixel ``(u, v)`` (top row first), eye depth, and whether inside the frustum."""
    homogeneous = np.concatenate([points, np.ones((len(points), 1))], axis=1)
    eye = homogeneous @ view.T
    clip = eye @ projection.T
    depth = -eye[:, 2]
    w = np.where(np.abs(clip[:, 3]) < 1e-9, 1e-9, clip[:, 3])
    ndc = clip[:, :3] / w[:, None]
    u = (ndc[:, 0] + 1) / 2 * width
    v = (1 - ndc[:, 1]) / 2 * height
    inside = (depth > Z_NEAR) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return u, v, depth, inside


def face_samples(size: tuple[float, float, float], per_side: int) -> np.ndarray:
    """Points on a grid over the six faces of a box of ``size`` (box-local, base at y = 0)."""
    sx, sy, sz = size
    t = (np.arange(per_side) + 0.5) / per_side
    a, b = (g.reshape(-1) for g in np.meshgrid(t, t))
    faces = []
    for axis in range(3):
        for sign in (0.0, 1.0):
            p = np.zeros((len(a), 3))
            others = [i for i in range(3) if i != axis]
            p[:, axis] = sign
            p[:, others[0]], p[:, others[1]] = a, b
            faces.append(p)
    unit = np.concatenate(faces)
    return np.stack([(unit[:, 0] - 0.5) * sx, unit[:, 1] * sy, (unit[:, 2] - 0.5) * sz], axis=1)


def visible_boxes_by_projection(
    env: BoxRoomEnv, depth_map: np.ndarray, per_side: int = 48, min_points: int = 4
) -> list[VisibleBox]:
    """Visible boxes from face samples that pass the depth test against ``depth_map`` ``(H, W)``."""
    height, width = depth_map.shape[:2]
    view, projection = camera_matrices(env, width, height)
    found = []
    for index, box in enumerate(env.boxes):
        points = box_to_world(face_samples(tuple(box.size), per_side), box)
        u, v, depth, inside = project(points, view, projection, width, height)
        u, v, depth = u[inside], v[inside], depth[inside]
        seen = depth_map[v.astype(int), u.astype(int)].reshape(-1)
        # 16-bit depth buffer: resolution ~ z^2 / (near * 65535); faces at grazing angles vary in a pixel.
        visible = depth <= seen + 0.01 + 0.03 * depth + 0.0005 * depth**2
        if visible.sum() < min_points:
            continue
        u, v = u[visible], v[visible]
        # Pixel-centre rule, as the rasteriser: pixel k is covered if k + 0.5 lies inside.
        x1, y1 = int(np.ceil(u.min() - 0.5)), int(np.ceil(v.min() - 0.5))
        x2, y2 = int(np.floor(u.max() + 0.5)), int(np.floor(v.max() + 0.5))
        if x2 > x1 and y2 > y1:
            found.append(VisibleBox(index, box.class_id, x1, y1, x2, y2, int(visible.sum())))
    return found
