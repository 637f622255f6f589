"""Own references (``trajectory=`` waypoints) and own starts and goals (reset options)."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.runner import run_episode
from uvs_gym.trajectories import ReferencePath, polyline

PA10_ALIGN = "uvs_gym/PA10ShapeAlign-v0"
PA10_TRAJECTORY = "uvs_gym/PA10Trajectory-v0"
MICRO_POSITION = "uvs_gym/MicroPosition-v0"
MICRO_TRAJECTORY = "uvs_gym/MicroTrajectory-v0"
TRAJECTORY_IDS = (PA10_TRAJECTORY, MICRO_TRAJECTORY)
# a closed triangle (first point repeated) in each image: 320x240 (PA10), 640x480 (micro)
TRIANGLES = {
    PA10_TRAJECTORY: [(110.0, 70.0), (210.0, 70.0), (160.0, 170.0), (110.0, 70.0)],
    MICRO_TRAJECTORY: [(220.0, 140.0), (420.0, 140.0), (320.0, 340.0), (220.0, 140.0)],
}
Q0 = np.deg2rad([-50.9, 97.6, -46.7])  # joints 2, 4, 6 of the default start


def distance_to(path: ReferencePath, q: np.ndarray) -> np.ndarray:
    """Distance of each point (M, 2) to the polyline ``path``."""
    v = np.vstack([path.points, path.points[:1]]) if path.closed else path.points
    a, ab = v[:-1], np.diff(v, axis=0)
    t = np.clip(np.einsum("msk,sk->ms", q[:, None] - a, ab) / (ab * ab).sum(axis=1), 0.0, 1.0)
    return np.linalg.norm(a + t[..., None] * ab - q[:, None], axis=2).min(axis=1)


# -- references ---------------------------------------------------------------------------------
def test_polyline_is_closed_when_its_first_and_last_points_coincide() -> None:
    tri = TRIANGLES[PA10_TRAJECTORY]
    closed = polyline(tri, name="triangle")
    assert closed.closed and closed.name == "triangle" and len(closed.points) == 3
    sides = 100.0 + 2 * math.hypot(50.0, 100.0)
    assert closed.length == pytest.approx(sides)
    assert closed.at(sides) == pytest.approx(tri[0])  # goes round
    opened = polyline(tri[:3])
    assert not opened.closed and opened.length == pytest.approx(sides - math.hypot(50, 100))
    assert opened.at(1e3) == pytest.approx(tri[2])  # stops at its end
    for bad, pattern in [
        ([(0, 0), (0, 0), (5, 5)], "distinct"),
        ([(1, 1), (1, 1 + 1e-9)], "at least 3"),  # closed, but one distinct point
        ([(1, 1), ("a", 2)], "array of numbers"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            polyline(bad)


@pytest.mark.parametrize("env_id", TRAJECTORY_IDS)
def test_a_triangle_reference_is_followed(env_id: str) -> None:
    tri = np.array(TRIANGLES[env_id])
    env = gym.make(env_id, trajectory=tri)  # n_p = 1 px per frame
    ep = run_episode(env, agents.make("rls-gauss-newton", env), seed=0)
    assert ep.failed is None and ep.truncated and not ep.features_lost
    path = env.unwrapped.task.schedule.path  # type: ignore[attr-defined]
    assert path.closed
    lap = ep.on_trajectory
    assert lap is not None and lap.sum() == math.ceil(path.length)
    targets = ep.s_star[lap]
    assert distance_to(path, targets).max() < 1e-9  # every midway target on the triangle
    np.testing.assert_allclose(np.diff(targets, axis=0)[:20], [[1.0, 0.0]] * 20)  # n_p
    for vertex in tri[:3]:  # the target passes each corner and the feature follows it there
        assert np.linalg.norm(targets - vertex, axis=1).min() < 2.0
        assert np.linalg.norm(ep.s[lap] - vertex, axis=1).min() < 3.0
    errors = ep.true_error_px[lap]
    # measured (seed 0): mean 0.31 px / max 2.0 px (PA10), 0.17 / 2.6 px (micro); the peaks
    # are the corners, where the target turns faster than a velocity controller can
    assert errors.mean() < 1.0 and errors.max() < 4.0


@pytest.mark.parametrize("env_id", TRAJECTORY_IDS)
def test_an_open_polyline_ends_the_lap_at_its_last_point(env_id: str) -> None:
    tri = np.array(TRIANGLES[env_id][:3])
    env = gym.make(env_id, trajectory=tri.tolist(), n_p=4.0)
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs["desired_goal"], tri[0])
    while True:
        obs, _, terminated, truncated, _ = env.step(np.zeros(env.action_space.shape))
        if terminated or truncated:
            break
    np.testing.assert_array_equal(obs["desired_goal"], tri[-1])


@pytest.mark.parametrize("env_id", TRAJECTORY_IDS)
def test_bad_waypoints_raise_naming_trajectory(env_id: str) -> None:
    tri = TRIANGLES[env_id]
    outside = [(30.0, 30.0), (100.0, 20.0), (100.0, 100.0)]  # y = 20: within 25 px of the top
    for bad, pattern in [
        ([(100.0, np.nan), (150.0, 100.0)], "finite"),
        ([(150.0, 100.0)], r"shape \(N >= 2, 2\)"),
        (outside, "top by 5 px"),
        ([(100.0, 100.0), (1000.0, 100.0)], "right by"),
        (np.zeros((3, 3)) + 100.0, r"shape \(N >= 2, 2\).*\(3, 3\)"),
        ([[(100.0, 100.0)], [(150.0, 150.0)]], r"shape"),
        ("triangle", "trajectory='triangle' is not valid"),
    ]:
        with pytest.raises(ValueError, match="trajectory") as caught:
            gym.make(env_id, trajectory=bad)
        assert caught.match(pattern)
    with pytest.raises(ValueError, match="reference_size"):  # sizes the named ones only
        gym.make(env_id, trajectory=tri, reference_size=50.0)


def test_a_reference_path_is_a_trajectory_too() -> None:
    path = polyline(TRIANGLES[PA10_TRAJECTORY], name="triangle")
    env = gym.make(PA10_TRAJECTORY, trajectory=path)
    assert env.unwrapped.task.schedule.path is path  # type: ignore[attr-defined]


# -- reset options ------------------------------------------------------------------------------
def test_pa10_start_and_goal_joints_are_honoured() -> None:
    start, goal = Q0 + [0.1, -0.05, 0.1], Q0 + [-0.05, 0.05, 0.2]
    env = gym.make(PA10_ALIGN, noise_px=0.0)
    at_goal, _ = env.reset(seed=0, options={"start_q": goal, "goal_q": goal})
    np.testing.assert_allclose(at_goal["achieved_goal"], at_goal["desired_goal"], atol=1e-9)
    obs, info = env.reset(seed=1, options={"start_q": start, "goal_q": goal})
    np.testing.assert_allclose(obs["observation"], start, atol=1e-12)
    np.testing.assert_allclose(obs["desired_goal"], at_goal["desired_goal"], atol=1e-9)
    assert info["true_error_px"] > 20.0  # the start is elsewhere
    default, _ = env.reset(seed=1, options={"start_q": start})  # the goal drawn as usual
    np.testing.assert_allclose(default["observation"], start, atol=1e-12)

    env = gym.make(PA10_TRAJECTORY, noise_px=0.0)
    obs, info = env.reset(seed=0, options={"start_q": start})
    np.testing.assert_allclose(obs["observation"], start, atol=1e-12)
    assert info["true_error_px"] > 20.0  # not moved to the reference's start


def test_micro_start_and_goal_pixels_are_honoured() -> None:
    env = gym.make(MICRO_POSITION, noise_px=0.0, step_px=(50.0, -30.0))
    for options, start, goal in [
        ({"start_px": (100, 400), "goal_px": (500, 100)}, (100, 400), (500, 100)),
        ({"start_px": (100, 400)}, (100, 400), (150, 370)),  # goal = start + step_px
        ({"goal_px": (500, 100)}, (450, 130), (500, 100)),  # start = goal - step_px
        ({"start_px": (100, 400), "step_px": (-20, 10)}, (100, 400), (80, 410)),  # the option's
        ({"goal_px": (500, 100), "step_px": 40}, (460, 60), (500, 100)),
    ]:
        obs, _ = env.reset(seed=3, options=options)
        np.testing.assert_allclose(obs["achieved_goal"], start, atol=1e-6)
        np.testing.assert_allclose(obs["desired_goal"], goal, atol=1e-6)
    drawn, _ = env.reset(seed=5, options={"step_px": (-120, 200)})  # a random start, its step
    np.testing.assert_allclose(
        drawn["desired_goal"] - drawn["achieved_goal"], (-120, 200), atol=1e-6
    )
    obs, _ = env.reset(seed=5)
    np.testing.assert_allclose(obs["desired_goal"] - obs["achieved_goal"], (50, -30), atol=1e-6)
    with pytest.raises(TypeError, match="step_px='far' must be a number or an"):
        env.reset(options={"step_px": "far"})  # as the argument is checked
    env = gym.make(MICRO_TRAJECTORY, noise_px=0.0, zoom=4.0)
    obs, _ = env.reset(seed=3, options={"start_px": (500.0, 60.0)})
    np.testing.assert_allclose(obs["achieved_goal"], (500.0, 60.0), atol=1e-6)


def check_raises(env_id: str, options: dict[str, Any], pattern: str, **kwargs: Any) -> None:
    env = gym.make(env_id, **kwargs)
    with pytest.raises(ValueError, match=pattern):
        env.reset(seed=0, options=options)


@pytest.mark.parametrize(
    ("env_id", "options", "pattern"),
    [
        (PA10_ALIGN, {"start_q": Q0 + [0.5, 0, 0]}, r"start_q=.* out of view"),
        (PA10_ALIGN, {"goal_q": Q0 + [0.5, 0, 0]}, r"goal_q=.* inside the image"),
        (PA10_ALIGN, {"goal_q": Q0 + [0, 1.0, 0]}, r"goal_q=.* unreachable.*E1 \+-137 deg"),
        (PA10_ALIGN, {"start_q": [0.0, 0.0]}, "start_q=.* 3 finite numbers"),
        (PA10_ALIGN, {"goal_q": Q0, "teach_motion": (0, 0, 0, 1)}, "give one"),
        (PA10_ALIGN, {"goal_px": (1, 2)}, r"unknown reset options \['goal_px'\]"),
        (PA10_TRAJECTORY, {"start_q": Q0 + [0.5, 0, 0]}, r"start_q=.* out of view"),
        (PA10_TRAJECTORY, {"start_q": Q0 + [0, 0, 4.0]}, r"unreachable.*W1"),
        (PA10_TRAJECTORY, {"start_q": [np.nan, 0, 0]}, "finite"),
        (PA10_TRAJECTORY, {"goal_q": Q0}, r"unknown reset options \['goal_q'\]"),
        (MICRO_POSITION, {"start_px": (10, 240)}, r"start_px=\[10.0, 240.0\] is out of view"),
        (MICRO_POSITION, {"start_px": (600, 240)}, r"goal_px \(start_px \+ step_px\).*view"),
        (MICRO_POSITION, {"goal_px": (30, 240)}, r"start_px \(goal_px - step_px\).*view"),
        (MICRO_POSITION, {"goal_px": (320, 460)}, r"goal_px=.* out of view"),
        (MICRO_POSITION, {"goal_px": "centre"}, "goal_px='centre' must be 2 numbers"),
        (MICRO_POSITION, {"start": (1, 2)}, r"unknown reset options \['start'\]"),
        (MICRO_POSITION, {"step_px": (600, 0)}, r"step_px=\[600.0, 0.0\] does not fit the view"),
        (MICRO_TRAJECTORY, {"start_px": (320, 470)}, r"start_px=.* out of view"),
        (MICRO_TRAJECTORY, {"goal_px": (320, 240)}, r"unknown reset options \['goal_px'\]"),
    ],
)
def test_bad_reset_options_raise(env_id: str, options: dict[str, Any], pattern: str) -> None:
    check_raises(env_id, options, pattern)


def test_a_goal_must_stay_in_view_through_the_zoom_schedule() -> None:
    options = {"start_px": (300, 240), "goal_px": (100, 240)}  # 220 px left of the centre
    gym.make(MICRO_POSITION).reset(seed=0, options=options)  # in view at 1X
    check_raises(MICRO_POSITION, options, "out of view at zoom 2X", zoom_schedule=[(0.5, 2.0)])
