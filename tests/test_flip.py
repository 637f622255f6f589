"""The tilt sweep's frame limit (agents.flip): a sweep whose tilt does not respond ends."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.linalg import null_space

from agents.controllers import GaussNewtonAgent
from agents.estimators import BroydenEstimator
from agents.flip import (
    AVERAGE_FRAMES,
    CHECK_FRAMES,
    CHECK_RAD,
    MAX_SWEEP_RAD,
    SWEEP_RATE,
    TiltFlip,
    check_flip_px,
    displacement_basis,
    frame_limit,
    outside,
    tilt_direction,
)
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
    flip = sweeps._state.memory["tilt sweep"]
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


# --- the sweep driven directly, with synthetic errors (agents.flip's module docstring) ---

KP = 0.6 * np.eye(6)
NA_UNIT = NON_AFFINE / np.linalg.norm(NON_AFFINE)  # unit, outside every affine map of SQUARE
SHEAR = np.array([-1.0, 1.0, 1.0, 1.0, 1.0, -1.0, -1.0, -1.0]) / np.sqrt(8)  # (x, -y): affine
SIM, AFF = displacement_basis(SQUARE, False), displacement_basis(SQUARE, True)
SWEEP_DT = 0.035  # no multiple of the sweep's step (0.014 rad) is CHECK_RAD or MAX_SWEEP_RAD
QUAD = np.array([100.0, 120.0, 260.0, 140.0, 240.0, 280.0, 130.0, 230.0])  # a generic quad


def _displaced(s: np.ndarray, A: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The displacement of the points ``s`` by the affine map x -> c + A (x - c) + t."""
    p = s.reshape(-1, 2)
    c = p.mean(axis=0)
    return ((p - c) @ A.T + c + t - p).ravel()


def _drive(
    e_of: Callable[[float, TiltFlip], np.ndarray],
    flip_px: float = 1.0,
    q0: np.ndarray | None = None,
) -> tuple[TiltFlip, float, list[np.ndarray], np.ndarray | None]:
    """Joints that follow the sweep's commands exactly from ``q0``; the error at each frame
    is ``e_of(a, flip)``, ``a`` how far along the sweep's first direction the joints are.
    Returns the flip, ``a`` at its last frame, the commands and that first direction."""
    J, flip = _jacobian(), TiltFlip(flip_px, SWEEP_DT)
    q = np.zeros(6) if q0 is None else q0.copy()
    start, v0, a, commands = q.copy(), None, 0.0, []
    for _ in range(AVERAGE_FRAMES + flip.limit):
        a = 0.0 if v0 is None else float(v0 @ (q - start))
        u = flip.step(q, SQUARE, e_of(a, flip), J, KP)
        if v0 is None and flip.v is not None:
            v0 = flip.v.copy()
        if flip.phase == "done":
            break
        if u is not None:
            commands.append(u)
            q = q + u * SWEEP_DT
    return flip, a, commands, v0


@pytest.mark.parametrize(("scale", "flip_px"), [(12.0, 1.0), (0.3, 0.1)])
def test_the_wrong_side_turns_round_and_the_sweep_ends_max_sweep_rad_on_the_other(
    scale: float, flip_px: float
) -> None:
    """A non-affine error that grows along the first direction: the robot holds still for
    the check (CHECK_FRAMES samples, the last one deciding), turns round and ends at the far
    side, MAX_SWEEP_RAD beyond the start on the other side; an error that only falls there
    is no "fallen" end (also when it is below 0.5 px, scale 0.3)."""
    flip, a, commands, _ = _drive(lambda a, f: scale * NA_UNIT * (1.0 + 0.1 * a), flip_px)
    assert flip.turned and flip.sign == -1.0 and flip.ended == "far side"
    assert -MAX_SWEEP_RAD - 2 * SWEEP_RATE * SWEEP_DT < a < -MAX_SWEEP_RAD
    assert len(flip.check) == CHECK_FRAMES
    assert sum(not u.any() for u in commands) == CHECK_FRAMES - 1


