"""The model-free agents' arguments: each bad one refused with a ValueError naming it and its
bound, each boundary value accepted; the weights (Kp, Q, L) as scalars, vectors or matrices."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gymnasium import spaces

from agents import GaussNewtonAgent, OptimalAgent, RLSEstimator
from agents.laws import weight as _weight

J0 = np.eye(2)
SPACE = spaces.Box(-1.0, 2.0, (2,), np.float64)  # asymmetric: 10 % of the high bound is 0.2

INTEGERS = [("probe_frames", 1), ("settle_frames", 0), ("feature_delay", 0)]
NUMBERS = ["probe_px", "min_step_px", "jump_px", "jump_ratio"]  # finite and >= 0


def _agent(**kwargs: Any) -> GaussNewtonAgent:
    return GaussNewtonAgent(RLSEstimator(), **{"J0": J0, **kwargs})


@pytest.mark.parametrize(("name", "low"), INTEGERS)
@pytest.mark.parametrize("bad", ["below", True, False, 1.0, 2.5, "3", None])
def test_frame_counts_are_integers_from_their_lower_bound(name: str, low: int, bad: Any) -> None:
    value = low - 1 if bad == "below" else bad
    # feature_delay may be None (the probe measures it), but not with J0 given (no probe)
    none = " or None" if name == "feature_delay" and bad is not None else ""
    with pytest.raises(ValueError, match=rf"^{name} must be an integer >= {low}{none}, got "):
        _agent(**{name: value})


@pytest.mark.parametrize(("name", "low"), INTEGERS)
def test_frame_counts_accept_their_lower_bound_and_numpy_integers(name: str, low: int) -> None:
    for value in (low, low + 1, np.int64(low), np.int32(low + 2)):
        agent = _agent(**{name: value})
        assert getattr(agent, name) == value and type(getattr(agent, name)) is int


@pytest.mark.parametrize("bad", ["yes", 1, 0, None, np.array([True])])
def test_predictor_is_a_bool(bad: Any) -> None:
    with pytest.raises(ValueError, match=r"^predictor must be True or False, got "):
        _agent(predictor=bad)


def test_predictor_accepts_python_and_numpy_bools() -> None:
    for value in (True, False, np.bool_(True), np.bool_(False)):
        agent = _agent(predictor=value)
        assert agent.predictor is bool(value)


@pytest.mark.parametrize(
    "bad", [0.0, [0.1, 0.0], [0.0, -0.1], np.nan, [0.1, np.nan], np.inf, [-np.inf, 0.1]]
)
def test_probe_speed_is_finite_and_non_zero(bad: Any) -> None:
    with pytest.raises(ValueError, match=r"^probe_speed must be finite and non-zero, got "):
        GaussNewtonAgent(RLSEstimator(), probe_speed=bad)


@pytest.mark.parametrize("good", [1.0, -0.1, [0.1, 1.0], [-1.0, 1e-9], [1.0, 1.0]])
def test_probe_speed_accepts_any_finite_non_zero_speed_of_either_sign(good: Any) -> None:
    agent = GaussNewtonAgent(RLSEstimator(), probe_speed=good)
    np.testing.assert_array_equal(agent.probe_speed, good)


def test_the_default_probe_speed_is_a_tenth_of_the_high_bound() -> None:
    agent = GaussNewtonAgent(RLSEstimator(), action_space=SPACE)
    np.testing.assert_allclose(agent.probe_speed, [0.2, 0.2])
    assert _agent(action_space=SPACE).probe_speed is None  # J0 given: no probe
    with pytest.raises(ValueError, match=r"^give J0, probe_speed or action_space"):
        GaussNewtonAgent(RLSEstimator())


@pytest.mark.parametrize("name", NUMBERS)
@pytest.mark.parametrize("bad", [-1e-12, -5.0, np.nan, np.inf, -np.inf, True, False])
def test_pixel_thresholds_are_finite_and_not_negative(name: str, bad: Any) -> None:
    with pytest.raises(ValueError, match=rf"^{name} must be a finite number >= 0, got "):
        _agent(**{name: bad})


@pytest.mark.parametrize("name", NUMBERS)
def test_pixel_thresholds_accept_zero_and_positive_values(name: str) -> None:
    for value in (0.0, 0, 1e-12, 7.5, np.float32(2.0)):
        assert getattr(_agent(**{name: value}), name) == value
    if name != "jump_ratio":  # None: no check (jump_px: no discontinuity handling)
        assert getattr(_agent(**{name: None}), name) is None


@pytest.mark.parametrize("bad", [0.0, -1e-9, -30.0, np.nan, np.inf])
def test_max_turn_is_a_finite_angle_above_zero(bad: float) -> None:
    with pytest.raises(ValueError, match=r"^max_turn_deg must be a finite angle > 0 or None"):
        _agent(max_turn_deg=bad)


def test_max_turn_accepts_any_positive_angle_in_degrees() -> None:
    assert _agent(max_turn_deg=1e-9).max_turn == pytest.approx(np.deg2rad(1e-9))
    assert _agent(max_turn_deg=90).max_turn == pytest.approx(np.pi / 2)
    assert _agent(max_turn_deg=None).max_turn is None


def test_a_given_p0_starts_every_episode_and_is_checked_at_once() -> None:
    """P0 with J0: each episode's estimator starts from it (not the estimator's default); a
    P0 the estimator cannot take is refused when the agent is made, naming it."""
    J, P0 = np.diag([2.0, 4.0]), [[3.0, 1.0], [1.0, 2.0]]
    agent = GaussNewtonAgent(RLSEstimator(), J0=J, P0=P0)
    sd = np.zeros(2)
    for _episode in range(2):
        q = np.zeros(2)
        agent.reset({"observation": q, "achieved_goal": J @ q + 5.0, "desired_goal": sd})
        np.testing.assert_allclose(agent.estimator.P, P0, rtol=1e-12)
        for k in range(1, 4):  # moves on J: the covariance shrinks
            q = q + 0.1 * np.array([1.0, -0.5 * k])
            agent.act({"observation": q, "achieved_goal": 1.5 * J @ q + 5.0, "desired_goal": sd})
        assert agent.estimator.n_updates > 0 and not np.allclose(agent.estimator.P, P0)
    for bad, message in (
        ([[1.0, 0.0], [0.0, -1.0]], "be symmetric positive definite"),
        (np.eye(3), "have shape"),
        ([[np.nan, 0.0], [0.0, 1.0]], "be finite"),
    ):
        with pytest.raises(ValueError, match=rf"^P0 must {message}"):
            GaussNewtonAgent(RLSEstimator(), J0=J, P0=bad)


# -- the weights -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("make", "message"),
    [
        (lambda w: _agent(kp=w), "kp"),
        (lambda w: OptimalAgent(RLSEstimator(), q=w, J0=J0), "q"),
        (lambda w: OptimalAgent(RLSEstimator(), l=w, J0=J0), "l"),
    ],
)
@pytest.mark.parametrize(
    "bad",
    [
        *(None, np.nan, np.inf, [1.0, np.nan], [[1.0, 0.0], [0.0, np.inf]], np.ones((2, 2, 2))),
        *("0.5", ["0.5", "0.3"], True, [True, True], [[1.0, 0.0], [0.0]]),  # not real numbers
    ],
)
def test_weights_are_finite_scalars_vectors_or_matrices(make: Any, message: str, bad: Any) -> None:
    with pytest.raises(ValueError, match=rf"^{message} must be a finite scalar, vector or matrix"):
        make(bad)


def test_scalar_weights_are_positive_and_l_may_be_zero() -> None:
    for w in (0.0, -1e-9, -1.0):
        with pytest.raises(ValueError, match=r"^kp must be > 0, got "):
            _agent(kp=w)
        with pytest.raises(ValueError, match=r"^q must be > 0, got "):
            OptimalAgent(RLSEstimator(), q=w, J0=J0)
    for w in (-1e-9, -1.0):
        with pytest.raises(ValueError, match=r"^l must be >= 0, got "):
            OptimalAgent(RLSEstimator(), l=w, J0=J0)
    for w in ([0.5, 0.0], [0.5, -1.0]):  # a vector is a diagonal: each entry, the same
        with pytest.raises(ValueError, match=r"^kp must be > 0, got "):
            _agent(kp=w)
        with pytest.raises(ValueError, match=r"^q must be > 0, got "):
            OptimalAgent(RLSEstimator(), q=w, J0=J0)
    with pytest.raises(ValueError, match=r"^l must be >= 0, got "):
        OptimalAgent(RLSEstimator(), l=[0.5, -1e-9], J0=J0)
    assert OptimalAgent(RLSEstimator(), l=[0.0, 0.5], J0=J0).l == [0.0, 0.5]
    for w in (1e-9, 0.5, 1.0, 3.0, 2):
        assert _agent(kp=w).kp == w
        assert OptimalAgent(RLSEstimator(), q=w, l=w, J0=J0).q == w
    assert OptimalAgent(RLSEstimator(), l=0.0, J0=J0).l == 0.0


def test_vector_and_matrix_gains_enter_the_law_as_given() -> None:
    """A (n,) Kp is a diagonal, a (n, n) one a full gain: u = -Kp J^+ e (static target)."""
    obs = {"observation": np.zeros(2), "achieved_goal": np.array([4.0, -2.0])}
    obs["desired_goal"] = np.zeros(2)
    J = np.array([[2.0, 0.0], [1.0, 4.0]])
    full = np.array([[0.5, 0.1], [0.0, 0.3]])
    for kp, gain in (([0.5, 0.3], np.diag([0.5, 0.3])), (full, full), (0.4, 0.4 * np.eye(2))):
        agent = GaussNewtonAgent(RLSEstimator(), kp=kp, J0=J)
        assert agent.kp is kp
        agent.reset(obs)
        expected = -gain @ np.linalg.solve(J, obs["achieved_goal"])
        np.testing.assert_allclose(agent.act(obs), expected, rtol=1e-12)


def test_a_weight_becomes_a_square_matrix_of_the_size() -> None:
    np.testing.assert_array_equal(_weight("w", 2.0, 3), 2.0 * np.eye(3))
    np.testing.assert_array_equal(_weight("w", [1.0, 2.0, 3.0], 3), np.diag([1.0, 2.0, 3.0]))
    full = np.arange(9.0).reshape(3, 3)
    np.testing.assert_array_equal(_weight("w", full, 3), full)
    bad = [[1.0, 2.0], np.ones((2, 2)), np.ones((3, 2)), np.ones(9), np.nan, [1.0, np.inf, 1.0]]
    bad += [np.full((3, 3), np.nan), np.ones((3, 3, 1))]
    for w in bad:
        with pytest.raises(ValueError, match=r"^w must be a finite scalar, \(3,\) or \(3, 3\)"):
            _weight("w", w, 3)
