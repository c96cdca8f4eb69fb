"""Labels are the visible part of each box: checked on real MiniWorld renders of known scenes.

The labeller (instance-ID render) is compared with an independent method (projection of face
samples with the camera matrices, then a depth test against MiniWorld's depth map).
"""

import math

import numpy as np
import pytest

from edgenavmamba.envs import BoxRoomEnv, BoxSpec, SceneSpec
from edgenavmamba.envs.labels import (
    camera_matrices,
    face_samples,
    project,
    visible_boxes,
    visible_boxes_by_projection,
)
from edgenavmamba.envs.scene import box_to_world

WIDTH, HEIGHT = 160, 120


@pytest.fixture(scope="module")
def env():
    # One env for the whole module: MiniWorld envs in one process share GL display list 1.
    env = BoxRoomEnv(image_size=(WIDTH, HEIGHT))
    yield env
    env.close()


def render(env: BoxRoomEnv, spec: SceneSpec):
    env.scene = spec
    env.reset(seed=0)
    labels = {b.index: b for b in visible_boxes(env)}
    checks = {b.index: b for b in visible_boxes_by_projection(env, env.render_depth()[..., 0])}
    return labels, checks


def iou(a, b) -> float:
    ix = max(0, min(a.x2, b.x2) - max(a.x1, b.x1))
    iy = max(0, min(a.y2, b.y2) - max(a.y1, b.y1))
    inter = ix * iy
    area = lambda r: (r.x2 - r.x1) * (r.y2 - r.y1)  # noqa: E731
    return inter / (area(a) + area(b) - inter)


def full_projection(env: BoxRoomEnv, index: int) -> tuple[float, float, float, float]:
    """The box's whole silhouette, ignoring occlusion."""
    view, projection = camera_matrices(env, WIDTH, HEIGHT)
    points = box_to_world(face_samples(tuple(env.boxes[index].size), 24), env.boxes[index])
    u, v, _, inside = project(points, view, projection, WIDTH, HEIGHT)
    return u[inside].min(), v[inside].min(), u[inside].max(), v[inside].max()


def assert_methods_agree(labels: dict, checks: dict) -> None:
    assert labels.keys() == checks.keys()
    for index, label in labels.items():
        assert iou(label, checks[index]) >= 0.9, (label, checks[index])


def test_box_in_plain_view(env) -> None:
    spec = SceneSpec(boxes=[BoxSpec(0, pos=(4.0, 4.0), yaw=0.4)], agent_pos=(1.0, 4.0), agent_yaw=0.0)
    labels, checks = render(env, spec)
    assert set(labels) == {0} and labels[0].class_id == 0
    assert_methods_agree(labels, checks)


def test_occluded_box_is_labelled_by_its_visible_part(env) -> None:
    # A tall box in front hides the right three quarters of the far box, top to bottom.
    boxes = [
        BoxSpec(1, (0.8, 1.6, 0.8), pos=(3.5, 4.35), yaw=0.0),
        BoxSpec(2, (0.8, 0.8, 0.8), pos=(6.0, 4.0), yaw=0.0),
    ]
    spec = SceneSpec(boxes=boxes, agent_pos=(1.0, 4.0), agent_yaw=0.0)
    labels, checks = render(env, spec)
    assert set(labels) == {0, 1}
    assert_methods_agree(labels, checks)
    x1, _, x2, _ = full_projection(env, 1)
    hidden = labels[1]
    assert (hidden.x2 - hidden.x1) < 0.5 * (x2 - x1), "the occluded box's label must exclude its hidden part"


def test_box_cut_by_the_frame_edge(env) -> None:
    # Agent turned so the box sits across the right edge of the view (half FOV ~ 0.52 rad).
    spec = SceneSpec(boxes=[BoxSpec(0, pos=(4.0, 4.0), yaw=0.0)], agent_pos=(1.0, 4.0), agent_yaw=0.55)
    labels, checks = render(env, spec)
    assert set(labels) == {0}
    assert labels[0].x2 == WIDTH
    assert_methods_agree(labels, checks)


def test_fully_hidden_box_gets_no_label(env) -> None:
    boxes = [BoxSpec(0, (1.6, 1.6, 1.6), pos=(3.0, 4.0), yaw=0.0), BoxSpec(1, (0.4, 0.4, 0.4), pos=(5.0, 4.0), yaw=0.0)]
    spec = SceneSpec(boxes=boxes, agent_pos=(1.0, 4.0), agent_yaw=0.0)
    labels, checks = render(env, spec)
    assert set(labels) == {0} and set(checks) == {0}


def test_box_behind_the_camera_gets_no_label(env) -> None:
    spec = SceneSpec(boxes=[BoxSpec(2, pos=(4.0, 4.0))], agent_pos=(6.0, 4.0), agent_yaw=0.0)
    labels, checks = render(env, spec)
    assert labels == {} and checks == {}


@pytest.mark.parametrize("seed", range(6))
def test_methods_agree_on_random_dataset_scenes(env, seed: int) -> None:
    from edgenavmamba.data.generate import GenerateConfig, sample_scene

    rng = np.random.default_rng(seed)
    labels, checks = render(env, sample_scene(rng, GenerateConfig(domain_rand=False)))
    # Tiny slivers may fall either side of the minimum-size rule; compare the boxes both keep.
    for index in labels.keys() & checks.keys():
        assert iou(labels[index], checks[index]) >= 0.9
    for index in labels.keys() ^ checks.keys():
        box = labels.get(index) or checks.get(index)
        assert (box.x2 - box.x1) * (box.y2 - box.y1) < 100, f"box {index} found by one method only: {box}"


def test_camera_matrices_follow_the_agent(env) -> None:
    spec = SceneSpec(boxes=[], agent_pos=(2.0, 3.0), agent_yaw=math.pi / 2)
    env.scene = spec
    env.reset(seed=0)
    view, _ = camera_matrices(env, WIDTH, HEIGHT)
    ahead = env.agent.cam_pos + 2.0 * env.agent.cam_dir
    eye = view @ np.append(ahead, 1.0)
    assert eye[2] == pytest.approx(-2.0) and abs(eye[0]) < 1e-9
