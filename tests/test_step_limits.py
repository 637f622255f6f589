"""Every registered ID's step limit lets every default agent finish its default task.

Each agent of ``agents.STUDY_AGENTS`` (the learned ``sb3`` loads the model shipped for the
ID) runs each ID with its default kwargs through ``gym.make``, on seeds 0-2: it succeeds
(``info["is_success"]``, which ends these episodes) within the registered limit, or, where
it fails for another reason (a stall, features lost, a policy that never gets there), it
fails within three times that limit too: the limit never decides. One episode of three
times the limit answers both (the env is deterministic given the seed, and the time limit
only truncates).
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import agents
import uvs_gym
from agents.factory import STUDY_AGENTS

SEEDS = (0, 1, 2)
LIMITED = tuple(i for i in uvs_gym.ENV_IDS if gym.spec(i).max_episode_steps is not None)
OWN_END = tuple(i for i in uvs_gym.ENV_IDS if i not in LIMITED)


def _first_success(env: gym.Env, agent: agents.Agent, seed: int) -> int | None:
    """The step at which the episode from ``reset(seed=seed)`` first reports success, or
    None if it ends (truncated, features lost) without."""
    obs, info = env.reset(seed=seed)
    agent.reset(obs, info)
    for step in range(1, 10**6):
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        if info["is_success"]:
            return step
        if terminated or truncated:
            return None
    raise AssertionError("the episode never ended")


@pytest.mark.parametrize("env_id", LIMITED)
def test_the_registered_limit_never_decides_a_default_agent(env_id: str) -> None:
    limit = gym.spec(env_id).max_episode_steps
    assert isinstance(limit, int)
    decided = []
    for name in STUDY_AGENTS:
        env = gym.make(env_id, max_episode_steps=3 * limit)  # default kwargs otherwise
        agent = agents.make(name, env)
        for seed in SEEDS:
            step = _first_success(env, agent, seed)
            if step is not None and step > limit:
                decided.append((name, seed, step))
        env.close()
    assert not decided, f"{env_id}: success after its limit of {limit} steps: {decided}"


@pytest.mark.parametrize("env_id", OWN_END)
def test_an_id_without_a_limit_ends_its_episode_itself(env_id: str) -> None:
    """The trajectory IDs register no limit: the task truncates after its lap, whatever the
    agent does (here: nothing)."""
    env = gym.make(env_id)
    env.reset(seed=0)
    shape = env.action_space.shape
    assert shape is not None
    zero = np.zeros(shape)
    for _ in range(10**5):
        _, _, terminated, truncated, _ = env.step(zero)
        if terminated or truncated:
            break
    assert truncated and not terminated
    env.close()
