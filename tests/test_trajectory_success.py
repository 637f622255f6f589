"""Trajectory success has one definition (``uvs_gym.metrics.tracking_success``): the study's
rows and the trainer's evaluation (``scripts/train_baseline.py``) both use it."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import uvs_gym  # noqa: F401  (registers the ids)
from agents.base import Agent
from agents.runner import Episode, run_episode
from agents.sb3.agent import shipped_baseline_path
from agents.sb3.trainer import evaluate
from agents.study.plan import Run
from agents.study.summary import episode_metrics
from uvs_gym.metrics import TRACKING_SUCCESS_PX


class Still(Agent):
    """An agent that outputs zeros."""

    def new_state(self, obs: dict[str, np.ndarray], info: Any) -> None:
        return None

    def compute_action(self, state: None, obs: dict[str, np.ndarray], info: Any) -> np.ndarray:
        return np.zeros(self._n_actions or 0)


@pytest.mark.parametrize("env_id", ["uvs_gym/PA10Trajectory-v0", "uvs_gym/MicroTrajectory-v0"])
def test_an_agent_that_outputs_zeros_is_no_success_on_a_trajectory(env_id: str) -> None:
    """It completes its lap with the feature in view, 58 (PA10 circle) to 114 px (stage
    circle) off the path."""
    env = gym.make(env_id, trajectory="circle")
    ep: Episode = run_episode(env, Still(env.action_space), 0)  # type: ignore[arg-type]
    m = episode_metrics(Run("t", env_id, {}, "still", "trajectory"), ep)
    assert m["lap_completed"] and m["accuracy_px"] > 5 * TRACKING_SUCCESS_PX
    assert not m["success"]


def test_the_trainers_evaluation_calls_a_tracked_lap_a_success() -> None:
    """The shipped PA10 circle model tracks its lap within 2 px but ends about 5 px behind
    the moving target: a success, where the final-error meaning said none."""
    path = shipped_baseline_path("uvs_gym/PA10Trajectory-v0")
    assert path is not None
    result = evaluate(path, seeds=[0])
    assert min(result["final_true_error_px"]) > 1.0  # the final error would say "failed"
    assert result["success_rate"] == 1.0
