"""The goal-box env and the 5n+a state: each reward term in a constructed situation, on real MiniWorld."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from edgenavmamba.envs import BoxSpec, SceneSpec
from edgenavmamba.envs.navigation import (
    FORWARD,
    LEFT,
    RIGHT,
    BoxStateWrapper,
    GoalBoxEnv,
    OracleBoxes,
    Rewards,
    goal_blocked,
    make_goal_env,
)

ZERO = Rewards(**{name: 0.0 for name in Rewards.__dataclass_fields__})
CUBE = (0.8, 0.8, 0.8)


def only(**terms) -> Rewards:
    """Table I with every term but ``terms`` set to zero, to read one term at a time."""
    return Rewards(**{**ZERO.__dict__, **terms})


@pytest.fixture(scope="module")
def env():
    env = GoalBoxEnv("three_boxes", image_size=(64, 64), room_size=(8.0, 8.0))
    yield env
    env.close()


def arrange(env: GoalBoxEnv, rewards: Rewards, agent, yaw: float, boxes, goal: int = 0, wrapped: bool = False):
    """Fixed scene: boxes ``[(class, (x, z)), ...]``, the agent at ``agent`` facing ``yaw``."""
    env.rewards = rewards
    env.scene = SceneSpec(room=(8.0, 8.0), boxes=[BoxSpec(c, CUBE, pos=p, yaw=0.0) for c, p in boxes],
                          agent_pos=agent, agent_yaw=yaw)  # fmt: skip
    target = BoxStateWrapper(env) if wrapped else env
    if wrapped:
        target.rewards = rewards
    obs, info = target.reset(seed=0, options={"goal": goal})
    return target, obs, info


REACH = 0.4 + math.hypot(0.4, 0.4) + 0.2  # agent radius + box radius + margin


def test_reaching_the_goal_pays_ten_and_succeeds(env) -> None:
    _, _, _ = arrange(env, only(goal=10.0), (4.0 - REACH - 0.1, 4.0), 0.0, [(0, (4.0, 4.0)), (1, (1.0, 1.0))])
    _, reward, terminated, truncated, info = env.step(FORWARD)
    assert terminated and not truncated and info["outcome"] == "goal" and info["is_success"]
    assert reward == pytest.approx(10.0)


def test_reaching_another_box_costs_two_and_fails(env) -> None:
    arrange(env, only(wrong_box=-2.0), (4.0 - REACH - 0.1, 4.0), 0.0, [(0, (1.0, 7.0)), (1, (4.0, 4.0))], goal=0)
    _, reward, terminated, _, info = env.step(FORWARD)
    assert terminated and info["outcome"] == "wrong_box" and not info["is_success"]
    assert reward == pytest.approx(-2.0)


def test_walking_into_a_wall_costs_two_and_ends(env) -> None:
    arrange(env, only(wall=-2.0), (7.5, 4.0), 0.0, [(0, (2.0, 2.0))])  # 0.5 m from the wall at x = 8
    _, reward, terminated, _, info = env.step(FORWARD)
    assert terminated and info["outcome"] == "wall" and reward == pytest.approx(-2.0)


def test_opposite_turns_cost_and_same_turns_do_not(env) -> None:
    arrange(env, only(opposite_turn=-0.05), (2.0, 4.0), 0.0, [(0, (6.0, 4.0))])
    assert env.step(LEFT)[1] == 0.0
    assert env.step(RIGHT)[1] == pytest.approx(-0.05)
    assert env.step(RIGHT)[1] == 0.0
    assert env.step(LEFT)[1] == pytest.approx(-0.05)


def test_per_step_penalty(env) -> None:
    arrange(env, only(step=-0.01), (2.0, 4.0), 0.0, [(0, (6.0, 4.0))])
    assert env.step(LEFT)[1] == pytest.approx(-0.01)


def test_distance_shaping_rewards_approach_and_punishes_retreat(env) -> None:
    arrange(env, only(distance_scale=0.5), (2.0, 4.0), 0.0, [(0, (6.0, 4.0))])
    toward = env.step(FORWARD)[1]
    assert toward == pytest.approx(0.5 * 0.15, rel=1e-6)
    for _ in range(12):  # turn around: 12 x 15 degrees
        env.step(LEFT)
    assert env.step(FORWARD)[1] == pytest.approx(-0.5 * 0.15, rel=1e-3)


def test_first_visibility_is_paid_once_per_episode(env) -> None:
    # The goal is behind the agent; turning left 12 times brings it into view.
    wrapper, _, info = arrange(env, only(first_visible=0.1), (2.0, 4.0), math.pi, [(0, (6.0, 4.0))], wrapped=True)
    assert not info["goal_visible"]
    paid, seen_at = [], None
    for t in range(24):
        _, reward, _, _, info = wrapper.step(LEFT)
        paid.append(reward)
        if info["goal_visible"] and seen_at is None:
            seen_at = t
    assert seen_at is not None, "the goal never came into view"
    assert paid[seen_at] == pytest.approx(0.1)
    assert sum(paid) == pytest.approx(0.1), "paid again after turning away and back"
    wrapper.reset(seed=1, options={"goal": 0})  # a new episode pays again
    assert wrapper.seen_goal is False


def test_exploration_bonuses_while_the_goal_is_not_visible(env) -> None:
    rewards = only(explore_forward=0.01, explore_turn=0.005)
    wrapper, _, info = arrange(env, rewards, (4.0, 4.0), math.pi, [(0, (6.0, 4.0))], wrapped=True)
    assert not info["goal_visible"]
    assert wrapper.step(LEFT)[1] == pytest.approx(0.005)
    assert wrapper.step(FORWARD)[1] == pytest.approx(0.01)
    wrapper, _, info = arrange(env, rewards, (3.0, 4.0), 0.0, [(0, (6.0, 4.0))], wrapped=True)
    assert info["goal_visible"]
    assert wrapper.step(FORWARD)[1] == 0.0


def test_state_layout_and_normalisation(env) -> None:
    wrapper, state, _ = arrange(
        env, Rewards(), (2.0, 4.0), 0.0, [(0, (6.0, 3.5)), (2, (6.0, 4.8))], goal=1, wrapped=True
    )
    assert state.shape == (18,) and state.dtype == np.float32
    boxes, goal, last = state[:12].reshape(3, 4), state[12:15], state[15:]
    assert ((boxes >= 0) & (boxes <= 1)).all()
    assert boxes[0].any() and boxes[2].any() and not boxes[1].any()  # red and black in view, no blue box
    assert (boxes[0, 2:] > boxes[0, :2]).all()
    assert goal.tolist() == [0, 0, 1] and last.tolist() == [0, 0, 0]  # goal = box 1, the black one
    state, *_ = wrapper.step(RIGHT)
    assert state[15:].tolist() == [0, 1, 0]


def test_two_envs_in_one_process_do_not_share_their_scenes() -> None:
    a = GoalBoxEnv("one_box", image_size=(64, 64))
    b = GoalBoxEnv("three_boxes", image_size=(64, 64), domain_rand=True)
    try:
        first, _ = a.reset(seed=1)
        b.reset(seed=2)
        b.render_obs()
        again = a.render_obs()
        np.testing.assert_array_equal(first, again)
        assert not np.array_equal(again, b.render_obs())
    finally:
        a.close()
        b.close()


def test_the_agent_never_starts_within_reach(env) -> None:
    env.scene, env.rewards = None, Rewards()
    for seed in range(20):
        env.reset(seed=seed)
        assert all(env._gap(box) >= env.min_start_distance for box in env.boxes)
    crowded = GoalBoxEnv("three_boxes", image_size=(32, 32), room_size=(4.0, 4.0), min_start_distance=5.0)
    try:
        for seed in range(20):  # no pose is 5 m clear in a 4 m room: the freest one, never within reach
            crowded.reset(seed=seed)
            assert all(crowded._gap(box) > 0 for box in crowded.boxes)
    finally:
        crowded.close()


@pytest.mark.parametrize("name", ["OneBox", "TwoBoxes", "ThreeBoxes"])
def test_registered_envs_pass_gymnasiums_checker(name: str) -> None:
    env = gym.make(f"edgenavmamba.envs:EdgeNav/{name}-v0", image_size=(48, 48))
    try:
        check_env(env.unwrapped, skip_render_check=True)
        state, info = env.reset(seed=0)
        assert state.shape == (18,) and len(info["boxes"]) <= {"OneBox": 1, "TwoBoxes": 2, "ThreeBoxes": 3}[name]
    finally:
        env.close()


def test_the_oracle_state_skips_the_rgb_render_and_changes_nothing() -> None:
    env = make_goal_env("three_boxes", image_size=(48, 48))
    assert env.unwrapped.render_observations is False  # the oracle reads the simulator
    actions = np.random.default_rng(0).integers(0, 3, 40)
    runs = []
    for render in (True, False):
        env.unwrapped.render_observations = render
        state, _ = env.reset(seed=5)
        trace = [state]
        for action in actions:
            state, reward, terminated, truncated, _ = env.step(int(action))
            trace += [state, reward]
            if terminated or truncated:
                break
        runs.append(trace)
    env.close()
    assert all(np.array_equal(a, b) for a, b in zip(*runs, strict=True))


def test_oracle_noise_keeps_the_x1_y1_x2_y2_layout(env) -> None:
    scene = (env, Rewards(), (2.0, 4.0), 0.0, [(0, (6.0, 3.5)), (2, (6.0, 4.8))])
    _, noiseless, _ = arrange(*scene, wrapped=True)
    noisy = BoxStateWrapper(env, OracleBoxes(noise_std=1e-9, seed=0)).reset(seed=0, options={"goal": 0})[0]
    assert noiseless[:12].reshape(3, 4)[[0, 2]].all()  # red and black in view: a layout to get wrong
    np.testing.assert_allclose(noisy, noiseless, atol=1e-6)


def test_goal_blocked_on_hand_made_layouts() -> None:
    start, goal = (0.0, 0.0), (10.0, 0.0)
    assert goal_blocked(start, goal, [(5.0, 0.0)], 1.0)  # on the way
    assert not goal_blocked(start, goal, [(5.0, 3.0)], 1.0)  # beside the way
    assert not goal_blocked(start, goal, [(-3.0, 0.0)], 1.0)  # behind the start
    assert not goal_blocked(start, goal, [(12.0, 0.0)], 1.0)  # behind the goal
    assert goal_blocked(start, goal, [(9.0, 0.5)], 1.0)  # entered at x = 8.13, the goal at x = 9
    assert not goal_blocked(start, goal, [(9.5, 0.9)], 1.0)  # entered at x = 9.06: the goal first
    assert not goal_blocked(start, goal, [], 1.0)
    assert goal_blocked(start, goal, [(0.5, 0.5)], 1.0)  # the start is within its reach
    assert not goal_blocked((9.5, 0.0), goal, [(9.0, 0.9)], 1.0)  # the start is within the goal's
    # One radius per box, and the goal's own.
    assert goal_blocked(start, goal, [(5.0, 9.0), (5.0, 1.5)], [1.0, 2.0], goal_radius=1.0)
    assert not goal_blocked(start, goal, [(5.0, 9.0), (5.0, 1.5)], [2.0, 1.0], goal_radius=1.0)
    assert goal_blocked(start, goal, [(7.5, 0.0)], 0.4, goal_radius=1.0)  # entered at x = 7.1
    assert not goal_blocked(start, goal, [(7.5, 0.0)], 0.4, goal_radius=3.0)  # the goal at x = 7, first


@pytest.mark.parametrize("other, blocked, outcome", [((4.0, 4.0), True, "wrong_box"), ((4.0, 6.0), False, "goal")])
def test_reset_info_says_whether_the_straight_walk_to_the_goal_is_blocked(env, other, blocked, outcome) -> None:
    _, _, info = arrange(env, Rewards(), (1.0, 4.0), 0.0, [(0, (7.0, 4.0)), (1, other)], goal=0)
    assert [env.reach_radius(box) for box in env.boxes] == pytest.approx([REACH, REACH])  # DESIGN's 1.166 m
    assert info["goal_blocked"] is blocked
    for _ in range(100):  # walk straight at the goal
        _, _, terminated, truncated, info = env.step(FORWARD)
        if terminated or truncated:
            break
    assert info["outcome"] == outcome and info["goal_blocked"] is blocked


def test_with_contact_rules_a_wrong_box_is_passed_within_reach_and_ends_the_episode_on_touch() -> None:
    env = GoalBoxEnv("three_boxes", image_size=(32, 32), room_size=(8.0, 8.0), wrong_box_ends="contact")
    try:
        contact = 0.4 + math.hypot(0.4, 0.4)  # agent radius + box radius: MiniWorld's collision
        # The wrong box's centre 1.05 m beside the walk: within the paper's reach, clear of contact.
        arrange(env, only(wrong_box=-2.0), (1.0, 4.0), 0.0, [(0, (7.0, 4.0)), (1, (4.0, 5.05))], goal=0)
        for _ in range(60):
            _, _, terminated, truncated, info = env.step(FORWARD)
            if terminated or truncated:
                break
        assert info["outcome"] == "goal"
        # Head on: the move that would touch the box is refused, and that ends the episode.
        arrange(env, only(wrong_box=-2.0), (4.0 - contact - 0.1, 4.0), 0.0, [(0, (1.0, 7.0)), (1, (4.0, 4.0))])
        _, reward, terminated, _, info = env.step(FORWARD)
        assert terminated and info["outcome"] == "wrong_box" and reward == pytest.approx(-2.0)
        # The goal is still reached at its reach radius.
        arrange(env, only(goal=10.0), (4.0 - REACH - 0.1, 4.0), 0.0, [(0, (4.0, 4.0)), (1, (1.0, 1.0))])
        assert env.step(FORWARD)[4]["outcome"] == "goal"
    finally:
        env.close()
    with pytest.raises(ValueError, match="wrong_box_ends"):
        GoalBoxEnv("one_box", wrong_box_ends="touch")


def test_a_blocked_fraction_curriculum_draws_blocked_layouts_that_often_and_is_reproducible() -> None:
    def blocked_share(fraction: float | None, seeds=range(12)) -> tuple[float, list]:
        env = GoalBoxEnv("three_boxes", image_size=(32, 32), blocked_fraction=fraction)
        try:
            infos = [env.reset(seed=seed)[1] for seed in seeds]
            layouts = [(info["goal"], tuple(np.round(env.agent.pos, 6))) for info in infos]
            return float(np.mean([info["goal_blocked"] for info in infos])), layouts
        finally:
            env.close()

    assert blocked_share(1.0)[0] == 1.0 and blocked_share(0.0)[0] == 0.0
    assert blocked_share(1.0)[1] == blocked_share(1.0)[1]  # the same seeds, the same layouts
    natural, natural_layouts = blocked_share(None)
    assert natural < 1.0 and natural_layouts != blocked_share(1.0)[1]
    for bad in (1.5, -0.1):
        with pytest.raises(ValueError, match="blocked_fraction"):
            GoalBoxEnv("three_boxes", blocked_fraction=bad)
    with pytest.raises(ValueError, match="blocked_fraction"):
        GoalBoxEnv("one_box", blocked_fraction=0.5)


def test_oracle_misses_boxes_by_their_side_like_a_detector() -> None:
    oracle = OracleBoxes(dropout=0.0, miss_by_side=[(16, 1.0), (32, 0.5)], seed=0)
    small, medium, large = (0.1, 0.1, 0.15, 0.15), (0.1, 0.1, 0.2, 0.2), (0.1, 0.1, 0.5, 0.5)  # 11, 22, 90 px
    assert [oracle.miss_probability(np.array(b)) for b in (small, medium, large)] == [1.0, 0.5, 0.0]
    kept = [oracle(None, {"boxes": [(0, *small), (1, *medium), (2, *large)]}).any(axis=1) for _ in range(400)]
    kept = np.array(kept).mean(axis=0)
    assert kept[0] == 0.0 and 0.4 < kept[1] < 0.6 and kept[2] == 1.0
