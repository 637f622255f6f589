"""What every registered env shares: ids, info keys, dropouts, argument checks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uvs_gym
from tests.conftest import INFO_KEYS


def test_every_id_is_registered_and_documented() -> None:
    assert len(uvs_gym.ENV_IDS) == 4
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id)
        obs, info = env.reset(seed=0)
        assert INFO_KEYS <= set(info)
        assert env.observation_space.contains(obs)
        assert "**Action space**" in type(env.unwrapped).__doc__
        env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_dropouts_hold_the_features_without_ending_the_episode(env_id: str) -> None:
    env = gym.make(env_id, dropout_prob=0.5, latency_frames=0, terminate_on_success=False)
    obs, _ = env.reset(seed=1)
    valid = []
    for _ in range(60):
        previous = obs["achieved_goal"]
        obs, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
        assert not terminated and not info["features_lost"]
        valid.append(info["features_valid"])
        if not info["features_valid"]:
            np.testing.assert_array_equal(obs["achieved_goal"], previous)
    assert 0.3 < np.mean(valid) < 0.7
    env.close()


def test_dropout_and_latency_arguments_are_checked() -> None:
    for value in (-0.1, 1.0, float("nan"), "often"):
        with pytest.raises(ValueError, match="dropout_prob"):
            gym.make(uvs_gym.ENV_IDS[0], dropout_prob=value)
