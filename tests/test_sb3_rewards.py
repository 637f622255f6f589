"""Training rewards of the learned side: agents.sb3.LogReward (the dense reward in log scale)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.sb3 import make_env
from agents.sb3.wrappers import LogReward

PA10 = "uvs_gym/PA10ShapeAlign-v0"


def test_the_log_reward_maps_the_distance_and_relabels_the_same_way() -> None:
    plain = gym.make(PA10, noise_px=0.0)
    logged = LogReward(gym.make(PA10, noise_px=0.0), 0.5)
    law = agents.make("rls-gauss-newton", plain)  # from about 30 px down to below 1 px
    o, i = plain.reset(seed=4)
    law.reset(o, i)
    obs, _ = logged.reset(seed=4)
    seen = []
    for _ in range(300):
        a = law.act(o, i)
        o, px_reward, _, _, i = plain.step(a)
        obs, reward, _, _, info = logged.step(a)
        d = -float(px_reward)
        assert reward == pytest.approx(-np.log1p(d / 0.5), rel=1e-12)
        assert logged.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward
        seen.append(d)
    assert max(seen) > 10 and min(seen) < 1  # far and near errors both mapped
    batch = np.stack([np.zeros(6), np.full(6, 0.5 / np.sqrt(6))])
    np.testing.assert_allclose(
        logged.compute_reward(batch, np.zeros((2, 6)), [{}, {}]), [0.0, -np.log(2.0)]
    )
    # halving 0.6 px weighs 0.46 of halving 60 px (floor 0.5 px); under -px it weighs 0.01
    gain = np.diff(logged.compute_reward(np.array([[0.6], [0.3]]), np.zeros((2, 1)), None))
    far = np.diff(logged.compute_reward(np.array([[60.0], [30.0]]), np.zeros((2, 1)), None))
    assert gain[0] / far[0] == pytest.approx(np.log(2.2 / 1.6) / np.log(121 / 61))


def test_make_env_applies_it_for_training_only_input_and_refuses_bad_input() -> None:
    env = make_env(PA10, {}, log_reward_px=0.5)
    assert any(isinstance(w, LogReward) for w in _chain(env))
    assert not any(isinstance(w, LogReward) for w in _chain(make_env(PA10, {})))
    for floor in (0.0, -1.0, float("inf")):
        with pytest.raises(ValueError, match="log_reward_px"):
            LogReward(gym.make(PA10), floor)
    with pytest.raises(ValueError, match="dense"):
        LogReward(gym.make(PA10, reward_type="sparse"), 0.5)


def _chain(env: gym.Env) -> list[gym.Env]:
    out = [env]
    while isinstance(out[-1], gym.Wrapper):
        out.append(out[-1].env)
    return out