def test_the_turn_round_forgets_the_wrong_sides_rise() -> None:
    """The error rises to 4 times its start by the check on the wrong side, and on the
    other side falls slowly below its start from the start on: that rise was on the side
    left behind, so no "fallen" end past the start; the sweep runs on to the far side,
    MAX_SWEEP_RAD beyond the start."""
    flip, a, _, _ = _drive(lambda a, f: 12.0 * NA_UNIT * (1.0 + (20.0 if a > 0 else 0.1) * a))
    assert flip.turned and flip.sign == -1.0 and flip.ended == "far side"
    assert -MAX_SWEEP_RAD - 2 * SWEEP_RATE * SWEEP_DT < a < -MAX_SWEEP_RAD


def test_a_rise_and_fall_of_the_non_similarity_error_ends_the_sweep_fallen() -> None:
    """The right side (the error falls at the check): the sweep goes on; the error rises to
    2.5 times its start and falls back below it at a = 0.725 rad: the sweep ends there."""
    f = lambda a, _: 12.0 * NA_UNIT * np.interp(a, [0, 0.2, 0.5, 0.8], [1, 0.8, 2.5, 0.5])  # noqa: E731
    flip, a, _, _ = _drive(f)
    assert flip.turned and flip.sign == 1.0 and flip.ended == "fallen"
    assert 0.725 < a < 0.725 + 2 * SWEEP_RATE * SWEEP_DT


def test_the_sign_check_averages_the_non_affine_error_of_the_second_half_of_its_hold() -> None:
    """During the hold, a transient (4 times the start) in the first half and a large shear
    (affine, no mirror) in the second do not turn the sweep round: the non-affine error of
    the second half is below its start."""

    def e_of(a: float, flip: TiltFlip) -> np.ndarray:
        if flip.turned or a <= CHECK_RAD:
            return 12.0 * NA_UNIT * (1.0 - 0.5 * a)
        if len(flip.check) < CHECK_FRAMES // 2:
            return 48.0 * NA_UNIT
        return 10.8 * NA_UNIT + 30.0 * SHEAR

    flip, _, _, _ = _drive(e_of)
    assert flip.turned and flip.sign == 1.0


def test_the_sweep_moves_at_sweep_rate_from_its_first_frame_and_holds_past_check_rad() -> None:
    """From encoders away from 0: every command before the hold moves SWEEP_RATE along the
    sweep's direction, and the hold starts within one frame past CHECK_RAD."""
    e0 = 12.0 * NA_UNIT
    q0 = 0.5 * tilt_direction(SIM, AFF, _jacobian(), e0) + 0.3
    positions: list[float] = []

    def e_of(a: float, _: TiltFlip) -> np.ndarray:
        positions.append(a)
        return e0 * (1.0 - 0.5 * a)

    _, _, commands, v0 = _drive(e_of, q0=q0)
    assert v0 is not None
    moving = next(i for i, u in enumerate(commands) if not u.any())
    np.testing.assert_allclose([v0 @ u for u in commands[:moving]], SWEEP_RATE, rtol=1e-9)
    at_hold = positions[AVERAGE_FRAMES - 1 + moving]
    assert CHECK_RAD < at_hold <= CHECK_RAD + SWEEP_RATE * SWEEP_DT * (1 + 1e-9)


def _swept(e: np.ndarray, J: np.ndarray) -> tuple[TiltFlip, np.ndarray]:
    """A flip triggered by the constant error ``e`` (at SQUARE, estimate ``J``, encoders 0)
    and its first command."""
    flip, u = TiltFlip(1.0, DT), None
    for _ in range(AVERAGE_FRAMES):
        u = flip.step(np.zeros(6), SQUARE, e, J, KP)
    assert u is not None
    return flip, u


