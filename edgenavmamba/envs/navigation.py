"""Goal navigation in a MiniWorld room: reach the goal box among one, two or three boxes.

:class:`GoalBoxEnv` is the simulator side: RGB observations, the actions ``left``, ``right`` and
``forward``, and the reward terms of the paper's Table I that need no notion of "visible".
:class:`BoxStateWrapper` turns observations into the ``5n + a`` state through a box provider and
pays the visibility terms, because "visible" must mean what the state shows: with a detector in
the loop, a goal the detector misses is not visible.

State (n = 3 classes, a = 3 actions, 18 values): ``x1, y1, x2, y2`` of the best box of each class,
normalised to [0, 1] and zero when not detected, then the one-hot goal class, then the one-hot last
action (zero at the start of an episode). :func:`edgenavmamba.edge.state.box_state` builds it, here
and in the edge runtime.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from edgenavmamba.edge.state import ACTIONS, box_state
from edgenavmamba.envs.labels import visible_boxes
from edgenavmamba.envs.scene import CLASS_NAMES, BoxRoomEnv, BoxSpec, SceneSpec
from edgenavmamba.navigation.config import WRONG_BOX_ENDS

SCENARIOS = {"one_box": 1, "two_boxes": 2, "three_boxes": 3}
#: Layouts a ``blocked_fraction`` curriculum draws per reset before it takes what it has.
MAX_LAYOUT_DRAWS = 50
LEFT, RIGHT, FORWARD = range(3)
OPPOSITE = {LEFT: RIGHT, RIGHT: LEFT}


@dataclass(frozen=True)
class Rewards:
    """The paper's Table I."""

    goal: float = 10.0
    wrong_box: float = -2.0
    wall: float = -2.0
    step: float = -0.01
    opposite_turn: float = -0.05
    distance_scale: float = 0.5  # times (previous - current) distance to the goal
    first_visible: float = 0.1
    explore_forward: float = 0.01
    explore_turn: float = 0.005


def goal_blocked(
    start_xz: Sequence[float],
    goal_xz: Sequence[float],
    other_boxes_xz: Sequence[Sequence[float]],
    radius: float | Sequence[float],
    goal_radius: float | None = None,
) -> bool:
    """Whether walking straight from ``start_xz`` to the goal's centre reaches another box first.

    A box is reached within ``radius`` of its centre (one for all other boxes, or one each);
    the goal within ``goal_radius`` (default: ``radius``, which must then be one number). The
    walk is blocked when it enters another box's radius before the goal's; a tie goes to the
    goal, as in :meth:`GoalBoxEnv.step`.
    """
    start, goal = np.asarray(start_xz, float), np.asarray(goal_xz, float)
    others = np.asarray(other_boxes_xz, float).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(radius, float), (len(others),))
    goal_radius = float(radius) if goal_radius is None else goal_radius
    direction = goal - start
    length = float(np.linalg.norm(direction))
    if length <= goal_radius:
        return False  # the goal is reached where the walk starts
    reach_goal = 1.0 - goal_radius / length  # the fraction of the walk at which the goal is reached
    # |start + t * direction - centre|^2 = r^2, for the first t in [0, reach_goal).
    offset = start - others
    a = direction @ direction
    b = 2.0 * offset @ direction
    c = np.einsum("ij,ij->i", offset, offset) - radii**2
    discriminant = b**2 - 4.0 * a * c
    entry = (-b - np.sqrt(np.maximum(discriminant, 0.0))) / (2.0 * a)
    inside = c <= 0.0
    crosses = (discriminant >= 0.0) & (entry >= 0.0) & (entry < reach_goal)
    return bool((inside | crosses).any())


