"""One episode runner for every agent: the comparison study, the tests and the SB3 evaluation.

It drives ``env`` with ``agent`` from ``reset(seed=...)`` to the end of the episode and
records what the thesis's tables and figures need. Evaluation may look at what agents may
not: the env's true error and, for the Jacobian-error figure, its true Jacobian.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from agents.base import Agent
from uvs_gym.profile import servoing_profile

FloatArray = NDArray[np.float64]


@dataclass
class Episode:
    """The record of one episode (index 0 is the state after ``reset``)."""

    seed: int
    time_s: FloatArray
    s: FloatArray  # observed features (T, m), px
    s_star: FloatArray  # desired features (T, m), px
    q: FloatArray  # encoder readings (T, n)
    actions: FloatArray  # (T - 1, n)
    true_error_px: FloatArray  # (T,)
    error_m: FloatArray  # (T,)
    valid: NDArray[np.bool_]  # (T,) features_valid
    on_trajectory: NDArray[np.bool_] | None  # (T,) for trajectory tasks
    jacobian_error: FloatArray | None  # (T,) ||J_est - J|| / ||J|| for estimating agents
    s_true: FloatArray | None = None  # (T, m) the true features each observation shows (NaN: lost)
    terminated: bool = False
    truncated: bool = False
    features_lost: bool = False
    success: bool = False
    failed: str | None = None  # the exception an agent or env raised, if any
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def final_true_error_px(self) -> float:
        return float(self.true_error_px[-1])


def _estimate(agent: Agent) -> FloatArray | None:
    """The agent's current Jacobian estimate; None before it has one (while probing)."""
    estimator = getattr(agent, "estimator", None)
    try:
        return None if estimator is None else np.array(estimator.J, dtype=float)
    except RuntimeError:
        return None


def _delayed(frames: list[FloatArray], latency: int) -> FloatArray:
    """``frames`` as observations ``latency`` frames late show them (the reset's at first)."""
    out = np.array(frames, dtype=float)
    return np.concatenate([out[:1].repeat(min(latency, len(out)), 0), out[: len(out) - latency]])


def run_episode(
    env: gym.Env,
    agent: Agent,
    seed: int,
    *,
    options: dict[str, Any] | None = None,
    max_steps: int | None = None,
    jacobian_error: bool = False,
    true_features: bool = False,
) -> Episode:
    """Run one episode; an exception inside it is recorded in ``Episode.failed``, not raised.

    ``jacobian_error``: also record the relative Frobenius error of the agent's Jacobian
    estimate against ``env.unwrapped.true_jacobian()`` at every step (model-free agents).
    ``true_features``: also record ``env.unwrapped.true_features()`` as each observation shows
    them, ``latency_frames`` late (``Episode.s_true``; in pixel mode: did the vision find the
    right features?).
    """
    rows: dict[str, list[Any]] = {k: [] for k in "tsgqemvojx"}
    actions: list[FloatArray] = []
    record = {"terminated": False, "truncated": False, "lost": False, "ok": False}
    failed = None

    def keep(obs: dict[str, FloatArray], info: dict[str, Any]) -> None:
        rows["t"].append(info["time_s"])
        rows["s"].append(obs["achieved_goal"])
        rows["g"].append(obs["desired_goal"])
        rows["q"].append(obs["observation"])
        rows["e"].append(info["true_error_px"])
        rows["m"].append(info["error_m"])
        rows["v"].append(info["features_valid"])
        rows["o"].append(info.get("on_trajectory", False))
        record["lost"] = bool(info["features_lost"])
        record["ok"] = bool(info["is_success"])
        if true_features:
            truth = env.unwrapped.true_features()  # type: ignore[attr-defined]
            rows["x"].append(np.full(len(obs["achieved_goal"]), np.nan) if truth is None else truth)
        if jacobian_error:
            estimate = _estimate(agent)
            truth = env.unwrapped.true_jacobian()  # type: ignore[attr-defined]
            rows["j"].append(
                np.nan
                if estimate is None
                else np.linalg.norm(estimate - truth) / np.linalg.norm(truth)
            )

    try:
        obs, info = env.reset(seed=seed, options=options)
        agent.reset(obs, info)
        keep(obs, info)
        while max_steps is None or len(actions) < max_steps:
            action = agent.act(obs, info)
            obs, _, terminated, truncated, info = env.step(action)
            actions.append(np.asarray(action, dtype=float))
            keep(obs, info)
            if terminated or truncated:
                record["terminated"], record["truncated"] = terminated, truncated
                break
    except Exception as exc:  # an agent or env failure ends this episode, not the study
        failed = f"{type(exc).__name__}: {exc}"
    n = env.action_space.shape[0] if env.action_space.shape else 0
    return Episode(
        seed=seed,
        time_s=np.array(rows["t"], dtype=float),
        s=np.array(rows["s"], dtype=float),
        s_star=np.array(rows["g"], dtype=float),
        q=np.array(rows["q"], dtype=float),
        actions=np.array(actions, dtype=float).reshape(-1, n),
        true_error_px=np.array(rows["e"], dtype=float),
        error_m=np.array(rows["m"], dtype=float),
        valid=np.array(rows["v"], dtype=bool),
        on_trajectory=np.array(rows["o"], dtype=bool) if any(rows["o"]) else None,
        jacobian_error=np.array(rows["j"], dtype=float) if jacobian_error else None,
        s_true=_delayed(rows["x"], servoing_profile(env).latency_frames) if true_features else None,
        terminated=bool(record["terminated"]),
        truncated=bool(record["truncated"]),
        features_lost=bool(record["lost"]),
        success=bool(record["ok"]) and failed is None,
        failed=failed,
    )