def test_the_similarity_part_of_the_error_is_servoed_at_the_gain_meanwhile() -> None:
    """The sweep's command moves the similarity part of the error by -kp times itself (the
    tilt moves none of it) and the tilt by SWEEP_RATE."""
    J = _jacobian()
    e_sim = _displaced(SQUARE, np.eye(2) + [[0.02, -0.03], [0.03, 0.02]], np.array([2.0, -1.0]))
    flip, u = _swept(12.0 * NA_UNIT + e_sim, J)
    assert flip.v is not None
    np.testing.assert_allclose(SIM @ (SIM.T @ (J @ u)), -0.6 * e_sim, atol=1e-9)
    assert flip.v @ u == pytest.approx(SWEEP_RATE, rel=1e-9)


def test_a_similarity_the_estimate_hardly_moves_is_not_servoed() -> None:
    """An estimate that moves one similarity 1e-9 times as much as the others: its error is
    left alone (pinv's rcond), not chased at 1e9 times the joint speed."""
    J = _jacobian()
    U, sv, Vt = np.linalg.svd(SIM.T @ J, full_matrices=False)
    J = J + SIM @ U[:, -1:] * (sv[-1] * (1e-9 - 1.0)) @ Vt[-1:]
    _, u = _swept(12.0 * NA_UNIT + 2.0 * SIM @ U[:, -1], J)
    assert float(np.linalg.norm(u)) < 2 * SWEEP_RATE


def test_the_direction_follows_the_tilts_of_a_new_estimate_as_a_unit_vector() -> None:
    J = _jacobian()
    flip, _ = _swept(12.0 * NA_UNIT, J)
    J2 = J + np.random.default_rng(4).normal(0.0, 40.0, J.shape)
    flip.step(np.zeros(6), SQUARE, 12.0 * NA_UNIT, J2, KP)
    assert flip.v is not None
    assert float(np.linalg.norm(flip.v)) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(SIM.T @ J2 @ flip.v, 0.0, atol=1e-9)


@pytest.mark.parametrize("scale", [1e-6, 12.0, 1e6])
def test_the_sweep_starts_along_the_tilt_that_most_reduces_the_non_affine_error(
    scale: float,
) -> None:
    """With a shear and a similarity part in the error too: of all unit tilts (the null
    space of the similarity rows of J), the first direction is the steepest descent of the
    non-affine error by J's linear model, a unit vector whatever the error's size."""
    J = _jacobian()
    e_sim = _displaced(SQUARE, np.eye(2) + [[0.01, -0.02], [0.02, 0.01]], np.array([1.0, 1.0]))
    e = scale * (NA_UNIT + 0.8 * SHEAR + e_sim / 12.0)
    flip = TiltFlip(1e-9, DT)
    for _ in range(AVERAGE_FRAMES):
        flip.step(np.zeros(6), SQUARE, e, J, KP)
    assert flip.phase == "sweep" and flip.v is not None
    T = null_space(SIM.T @ J)
    angles = np.linspace(0.0, 2 * np.pi, 3600, endpoint=False)
    tilts_ = T @ np.vstack([np.cos(angles), np.sin(angles)])
    rate = lambda w: outside(AFF, J @ w).T @ outside(AFF, e)  # noqa: E731  d/dt ||na||^2 / 2
    for v in (flip.v, tilt_direction(SIM, AFF, J, e)):
        assert float(np.linalg.norm(v)) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(SIM.T @ J @ v, 0.0, atol=1e-9 * np.abs(J).max())
        assert rate(v) < 0 and rate(v) <= rate(tilts_).min() + 1e-9 * abs(rate(v))


