"""Tracking at any speed: the target-jump detector fires on isolated discontinuities only
(``agents.controllers.target_step_kind``), never on a fast, accelerating or turning target,
and after a dropout the feed-forward is the target's per-frame step."""

from __future__ import annotations

from types import SimpleNamespace

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents import GaussNewtonAgent, RLSEstimator
from agents.controllers import target_step_kind
from agents.estimators import BroydenEstimator

T = 1 / 30  # the PA10's camera period
J_PLANT = np.array([[400.0, -60.0], [50.0, 300.0]])  # px/rad, a fixed linear plant


def _obs(q: np.ndarray, s: np.ndarray, sd: np.ndarray) -> dict[str, np.ndarray]:
    return {"observation": q, "achieved_goal": s, "desired_goal": sd}


def _memory() -> SimpleNamespace:
    return SimpleNamespace(prev_step=None, pending_step=None)


def _kinds(steps: list[list[float]], jump_px: float | None = 5.0) -> list[str]:
    memory = _memory()
    return [target_step_kind(np.array(step, float), memory, jump_px) for step in steps]


def test_an_isolated_discontinuity_is_a_jump_and_a_new_motion_is_not() -> None:
    """A zoom change (one large step, then the motion before it again) stays a jump, for a
    static and for a moving target; a target that starts at 6 px per frame, or jumps to a
    faster motion, is a candidate for one frame and then re-anchors on its new motion."""
    assert _kinds([[0, 0], [50, 1], [0, 0], [0, 0]]) == ["smooth", "jump", "smooth", "smooth"]
    moving = [[1, 0], [1, 0], [41, 30], [1, 0], [1, 0]]  # 1 px per frame, a 50 px jump
    assert _kinds(moving) == ["smooth", "smooth", "jump", "smooth", "smooth"]
    start = [[0, 0], [6, 0], [6, 0], [6, 0]]
    assert _kinds(start) == ["smooth", "jump", "retracted", "smooth"]
    memory = _memory()
    for step in start:
        target_step_kind(np.array(step, float), memory, 5.0)
    np.testing.assert_array_equal(memory.prev_step, [6.0, 0.0])  # re-anchored on 6 px/frame
    # a candidate, then a step far from both: a second candidate, which the next re-anchors
    assert _kinds([[0, 0], [50, 0], [20, 0], [20, 0], [20, 0]]) == [
        "smooth",
        "jump",
        "jump",
        "retracted",
        "smooth",
    ]
    assert _kinds([[0, 300], [-100, 0]], None) == ["smooth", "smooth"]  # jump_px None: never


def test_a_candidate_is_retracted_only_by_a_step_nearer_it_than_the_motion_before() -> None:
    """On a target moving 10 px per frame, a 26 px candidate, then a step 12 px off the old
    motion and 14 px off the candidate: nearer the old motion, so the candidate stays a jump
    (the comparison is with the motion's step, not with anything else the step is near)."""
    moving = [[10, 0], [10, 0], [10, 0], [10, 26]]  # a start (retracted), then the candidate
    assert _kinds([*moving, [10, 12]])[1:] == ["retracted", "smooth", "jump", "smooth"]
    assert _kinds([*moving, [10, 14]])[4] == "retracted"  # 14 off the motion, 12 off the jump


def test_a_turn_of_the_motion_is_no_jump() -> None:
    """Corners and reversals (at most twice the speed off the last step) and a steady
    acceleration of 1 px per frame per frame up to 12 px per frame are all smooth."""
    corner = [[4, 0], [4, 0], [2, 2], [0, 4], [0, 4], [-4, 0], [4, 0]]  # 90 deg, then 180 deg
    assert set(_kinds(corner)) == {"smooth"}
    ramp = [[0.0, 0.0], *([float(k), 0.0] for k in range(13))]
    assert set(_kinds(ramp)) == {"smooth"}
    # just beyond: off the last step by 5 px + 2 |last| is a candidate
    assert _kinds([[3, 0], [3, 11.01]])[1] == "jump" and _kinds([[3, 0], [3, 10.99]])[1] == "smooth"


def _circle_run(speed: float, frames: int = 200, radius: float = 80.0) -> tuple[int, float]:
    """The tracking law on a fixed linear plant s = J_PLANT q seen one frame late, the target
    at rest for 10 frames and then on a circle at ``speed`` px per frame from rest: (zero
    actions after the target starts, mean error over the last 100 frames in px)."""
    agent = GaussNewtonAgent(
        RLSEstimator(min_step=1e-4), 8.0, True, J0=J_PLANT, dt=T, feature_delay=1, ki=2.0
    )
    q, q_seen = np.zeros(2), np.zeros(2)
    zeros, errors = 0, []
    for k in range(frames):
        angle = max(k - 10, 0) * speed / radius  # s* starts at s(q = 0) = 0
        sd = radius * np.array([np.cos(angle) - 1.0, np.sin(angle)])
        obs = _obs(q.copy(), J_PLANT @ q_seen, sd)
        if k == 0:
            agent.reset(obs)
        u = agent.act(obs)
        zeros += k > 10 and not np.any(u)
        errors.append(float(np.linalg.norm(J_PLANT @ q - sd)))
        q_seen, q = q.copy(), q + u * T
    return zeros, float(np.mean(errors[-100:]))


@pytest.mark.parametrize("speed", [6.0, 8.0, 12.0])
def test_a_fast_circle_is_tracked_not_frozen(speed: float) -> None:
    """Circles at 6, 8 and 12 px per frame from rest: fewer than 5 % of the actions after the
    start are zero (the old detector held every frame), and the law follows the target."""
    zeros, mean_error = _circle_run(speed)
    assert zeros < 0.05 * 190, zeros
    assert mean_error < speed, mean_error  # within a frame's motion of the target