class GoalBoxEnv(BoxRoomEnv):
    """One episode: a rectangular room, 1-3 boxes of distinct classes, one of them the goal.

    Args:
        scenario: ``one_box``, ``two_boxes`` or ``three_boxes``.
        image_size: ``(width, height)`` of the observation.
        max_episode_steps: time limit (``truncated``, outcome ``timeout``). Ours to choose: the
            paper's 1024 reads as PPO's rollout length.
        room_size: range of the room's sides in metres.
        box_size: side of the (cubic) boxes.
        reach_margin: a box is reached when the agent's centre is within ``agent radius + box
            radius + reach_margin`` of the box's centre (more than a 0.15 m step beyond contact, so
            a move is never blocked by a box before it is reached).
        min_start_distance: the agent starts this far beyond reach of every box when the room allows
            (else at the freest of 200 random poses); never within reach.
        forward_step, turn_step: metres and degrees per action (MiniWorld's defaults).
        wrong_box_ends: ``"reach"`` (the paper): a wrong box ends the episode at the same reach radius
            as the goal; ``"contact"``: only when a forward move touches it (MiniWorld's collision,
            ``agent radius + box radius``). The goal is reached at its reach radius either way.
        blocked_fraction: a training curriculum: the share of episodes whose goal is blocked at the
            start (:func:`goal_blocked`), drawn per reset; layouts are resampled (at most
            ``MAX_LAYOUT_DRAWS`` times) until one matches. ``None`` (the default, and always for
            evaluation): layouts as they come, about 20% blocked with three boxes.
        domain_rand: MiniWorld's domain randomization.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        scenario: str = "three_boxes",
        image_size: tuple[int, int] = (224, 224),
        max_episode_steps: int = 400,
        room_size: tuple[float, float] = (6.0, 10.0),
        box_size: float = 0.8,
        reach_margin: float = 0.2,
        min_start_distance: float = 1.0,
        forward_step: float = 0.15,
        turn_step: float = 15.0,
        wrong_box_ends: str = "reach",
        blocked_fraction: float | None = None,
        domain_rand: bool = False,
        rewards: Rewards = Rewards(),
        render_mode: str | None = None,
    ) -> None:
        if scenario not in SCENARIOS:
            raise ValueError(f"unknown scenario {scenario!r}; choose one of {', '.join(SCENARIOS)}")
        if wrong_box_ends not in WRONG_BOX_ENDS:
            raise ValueError(f"wrong_box_ends must be one of {', '.join(WRONG_BOX_ENDS)}, got {wrong_box_ends!r}")
        if blocked_fraction is not None and not (0.0 <= blocked_fraction <= 1.0 and SCENARIOS[scenario] > 1):
            raise ValueError(f"blocked_fraction must be in [0, 1], with two or more boxes; got {blocked_fraction}")
        self.scenario, self.num_boxes, self.wrong_box_ends = scenario, SCENARIOS[scenario], wrong_box_ends
        self.blocked_fraction = blocked_fraction
        self.room_size, self.box_size, self.reach_margin = room_size, box_size, reach_margin
        self.min_start_distance, self.forward_step, self.turn_step = min_start_distance, forward_step, turn_step
        self.rewards = rewards
        self.goal_index = 0
        self.render_mode = render_mode
        # False while a provider reads boxes from the simulator: step() then skips the RGB render
        # (about 45% of a step at 96 px) and returns a blank frame.
        self.render_observations = True
        super().__init__(image_size=image_size, scene_sampler=self._sample_scene, domain_rand=domain_rand,
                         max_episode_steps=max_episode_steps)  # fmt: skip
        self.action_space = spaces.Discrete(len(ACTIONS))

    # --- world -------------------------------------------------------------------------------
    def _sample_scene(self, rng: np.random.Generator) -> SceneSpec:
        classes = rng.permutation(len(CLASS_NAMES))[: self.num_boxes]
        side = self.box_size
        room = (float(rng.uniform(*self.room_size)), float(rng.uniform(*self.room_size)))
        return SceneSpec(room=room, boxes=[BoxSpec(int(c), (side, side, side)) for c in classes])

    def _place_agent(self, spec: SceneSpec) -> None:
        if spec.agent_pos is not None:  # a fixed scene (env.scene) places the agent itself
            super()._place_agent(spec)
            return
        best_pos, best_dir, best_gap = None, None, -math.inf
        for _ in range(200):
            self.place_agent()
            gap = min(self._gap(box) for box in self.boxes)
            if gap >= self.min_start_distance:
                return
            if gap > best_gap:
                best_pos, best_dir, best_gap = self.agent.pos.copy(), self.agent.dir, gap
            self.entities.remove(self.agent)
        if best_gap <= 0:
            raise RuntimeError("could not place the agent out of reach of every box; use a larger room_size")
        # A crowded room: the freest pose found, still out of reach of every box.
        self.place_agent(pos=best_pos, dir=best_dir)

    def reach_radius(self, box) -> float:
        """The box is reached when the agent's centre is this close to its centre: the goal always, a
        wrong box only when ``wrong_box_ends="reach"`` (else it ends the episode on contact)."""
        return self.agent.radius + box.radius + self.reach_margin

    def _ends_episode_at(self, box, goal_box=None) -> float:
        """The distance between centres at which this box ends the episode (with ``goal_box`` as the
        goal; default: this episode's)."""
        if box is (goal_box or self.goal_box) or self.wrong_box_ends == "reach":
            return self.reach_radius(box)
        return self.agent.radius + box.radius  # MiniWorld blocks the move here

    def _gap(self, box) -> float:
        """Distance beyond the reach threshold (negative once the box is reached)."""
        return self._distance(box) - self.reach_radius(box)

    def _distance(self, box) -> float:
        return float(np.linalg.norm((self.agent.pos - box.pos)[[0, 2]]))

    @property
    def goal_box(self):
        return self.boxes[self.goal_index]

    # --- episode -----------------------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """``options={"goal": i}`` makes box ``i`` the goal (default: a random box).

        ``info["goal_blocked"]`` (here and on every step) says whether this layout puts another box
        in the way: see :func:`goal_blocked`, with each box's :meth:`reach_radius`.
        """
        obs, _ = super().reset(seed=seed, options=options)
        goal = (options or {}).get("goal")
        if self.blocked_fraction is None:  # the layout as it comes (the RNG stream of evaluation)
            self.goal_index = int(self.np_random.integers(len(self.boxes))) if goal is None else int(goal)
        else:
            obs = self._draw_layout(obs, goal, want_blocked=bool(self.np_random.random() < self.blocked_fraction))
        self.last_action: int | None = None
        self.goal_distance = self._distance(self.goal_box)
        self.goal_blocked = self._blocked_for(self.goal_index)
        return obs, self._info(outcome=None)

    def _blocked_for(self, goal_index: int) -> bool:
        """Whether another box stands on the straight walk from the agent to box ``goal_index``."""
        goal_box = self.boxes[goal_index]
        others = [box for box in self.boxes if box is not goal_box]
        return goal_blocked(
            self.agent.pos[[0, 2]],
            goal_box.pos[[0, 2]],
            [box.pos[[0, 2]] for box in others],
            [self._ends_episode_at(box, goal_box) for box in others],
            goal_radius=self.reach_radius(goal_box),
        )

    def _draw_layout(self, obs, goal: int | None, want_blocked: bool):
        """Pick a goal, and resample the room if no box fits, so that the goal is blocked at the
        start exactly when ``want_blocked`` (the last draw's layout when none fits)."""
        for draw in range(MAX_LAYOUT_DRAWS):
            if draw:
                obs, _ = super().reset()  # the next layout from the same seeded generator
            candidates = range(len(self.boxes)) if goal is None else [int(goal)]
            fitting = [i for i in candidates if self._blocked_for(i) == want_blocked]
            if fitting:
                self.goal_index = fitting[int(self.np_random.integers(len(fitting)))]
                return obs
        self.goal_index = int(self.np_random.integers(len(self.boxes))) if goal is None else int(goal)
        return obs

    def step(self, action: int):
        action = int(action)
        if action not in range(len(ACTIONS)):
            raise ValueError(f"action must be 0 (left), 1 (right) or 2 (forward), got {action}")
        self.step_count += 1
        reward, outcome = self.rewards.step, None
        if action == FORWARD:
            if not self.move_agent(self.forward_step, 0.0):
                # With wrong_box_ends="reach", boxes are reached before they can block a move.
                blocker = self.intersect(self.agent, self.agent.pos + self.agent.dir_vec * self.forward_step,
                                         self.agent.radius)  # fmt: skip
                outcome = "wrong_box" if any(blocker is box for box in self.boxes) else "wall"
        else:
            self.turn_agent(self.turn_step if action == LEFT else -self.turn_step)
            if self.last_action == OPPOSITE[action]:
                reward += self.rewards.opposite_turn
        distance = self._distance(self.goal_box)
        reward += self.rewards.distance_scale * (self.goal_distance - distance)
        self.goal_distance = distance
        reached = [i for i, box in enumerate(self.boxes) if self._distance(box) <= self._ends_episode_at(box)]
        if reached and outcome is None:
            outcome = "goal" if self.goal_index in reached else "wrong_box"
        if outcome is not None:
            reward += {"goal": self.rewards.goal, "wrong_box": self.rewards.wrong_box, "wall": self.rewards.wall}[
                outcome
            ]
        truncated = outcome is None and self.step_count >= self.max_episode_steps
        if truncated:
            outcome = "timeout"
        self.last_action = action
        return (
            self.render_obs() if self.render_observations else self._blank_frame(),
            float(reward),
            outcome in ("goal", "wrong_box", "wall"),
            truncated,
            self._info(outcome),
        )

    def _blank_frame(self) -> np.ndarray:
        return np.zeros(self.observation_space.shape, self.observation_space.dtype)  # new each step, as gym asks

    def _info(self, outcome: str | None) -> dict:
        width, height = self.obs_fb.width, self.obs_fb.height
        return {
            "goal": self.goal_box.class_id,
            "goal_distance": self.goal_distance,
            "outcome": outcome,
            "is_success": outcome == "goal",
            "goal_blocked": self.goal_blocked,
            "boxes": [(b.class_id, *b.normalized_xyxy(width, height)) for b in visible_boxes(self)],
        }

    def render(self):
        return self.render_obs()


# --------------------------------------------------------------------------------------------
# Box providers and the state wrapper
# --------------------------------------------------------------------------------------------
#: The detector's input side, at which :class:`OracleBoxes` measures a box for ``miss_by_side``.
SIDE_REFERENCE_PX = 224
BoxProvider = Callable[[np.ndarray, dict], np.ndarray]
"""``(image, info) -> (num_classes, 4)`` normalised ``x1 y1 x2 y2``, zeros where not detected."""


class OracleBoxes:
    """Exact visible-part boxes from the simulator, the largest per class, with optional noise.

    Args:
        noise_std: Gaussian noise on each coordinate (fraction of the image).
        dropout: probability that a visible box is reported missing.
        miss_by_side: a detector's misses by box size: ``[[side, p], ...]``, sorted by side; a box
            whose side (``sqrt(w * h)`` at :data:`SIDE_REFERENCE_PX`) is under ``side`` is missed with
            probability ``p`` (the first row that fits; larger boxes fall back to ``dropout``).
        seed: seeds the noise.
    """

    needs_image = False  # it reads ``info["boxes"]``, so the env may skip its RGB render

    def __init__(
        self,
        num_classes: int = len(CLASS_NAMES),
        noise_std: float = 0.0,
        dropout: float = 0.0,
        miss_by_side: Sequence[Sequence[float]] = (),
        seed=None,
    ) -> None:
        self.num_classes, self.noise_std, self.dropout = num_classes, noise_std, dropout
        self.miss_by_side = [(float(side), float(p)) for side, p in miss_by_side]
        self.rng = np.random.default_rng(seed)

    def miss_probability(self, box: np.ndarray) -> float:
        """How likely this box (normalised ``x1 y1 x2 y2``) is reported missing."""
        side = math.sqrt(max(box[2] - box[0], 0.0) * max(box[3] - box[1], 0.0)) * SIDE_REFERENCE_PX
        return next((p for limit, p in self.miss_by_side if side < limit), self.dropout)

    def __call__(self, image: np.ndarray, info: dict) -> np.ndarray:
        state = np.zeros((self.num_classes, 4), np.float32)
        best_area = np.zeros(self.num_classes)
        for class_id, x1, y1, x2, y2 in info["boxes"]:
            area = (x2 - x1) * (y2 - y1)
            if area > best_area[class_id]:
                best_area[class_id] = area
                state[class_id] = (x1, y1, x2, y2)
        for class_id in np.nonzero(best_area)[0]:
            miss = self.miss_probability(state[class_id])
            if miss and self.rng.uniform() < miss:
                state[class_id] = 0.0
            elif self.noise_std:
                # Rows (x1, y1) and (x2, y2), sorted per column: still x1 <= x2 and y1 <= y2.
                box = state[class_id] + self.rng.normal(0.0, self.noise_std, 4)
                state[class_id] = np.clip(np.sort(box.reshape(2, 2), axis=0).reshape(-1), 0, 1)
        return state


class BoxStateWrapper(gym.Wrapper):
    """Observations become the ``5n + a`` state; the visibility terms of Table I are paid here.

    First visibility (+0.1) is paid once per episode, when the state first shows the goal. The
    exploration bonuses (+0.01 forward, +0.005 turn) are paid when the agent acts on a state that
    does not show the goal. A provider with ``needs_image = False`` (the oracle) turns the env's
    RGB render off; a detector keeps it.
    """

    def __init__(self, env: GoalBoxEnv, provider: BoxProvider | None = None) -> None:
        super().__init__(env)
        self.provider = provider or OracleBoxes()
        self.num_classes, self.num_actions = len(CLASS_NAMES), len(ACTIONS)
        size = 5 * self.num_classes + self.num_actions
        self.observation_space = spaces.Box(0.0, 1.0, (size,), np.float32)
        self.rewards: Rewards = env.unwrapped.rewards
        env.unwrapped.render_observations = getattr(self.provider, "needs_image", True)

    def _state(self, boxes: np.ndarray, action: int | None) -> np.ndarray:
        return box_state(boxes, self.goal, action, self.num_actions)

    def reset(self, **kwargs):
        image, info = self.env.reset(**kwargs)
        self.goal = info["goal"]
        self.boxes = self.provider(image, info)
        self.goal_visible = bool(self.boxes[self.goal].any())
        self.seen_goal = self.goal_visible
        info["goal_visible"] = self.goal_visible
        return self._state(self.boxes, None), info

    def step(self, action):
        image, reward, terminated, truncated, info = self.env.step(action)
        if not self.goal_visible:
            reward += self.rewards.explore_forward if int(action) == FORWARD else self.rewards.explore_turn
        self.boxes = self.provider(image, info)
        self.goal_visible = bool(self.boxes[self.goal].any())
        if self.goal_visible and not self.seen_goal:
            reward += self.rewards.first_visible
            self.seen_goal = True
        info["goal_visible"] = self.goal_visible
        return self._state(self.boxes, int(action)), float(reward), terminated, truncated, info


def make_goal_env(scenario: str = "three_boxes", image_size: tuple[int, int] = (96, 96), **kwargs) -> gym.Env:
    """The registered env: :class:`GoalBoxEnv` with the oracle state (see ``EdgeNav/*-v0``)."""
    provider = kwargs.pop("provider", None)
    return BoxStateWrapper(GoalBoxEnv(scenario=scenario, image_size=image_size, **kwargs), provider)