def test_the_watch_triggers_at_average_frames_of_a_mirror_and_starts_from_their_mean() -> None:
    """A constant non-affine error of 12 px (flip_px 1): no trigger before AVERAGE_FRAMES
    frames, the trigger at that frame, and the sweep's start the mean over them."""
    flip, J = TiltFlip(1.0, DT), _jacobian()
    fired = [flip.mirrored(SQUARE, 12.0 * NA_UNIT) for _ in range(AVERAGE_FRAMES)]
    assert fired == [False] * (AVERAGE_FRAMES - 1) + [True]
    flip.begin(np.zeros(6), SQUARE, 12.0 * NA_UNIT, J)
    assert flip.phase == "sweep" and flip.start_na == pytest.approx(12.0)
    assert flip.start_ns == pytest.approx(12.0) and flip.peak_ns == flip.start_ns


@pytest.mark.parametrize(
    "e",
    [
        30.0 * SHEAR,  # an affine error, however large, is no mirror
        0.5 * NA_UNIT,  # all of it non-affine, but below flip_px
        5.0 * NA_UNIT + 100.0 * SHEAR,  # above flip_px, below PERSPECTIVE_SHARE of ||e||
    ],
    ids=["affine", "below flip_px", "small share"],
)
def test_the_watch_does_not_trigger_without_a_large_non_affine_share(e: np.ndarray) -> None:
    flip = TiltFlip(1.0, DT)
    assert not any(flip.mirrored(SQUARE, e) for _ in range(3 * AVERAGE_FRAMES))


def test_the_frame_limit_is_twice_the_longest_planned_sweep_plus_the_check() -> None:
    """1.5 rad at 0.4 rad/s, twice, at 25 Hz: 187.5 -> 188 frames, plus 12."""
    assert frame_limit(0.04) == 200
    assert TiltFlip(1.0, 0.04).limit == 200


@pytest.mark.parametrize("flip_px", [0.0, -1.0, float("inf"), float("nan")])
def test_a_bad_flip_px_is_refused(flip_px: float) -> None:
    with pytest.raises(ValueError, match=r"^flip_px must be a finite number > 0"):
        check_flip_px(flip_px)


def test_a_good_flip_px_is_a_float_and_none_stays_none() -> None:
    assert check_flip_px(None) is None
    value = check_flip_px(5)
    assert type(value) is float and value == 5.0


def test_the_bases_span_the_similarity_and_affine_displacements_of_the_points() -> None:
    """At a generic quadrilateral: orthonormal columns, 4 and 6; a similarity's displacement
    (turn, scale, shift) lies in both, an affine map's in the affine one only, a
    homography's in neither."""
    sim, aff = displacement_basis(QUAD, False), displacement_basis(QUAD, True)
    np.testing.assert_allclose(sim.T @ sim, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(aff.T @ aff, np.eye(6), atol=1e-12)
    similarity = _displaced(QUAD, np.array([[1.05, -0.1], [0.1, 1.05]]), np.array([3.0, -2.0]))
    affine = _displaced(QUAD, np.array([[1.0, 0.1], [0.0, 0.95]]), np.array([1.0, 1.0]))
    p = np.column_stack([QUAD.reshape(-1, 2), np.ones(4)]) @ np.array(
        [[1.0, 0.0, 1e-4], [0.0, 1.0, 2e-4], [0.0, 0.0, 1.0]]
    )
    homography = (p[:, :2] / p[:, 2:] - QUAD.reshape(-1, 2)).ravel()
    for B in (sim, aff):
        np.testing.assert_allclose(outside(B, similarity), 0.0, atol=1e-9)
    np.testing.assert_allclose(outside(aff, affine), 0.0, atol=1e-9)
    assert np.linalg.norm(outside(sim, affine)) > 1.0
    assert np.linalg.norm(outside(aff, homography)) > 1.0


def test_outside_removes_the_column_space() -> None:
    B = np.array([[1.0], [0.0], [0.0]])
    np.testing.assert_array_equal(outside(B, np.array([1.0, 2.0, 3.0])), [0.0, 2.0, 3.0])
    np.testing.assert_array_equal(outside(B, np.eye(3)), np.diag([0.0, 1.0, 1.0]))