def _lap(trajectory: str, n_p: float, seed: int) -> tuple[float, float, int]:
    """rls-gauss-newton on PA10Trajectory-v0 (model features): (the lap's mean tracking error
    px, the share of zero actions on the lap after probing, target jumps counted)."""
    env = gym.make("uvs_gym/PA10Trajectory-v0", trajectory=trajectory, n_p=n_p, features="model")
    obs, info = env.reset(seed=seed)
    agent = agents.make("rls-gauss-newton", env)
    agent.reset(obs, info)
    lap, zeros = [], []
    while True:
        action = agent.act(obs, info)
        probing = agent.copy_state().started is False
        obs, _, terminated, truncated, info = env.step(action)
        if info["on_trajectory"]:
            lap.append(info["true_error_px"])
            if not probing:
                zeros.append(not np.any(action))
        if terminated or truncated:
            break
    env.close()
    jumps = agent.copy_state().memory["jump guard"].n_target_jumps
    return float(np.mean(lap)), float(np.mean(zeros)), jumps


@pytest.mark.parametrize(("n_p", "seed"), [(6.0, 0), (6.0, 1), (8.0, 0), (12.0, 0)])
def test_the_pa10_circle_at_6_to_12_px_per_frame_is_tracked(n_p: float, seed: int) -> None:
    """The PA10 circle at 6, 8 and 12 px per frame (the study's fastest speed row is n_p = 6,
    v_mid 180 px/s): fewer than 5 % zero actions on the lap, no target jump; at n_p = 6 the
    lap's accuracy is below 10 px (the old detector froze the arm at the start: 57 px, the
    mean chord of a parked robot, and 98 % zero actions)."""
    accuracy, zero_share, jumps = _lap("circle", n_p, seed)
    assert zero_share < 0.05 and jumps == 0, (zero_share, jumps)
    if n_p == 6.0:
        assert accuracy < 10.0, accuracy


def test_the_square_at_n_p_4_is_not_frozen_at_its_corners() -> None:
    """n_p = 4 against n_p = 2 on the square: no target jump at the corners, and the lap
    accuracy per px/frame of target speed within 2x of n_p = 2's (the old detector froze the
    arm at each corner: 40 px against 0.82 px). The corners' transients last a fixed number
    of frames (the arm's servo lag) while the side takes half as many at twice the speed, so
    the error grows faster than the speed; see docs/tracking_speed.md."""
    for seed in (0, 1):
        slow, _, _ = _lap("square", 2.0, seed)
        fast, zero_share, jumps = _lap("square", 4.0, seed)
        assert jumps == 0 and zero_share == 0.0, (jumps, zero_share)
        assert fast / 4.0 < 2.0 * slow / 2.0, (slow, fast)


def test_after_a_dropout_the_feed_forward_is_the_per_frame_step() -> None:
    """One frame without valid features on a target moving 1 px per frame: at the next valid
    frame the step s*_k - s*_{k-2} spans two frames; the extrapolated feed-forward is still
    the target's velocity v / T, not 1.5 v / T."""
    kp, v = 2.0, np.array([1.0, -0.5])
    agent = GaussNewtonAgent(BroydenEstimator(), kp, True, J0=np.eye(2), dt=T)
    q, s = np.zeros(2), np.array([3.0, 4.0])
    sd = np.zeros(2)
    agent.reset(_obs(q, s, sd), {"features_valid": True})
    for _ in range(3):
        u = agent.act(_obs(q, s, sd), {"features_valid": True})
        sd = sd + v
    np.testing.assert_allclose(u, -kp * (s - (sd - v)) + v / T, rtol=1e-12)  # steady
    agent.act(_obs(q, s, sd), {"features_valid": False})
    sd = sd + v
    u = agent.act(_obs(q, s, sd), {"features_valid": True})
    np.testing.assert_allclose(u, -kp * (s - sd) + v / T, rtol=1e-12)
    sd = sd + v  # the next frame extrapolates from the per-frame step, v
    u = agent.act(_obs(q, s, sd), {"features_valid": True})
    np.testing.assert_allclose(u, -kp * (s - sd) + v / T, rtol=1e-12)


@pytest.mark.parametrize("delay", [0, 2])
def test_a_target_that_starts_fast_costs_one_frame_of_feed_forward(delay: int) -> None:
    """A target at rest that starts at 6 px per frame: its first step is a candidate jump (no
    feed-forward; the stage held if the camera has latency), the next one retracts it: no
    more holding, the feed-forward extrapolated from the candidate (its velocity v / T), and
    no target jump counted."""
    kp, v = 2.0, np.array([6.0, 0.0])
    agent = GaussNewtonAgent(BroydenEstimator(), kp, True, J0=np.eye(2), dt=T, feature_delay=delay)
    q, s, sd = np.zeros(2), np.array([3.0, 4.0]), np.zeros(2)
    agent.reset(_obs(q, s, sd))
    for _ in range(3):
        agent.act(_obs(q, s, sd))
    sd = sd + v
    u = agent.act(_obs(q, s, sd))
    expected = np.zeros(2) if delay else -kp * (s - sd)
    np.testing.assert_allclose(u, expected, atol=1e-12)
    assert agent.copy_state().memory["jump guard"].n_target_jumps == 1
    for _ in range(3):
        sd = sd + v
        u = agent.act(_obs(q, s, sd))
        np.testing.assert_allclose(u, -kp * (s - sd) + v / T, rtol=1e-12)
    assert agent.copy_state().memory["jump guard"].n_target_jumps == 0
