"""The tilt sweep's frame limit (agents.flip): a sweep whose tilt does not respond ends."""

from __future__ import annotations

import numpy as np
import pytest

from agents.controllers import GaussNewtonAgent
from agents.estimators import BroydenEstimator
from agents.flip import AVERAGE_FRAMES, TiltFlip, frame_limit
from agents.ibvs import IBVSAgent
from uvs_gym.calibration import Calibration

DT = 1.0 / 30.0
SQUARE = np.array([150.0, 150.0, 250.0, 150.0, 250.0, 250.0, 150.0, 250.0])  # s*
NON_AFFINE = np.array([3.0, 0.0, -3.0, 0.0, 3.0, 0.0, -3.0, 0.0])  # no affine map explains it


def _obs(q: np.ndarray, s: np.ndarray) -> dict[str, np.ndarray]:
    return {"observation": q, "achieved_goal": s, "desired_goal": SQUARE}


def _jacobian() -> np.ndarray:
    return np.random.default_rng(3).normal(0.0, 50.0, (8, 6))


def test_a_sweep_whose_features_do_not_respond_ends_at_its_frame_limit() -> None:
    """Joints and features that never move (alpha stalls at 0): the agent sweeps for
    frame_limit(dt) frames, then ends the sweep and servoes by its law again, as the same
    agent without the sweep does; it does not sweep again."""
    J, q, s = _jacobian(), np.zeros(6), SQUARE + NON_AFFINE
    sweeps = GaussNewtonAgent(BroydenEstimator(), J0=J, flip_px=1.0, dt=DT)
    plain = GaussNewtonAgent(BroydenEstimator(), J0=J, dt=DT)
    for agent in (sweeps, plain):
        agent.reset(_obs(q, s))
    limit = frame_limit(DT)
    swept = 0
    for _ in range(AVERAGE_FRAMES + limit + 30):
        u, law = sweeps.act(_obs(q, s)), plain.act(_obs(q, s))
        swept += not np.allclose(u, law)
    flip = sweeps._state.flip
    assert flip.phase == "done" and flip.ended == "frame limit"
    assert swept == limit  # the check's hold (zero actions) counts: no frame is free
    np.testing.assert_array_equal(sweeps.act(_obs(q, s)), plain.act(_obs(q, s)))


def test_a_sweep_that_moves_as_planned_ends_by_its_own_criteria_well_within_the_limit() -> None:
    """Joints that follow the sweep's command exactly, and a non-affine error that grows on
    the side the sweep starts on (so it turns round at the check) and does not fall on the
    other: the sweep runs its longest planned course, 1.5 rad, and ends at the far side, in
    less than 1 / 1.5 of its frame limit."""
    J, s, kp = _jacobian(), SQUARE + NON_AFFINE, 0.6 * np.eye(6)
    flip, q = TiltFlip(1.0, DT), np.zeros(6)
    v0: np.ndarray | None = None  # the sweep's first direction
    for _ in range(AVERAGE_FRAMES + flip.limit):
        along = 0.0 if v0 is None else float(v0 @ q)
        u = flip.step(q, s, NON_AFFINE * (1.0 + 0.1 * along), J, kp)
        if v0 is None and flip.v is not None:
            v0 = flip.v.copy()
        if flip.phase == "done":
            break
        if u is not None:
            q = q + u * DT
    assert flip.turned and flip.ended == "far side"
    assert flip.frames < flip.limit / 1.5


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), float("inf"), "0.03", True])
def test_a_bad_camera_period_is_refused(dt: object) -> None:
    with pytest.raises(ValueError, match=r"^dt must be a finite camera period"):
        TiltFlip(1.0, dt)  # type: ignore[arg-type]


def test_ibvs_with_the_sweep_needs_the_camera_period() -> None:
    K = np.array([[900.0, 0, 320], [0, 950.0, 240], [0, 0, 1]])
    calibration = Calibration(
        K=K,
        R=np.eye(3),
        t=np.array([0.0, 0.0, 1.5]),
        depth_m=1.5,
        robot_jacobian=lambda q: np.eye(6),
    )
    with pytest.raises(ValueError, match=r"flip_px need the camera period dt"):
        IBVSAgent(calibration, flip_px=1.5)
    IBVSAgent(calibration, flip_px=1.5, dt=DT)
