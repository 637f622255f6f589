"""agents.planar: the homography fields of points on a plane and the transport of their
Jacobian, and the model-free agents' ``planar_points`` option that carries their estimate."""

from __future__ import annotations

import numpy as np
import pytest

from agents.controllers import GaussNewtonAgent
from agents.estimators import BroydenEstimator, RLSEstimator
from agents.planar import homography_fields, homography_transport
from uvs_gym.vision.camera import project_points

K = np.array([[800.0, 0.0, 160.0], [0.0, 780.0, 120.0], [0.0, 0.0, 1.0]])


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    a = axis / np.linalg.norm(axis)
    A = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(angle) * A + (1 - np.cos(angle)) * A @ A


def _plate(R: np.ndarray, t: np.ndarray, local: np.ndarray) -> np.ndarray:
    """Camera-frame points of a plate whose points are ``local`` (N, 2) in its own plane."""
    return np.column_stack([local, np.zeros(len(local))]) @ R.T + t


def _jacobian(P: np.ndarray, screws: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """d(pixels)/d(screw amount) for camera-frame points P moved by screws (v, w) fixed in the
    camera frame (central differences: each point moves by v + w x P)."""
    cols = []
    for v, w in screws:
        step = v + np.cross(w, P)
        plus, minus = project_points(P + eps * step, K), project_points(P - eps * step, K)
        cols.append(((plus - minus) / (2 * eps)).ravel())
    return np.column_stack(cols)


@pytest.fixture()
def scene() -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    local = rng.uniform(-0.04, 0.04, (6, 2))
    R = _rotation(np.array([1.0, 0.4, 0.0]), np.deg2rad(20))  # the plate tilted in view
    t = np.array([0.01, -0.02, 0.6])
    screws = rng.normal(size=(6, 2, 3)) * [[0.3], [1.0]]  # six axes' (v, w)
    return local, R, t, screws


def test_a_planar_motion_moves_the_points_within_the_fields(scene: tuple) -> None:
    """Every screw moves the plate's points by a combination of the eight fields; a
    non-planar scene (one point off the plane) does not."""
    local, R, t, screws = scene
    P = _plate(R, t, local)
    s = project_points(P, K).ravel()
    J = _jacobian(P, screws)
    B = homography_fields(s, s.reshape(-1, 2).mean(0), 37.0)
    inside = B @ np.linalg.lstsq(B, J, rcond=None)[0]
    assert np.abs(inside - J).max() < 1e-6 * np.abs(J).max()
    P_off = P.copy()
    P_off[0] += R[:, 2] * 0.05  # 5 cm off the plate's plane
    J_off = _jacobian(P_off, screws)
    s_off = project_points(P_off, K).ravel()
    B_off = homography_fields(s_off, s.reshape(-1, 2).mean(0), 37.0)
    residual = J_off - B_off @ np.linalg.lstsq(B_off, J_off, rcond=None)[0]
    assert np.abs(residual).max() > 1e-3 * np.abs(J_off).max()


def test_the_transport_is_exact_while_the_screws_and_the_plane_stay(scene: tuple) -> None:
    """Turned by 90 deg in its plane and shifted along it (the same plane, the same screws),
    the plate's Jacobian is the transported one to 1e-6 of its size (untransported: 6 %
    off); tilted out of its plane it is not."""
    local, R, t, screws = scene
    P0 = _plate(R, t, local)
    s0, J0 = project_points(P0, K).ravel(), _jacobian(P0, screws)
    turn = _rotation(np.array([0.0, 0.0, 1.0]), np.deg2rad(90))
    moved = _plate(R @ turn, t + R @ np.array([0.02, -0.01, 0.0]), local)
    s1, J1 = project_points(moved, K).ravel(), _jacobian(moved, screws)
    T = homography_transport(s0, s1)
    assert T is not None and T.shape == (12, 12)
    size = np.abs(J1).max()
    assert np.abs(T @ J0 - J1).max() < 1e-6 * size
    assert np.abs(J0 - J1).max() > 0.03 * size  # what the transport corrects
    tilted = _plate(_rotation(np.array([1.0, 0.0, 0.0]), np.deg2rad(15)) @ R, t, local)
    s2, J2 = project_points(tilted, K).ravel(), _jacobian(tilted, screws)
    T2 = homography_transport(s0, s2)
    assert T2 is not None and np.abs(T2 @ J0 - J2).max() > 1e-3 * size


def test_transports_compose_and_bad_points_are_refused() -> None:
    rng = np.random.default_rng(3)
    s0, s1, s2 = (rng.uniform(40, 280, 12) for _ in range(3))
    T01, T12 = homography_transport(s0, s1), homography_transport(s1, s2)
    T02 = homography_transport(s0, s2)
    assert T01 is not None and T12 is not None and T02 is not None
    np.testing.assert_allclose(T12 @ T01, T02, atol=1e-9 * np.abs(T02).max())
    line = np.column_stack([np.linspace(0, 100, 6), np.linspace(5, 55, 6)]).ravel()
    assert homography_transport(line, s1) is None  # collinear points: no fields to carry
    assert homography_transport(np.full(12, 3.0), s1) is None  # coincident points
    for bad, message in (
        ((s0[:6], s1[:6]), "at least 4 points"),
        ((s0[:11], s1[:11]), "at least 4 points"),
        ((s0, s1[:10]), "same points"),
        ((np.where(np.arange(12) == 3, np.nan, s0), s1), "s_from must be finite"),
        ((s0, s1.reshape(6, 2)), "s_to must be finite"),
    ):
        with pytest.raises(ValueError, match=message):
            homography_transport(*bad)


def test_an_estimator_transports_its_estimate_and_keeps_its_covariance() -> None:
    rng = np.random.default_rng(1)
    J0, T = rng.normal(size=(4, 2)), rng.normal(size=(4, 4))
    est = RLSEstimator()
    with pytest.raises(RuntimeError, match="reset"):
        est.transport(T)
    est.reset(J0, np.diag([2.0, 3.0]))
    P = est.P
    est.transport(T)
    np.testing.assert_allclose(est.J, T @ J0)
    np.testing.assert_array_equal(est.P, P)
    for bad in (np.eye(3), np.full((4, 4), np.inf)):
        with pytest.raises(ValueError, match="T must"):
            est.transport(bad)


def _turned(q: np.ndarray, base: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Points shifted by (q1, q2) (upstream axes) and turned by q0 about their centre moved
    with them: q0's screw moves with q1, q2, so only q0 keeps every screw in place."""
    c, s = np.cos(q[0]), np.sin(q[0])
    return ((base - centre) @ np.array([[c, s], [-s, c]]) + centre + q[1:]).ravel()


def _true_jacobian(q: np.ndarray, base: np.ndarray, centre: np.ndarray) -> np.ndarray:
    eps = 1e-7
    cols = [
        (_turned(q + d, base, centre) - _turned(q - d, base, centre)) / (2 * eps)
        for d in np.eye(3) * eps
    ]
    return np.column_stack(cols)


TURN_BASE = np.random.default_rng(2).uniform(80, 240, (5, 2))  # five points, turned below
TURN_CENTRE = TURN_BASE.mean(0)


def _turn(agent: GaussNewtonAgent) -> np.ndarray:
    """Reset ``agent`` on the points at q = 0 and show them turned by 9 deg a frame for 10
    frames (q1 = q2 = 0, every screw in place); the last q."""
    goal = _turned(np.zeros(3), TURN_BASE, TURN_CENTRE)
    for k in range(11):
        q = np.array([np.deg2rad(9.0 * k), 0.0, 0.0])
        obs = {
            "observation": q,
            "achieved_goal": _turned(q, TURN_BASE, TURN_CENTRE),
            "desired_goal": goal,
        }
        agent.reset(obs, {}) if k == 0 else agent.act(obs, {"features_valid": True})
    return q


@pytest.mark.parametrize("estimator", [RLSEstimator, BroydenEstimator])
def test_planar_points_carries_the_agents_estimate_through_a_turn(estimator: type) -> None:
    """The agent is handed the true J at the start and cannot update it (a huge
    ``min_step_px``); turned by 90 deg in 10 frames, with ``planar_points`` its estimate is
    the true J of the turned points, without it still the first one (off by its own size)."""
    J0 = _true_jacobian(np.zeros(3), TURN_BASE, TURN_CENTRE)
    ends = {}
    for planar in (True, False):
        agent = GaussNewtonAgent(estimator(), J0=J0, min_step_px=1e9, planar_points=planar, kp=1.0)
        q = _turn(agent)
        assert agent.estimator.n_updates == 0
        ends[planar] = agent.estimator.J
    J_end = _true_jacobian(q, TURN_BASE, TURN_CENTRE)
    size = np.abs(J_end).max()
    assert np.abs(ends[True] - J_end).max() < 1e-6 * size
    assert np.abs(ends[False] - J_end).max() > 0.5 * size
    np.testing.assert_array_equal(ends[False], J0)


@pytest.mark.parametrize("estimator", [RLSEstimator, BroydenEstimator])
def test_each_secant_meets_the_estimate_carried_to_its_middle(estimator: type) -> None:
    """Updated at every frame of the same turn, the estimate stays within 1 % of the true J:
    each secant is compared with J carried to its middle (the midpoint rule; at its end the
    estimate drifts 8 % off, measured)."""
    agent = GaussNewtonAgent(
        estimator(),
        J0=_true_jacobian(np.zeros(3), TURN_BASE, TURN_CENTRE),
        min_step_px=1e-3,
        planar_points=True,
    )
    q = _turn(agent)
    assert agent.estimator.n_updates == 9
    J_end = _true_jacobian(q, TURN_BASE, TURN_CENTRE)
    assert np.abs(agent.estimator.J - J_end).max() < 0.01 * np.abs(J_end).max()


def test_planar_points_needs_four_points_and_a_flag() -> None:
    agent = GaussNewtonAgent(RLSEstimator(), J0=np.ones((6, 3)), planar_points=True)
    obs = {"observation": np.zeros(3), "achieved_goal": np.arange(6.0), "desired_goal": np.zeros(6)}
    with pytest.raises(ValueError, match="planar_points needs point features"):
        agent.reset(obs, {})
    with pytest.raises(ValueError, match="planar_points must be True or False"):
        GaussNewtonAgent(RLSEstimator(), J0=np.ones((8, 3)), planar_points=1)  # type: ignore[arg-type]
