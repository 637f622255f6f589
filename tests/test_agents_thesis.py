"""The -thesis agents run eq. 3.39 and 3.42 with the RLS of eq. 3.54-3.55 as printed, and list
what they keep beyond them (``agents.factory.THESIS_KEEPS``)."""

from __future__ import annotations

from collections.abc import Callable

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents import RLSEstimator
from agents.estimators import condition_number
from agents.factory import THESIS_KEEPS, THESIS_VARIANTS

FloatArray = np.ndarray
Law = Callable[[agents.Agent, FloatArray, FloatArray, FloatArray, float], FloatArray]


def _eq_3_39(agent: agents.Agent, J: FloatArray, e: FloatArray, step: FloatArray, T: float):
    """u = -Kp J^+ (e_k + de_k/dt h_t), de_k/dt = -(s*_k - s*_{k-1}) / h_t (eq. 3.56)."""
    de_dt = -step / T
    return -agent.kp * np.linalg.pinv(J) @ (e + de_dt * T)


def _eq_3_42(agent: agents.Agent, J: FloatArray, e: FloatArray, step: FloatArray, T: float):
    """u = -(T J^T Q T J + L)^-1 T J^T Q (s_k - s*_{k+1}), s*_{k+1} = s*_k + step."""
    Q, L = agent.q * np.eye(J.shape[0]), agent.l * np.eye(J.shape[1])
    A = T * J.T @ Q @ (T * J) + L
    return -np.linalg.solve(A, T * J.T @ Q @ (e - step))


@pytest.mark.parametrize(
    ("name", "law"), [("rls-gauss-newton-thesis", _eq_3_39), ("rls-optimal-thesis", _eq_3_42)]
)
def test_the_thesis_agents_act_by_the_printed_law(name: str, law: Law) -> None:
    """On the PA10 circle, on every frame of the lap after probing: the action is the printed
    law computed by hand from the agent's own estimate J and the observation as seen (no
    prediction over the latency), clipped into the action space."""
    env = gym.make("uvs_gym/PA10Trajectory-v0", trajectory="circle", features="model")
    obs, info = env.reset(seed=0)
    agent = agents.make(name, env)
    agent.reset(obs, info)
    T = agent.dt
    low, high = env.action_space.low, env.action_space.high
    checked, prev_sd = 0, None
    while True:
        u = agent.act(obs, info)
        state = agent.copy_state()
        if info.get("on_trajectory") and state.started and prev_sd is not None:
            step = obs["desired_goal"] - prev_sd
            assert np.any(step != 0)  # the target moves on the lap
            e = obs["achieved_goal"] - obs["desired_goal"]
            expected = np.clip(law(agent, state.estimator.J, e, step, T), low, high)
            np.testing.assert_allclose(u, expected, rtol=1e-5, atol=1e-9)  # float32 actions
            checked += 1
        prev_sd = obs["desired_goal"].copy()
        obs, _, terminated, truncated, info = env.step(u)
        if terminated or truncated:
            break
    env.close()
    assert checked > 200, checked


def test_the_thesis_agents_have_no_guard_beyond_the_printed_equations() -> None:
    """No target-jump detector, prediction, integral, full feed-forward, sub-goal, sweep or
    homography transport; RLS without its covariance clip, condition or excitation guard."""
    env = gym.make("uvs_gym/PA10Trajectory-v0")
    for name in THESIS_VARIANTS.values():
        agent = agents.make(name, env)
        assert agent.jump_px is None and not agent.predictor and agent.ki == 0.0, name
        assert agent.max_turn is None and agent.flip_px is None and not agent.planar_points
        assert isinstance(agent.estimator, RLSEstimator) and not agent.estimator.guards
    assert not agents.make("rls-gauss-newton-thesis", env).feedforward
    assert agents.make("rls-gauss-newton", env).estimator.guards  # the default law keeps them
    env.close()


def test_rls_without_guards_is_eq_3_54_3_55_as_printed() -> None:
    """guards=False: every update is eq. 3.54-3.55, including joint steps below min_step and a
    covariance growing without bound (lambda^-k with no excitation), and an estimate far worse
    conditioned than max_cond; with the guards, the same data is refused or clipped."""
    lam, J0, P0 = 0.5, np.array([[2.0, 0.0], [0.0, 1.0]]), np.eye(2)
    rng = np.random.default_rng(7)
    steps = [np.zeros(2)] * 30 + [rng.normal(0.0, 1e-3, 2) for _ in range(5)]
    steps.append(np.array([1.0, 0.0]))
    literal = RLSEstimator(lam, max_cond=10.0, guards=False)
    guarded = RLSEstimator(lam, max_cond=10.0)
    for est in (literal, guarded):
        est.reset(J0, P0)
    J, P = J0.copy(), P0.copy()
    for h in steps:
        y = np.array([1e-6, 1e-6]) * h[0] + rng.normal(0.0, 1e-4, 2)  # J -> nearly singular
        Ph = P @ h
        denom = lam + h @ Ph
        J = J + np.outer(y - J @ h, Ph) / denom  # eq. 3.54
        P = (P - np.outer(Ph, Ph) / denom) / lam  # eq. 3.55
        literal.update(h, y)
        guarded.update(h, y)
        np.testing.assert_allclose(literal.J, J, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(literal.P, P, rtol=1e-9)
    assert np.linalg.eigvalsh(literal.P)[-1] > 1e6  # beyond the guarded clip at 1e3
    assert condition_number(literal.J) > 10.0  # beyond max_cond
    assert np.linalg.eigvalsh(guarded.P)[-1] <= 1e3 * (1 + 1e-9)
    assert not np.allclose(guarded.J, J)


def test_what_the_thesis_agents_keep_is_listed_with_a_reason() -> None:
    """THESIS_KEEPS: one entry per -thesis agent, each line 'kept: reason'; the probe and the
    latency alignment of the secants are among them, and eq. 3.42's predicted s*_{k+1} for the
    optimal law."""
    assert set(THESIS_KEEPS) == set(THESIS_VARIANTS.values())
    for name, lines in THESIS_KEEPS.items():
        assert lines and all(isinstance(line, str) for line in lines), name
        for line in lines:
            kept, _, reason = line.partition(": ")
            assert kept and reason, line
        text = " ".join(lines)
        assert "probing" in text and "latency" in text, name
    assert any("s*_{k+1}" in line for line in THESIS_KEEPS["rls-optimal-thesis"])
    assert not any("s*_{k+1}" in line for line in THESIS_KEEPS["rls-gauss-newton-thesis"])
