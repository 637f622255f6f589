"""Model-free agents on a delayed linear plant: secant pairing under latency and dropped frames,
and the prediction over the delay (``agents.controllers``)."""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
import pytest

from agents import (
    BroydenEstimator,
    GaussNewtonAgent,
    KalmanEstimator,
    OptimalAgent,
    RLSEstimator,
)
from agents.controllers import ModelFreeAgent

T = 1 / 30
J_TRUE = np.array([[300.0, -80.0], [60.0, 250.0]])  # px / rad


class DelayedLinearPlant:
    """s_k = J q_{k-d}: encoders now, features ``delay`` frames old; a dropped frame holds the
    last valid measurement (``features_valid`` False), as the uvs_gym envs do."""

    def __init__(self, delay: int, dropout: float, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.delay, self.dropout = delay, dropout
        self.q = np.zeros(2)
        self.k = 0
        first = (J_TRUE @ self.q, True)
        self.line: deque[tuple[np.ndarray, bool]] = deque([first] * (delay + 1), delay + 1)
        self.last = first[0]

    def target(self) -> np.ndarray:
        """A circle of 20 px radius, one lap in 3 s: persistent excitation in both axes."""
        w = 2 * np.pi / 3.0
        return 20.0 * np.array([np.cos(w * self.k * T) - 1.0, np.sin(w * self.k * T)])

    def observe(self) -> tuple[dict[str, np.ndarray], dict[str, bool]]:
        s, valid = self.line[0]
        obs = {"observation": self.q.copy(), "achieved_goal": s, "desired_goal": self.target()}
        return obs, {"features_valid": valid}

    def step(self, u: np.ndarray) -> None:
        self.q = self.q + u * T
        self.k += 1
        dropped = self.k > 5 and self.rng.random() < self.dropout
        if not dropped:
            self.last = J_TRUE @ self.q
        self.line.append((self.last, not dropped))


def _run(
    agent: ModelFreeAgent, delay: int, dropout: float, seed: int = 0, frames: int = 1200
) -> dict[str, float]:
    """Relative Jacobian error at the end and mean tracking error over the last lap."""
    plant = DelayedLinearPlant(delay, dropout, seed)
    obs, info = plant.observe()
    agent.reset(obs, info)
    errors = []
    for _ in range(frames):
        plant.step(agent.act(obs, info))
        obs, info = plant.observe()
        errors.append(np.linalg.norm(J_TRUE @ plant.q - plant.target()))
    j_err = np.linalg.norm(agent.estimator.J - J_TRUE) / np.linalg.norm(J_TRUE)
    return {"jacobian": float(j_err), "tracking": float(np.mean(errors[-90:]))}


J0 = J_TRUE @ np.array([[1.3, 0.2], [-0.1, 0.8]])  # 30 % off, skewed
AGENTS: dict[str, Callable[[int, bool], ModelFreeAgent]] = {
    "rls-gauss-newton": lambda d, p: GaussNewtonAgent(
        RLSEstimator(0.96), 4.0, True, J0=J0, dt=T, feature_delay=d, predictor=p
    ),
    "rls-optimal": lambda d, p: OptimalAgent(
        RLSEstimator(0.96), 1.0, 1e2, J0=J0, dt=T, feature_delay=d, predictor=p
    ),
    "broyden-gauss-newton": lambda d, p: GaussNewtonAgent(
        BroydenEstimator(), 4.0, True, J0=J0, dt=T, feature_delay=d, predictor=p
    ),
    "kalman-gauss-newton": lambda d, p: GaussNewtonAgent(
        KalmanEstimator(q=1.0, r=1e-6, p0=1e3), 4.0, True, J0=J0, dt=T, feature_delay=d
    ),
}


# every model-free agent of the factory: the four laws with prediction, and the thesis's
# variants (the law as printed, ``predictor=False``) of the two RLS ones
LAWS = [(name, True) for name in AGENTS] + [("rls-gauss-newton", False), ("rls-optimal", False)]


@pytest.mark.parametrize("delay", [0, 1, 2, 3])
@pytest.mark.parametrize(("name", "predictor"), LAWS)
def test_estimate_converges_to_the_true_jacobian_under_latency(
    name: str, predictor: bool, delay: int
) -> None:
    """Each secant pairs the feature change with the joint step of the frames it came from:
    with the right pairing the estimate is exact on a linear plant, for any latency (2 %)."""
    result = _run(AGENTS[name](delay, predictor), delay, 0.0)
    assert result["jacobian"] < 0.02, result


@pytest.mark.parametrize("name", list(AGENTS))
def test_dropped_frames_do_not_break_the_pairing(name: str) -> None:
    """Latency 2 with 30 % of the frames dropped: the joint step of each secant spans the same
    camera frames as its feature change, so the estimate converges as well as without."""
    clean = _run(AGENTS[name](2, True), 2, 0.0)
    for seed in range(3):
        dropped = _run(AGENTS[name](2, True), 2, 0.3, seed)
        assert dropped["jacobian"] < max(0.02, 2 * clean["jacobian"]), (clean, dropped)


@pytest.mark.parametrize("delay", [1, 2, 3])
def test_prediction_removes_the_latency_lag(delay: int) -> None:
    """Without prediction a tracker lags its target by the d frames of latency; predicting the
    features over the delay from the encoders and J removes that lag."""
    thesis = _run(AGENTS["rls-gauss-newton"](delay, False), delay, 0.0)
    predicted = _run(AGENTS["rls-gauss-newton"](delay, True), delay, 0.0)
    speed_px = 20.0 * 2 * np.pi / 3.0 * T  # target motion per frame
    assert thesis["tracking"] > 0.8 * delay * speed_px, thesis  # about d frames behind
    assert predicted["tracking"] < 0.1 * thesis["tracking"], (thesis, predicted)
