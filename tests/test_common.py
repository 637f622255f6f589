"""What every registered env shares: ids, info keys, dropouts, argument checks."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import uvs_gym
from tests.conftest import INFO_KEYS
from uvs_gym.envs.base import steps_per_frame


def test_every_id_is_registered_and_documented() -> None:
    assert len(uvs_gym.ENV_IDS) == 4
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id)
        obs, info = env.reset(seed=0)
        assert INFO_KEYS <= set(info)
        assert env.observation_space.contains(obs)
        assert "**Action space**" in type(env.unwrapped).__doc__
        env.close()


@pytest.mark.parametrize(
    ("env_id", "fps"), list(zip(uvs_gym.ENV_IDS, (30.0, 30.0, 33.0, 33.0), strict=True))
)
def test_the_camera_rate_sets_the_frame_and_render_rate(env_id: str, fps: float) -> None:
    env = gym.make(env_id)
    assert env.unwrapped.dt == pytest.approx(1.0 / fps, rel=1e-12)
    assert env.metadata["render_fps"] == fps
    assert env.unwrapped.frame_skip * env.unwrapped.model.opt.timestep == env.unwrapped.dt
    env.close()


def test_a_camera_period_must_be_a_whole_number_of_physics_steps() -> None:
    assert steps_per_frame(30.0, 1.0 / 1200.0) == 40
    assert steps_per_frame(33.0, 1.0 / 990.0) == 30
    with pytest.raises(ValueError, match="whole number of physics steps"):
        steps_per_frame(30.0, 1e-3)  # 33.3 steps
    with pytest.raises(ValueError, match="whole number"):
        steps_per_frame(2000.0, 1e-3)  # half a step
    with pytest.raises(ValueError, match="camera_fps"):
        steps_per_frame(0.0, 1e-3)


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


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_step_reward_is_compute_reward_to_the_bit(env_id: str) -> None:
    env = gym.make(env_id, terminate_on_success=False, noise_px=0.5)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(30):
        obs, reward, *_, info = env.step(rng.uniform(-0.2, 0.2, env.action_space.shape))
        again = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert reward == again == -info["error_px"]
    env.close()


def test_the_feature_distance_matches_numpy_for_every_length() -> None:
    from uvs_gym.envs.base import _distance

    rng = np.random.default_rng(0)
    for n in range(1, 17):
        for _ in range(200):
            a, b = rng.normal(0, 300, (2, n))
            assert _distance(a, b) == np.sqrt(((a - b) * (a - b)).sum())
