"""What a user's ``agents.base.Agent`` subclass defines: the public ``compute_action`` (and
``new_state``), or ``act`` and ``reset``; anything else is refused by name."""

from __future__ import annotations

from abc import abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

import uvs_gym
from agents.base import Agent

gym.register_envs(uvs_gym)
ENV_ID = "uvs_gym/MicroPosition-v0"


class Proportional(Agent):
    """A stage servo with a fixed image-to-stage gain: no per-episode state."""

    gain = 0.02

    def compute_action(self, state: Any, obs: dict[str, Any], info: Any) -> Any:
        return self.gain * (obs["desired_goal"] - obs["achieved_goal"])


class Counting(Agent):
    """Overrides act and reset, and keeps its episode on self."""

    def __init__(self, action_space: Any) -> None:
        super().__init__(action_space)
        self.steps = -1

    def reset(self, obs: Any, info: Any = None) -> None:
        self.steps, self.goal = 0, np.asarray(obs["desired_goal"])

    def act(self, obs: Any, info: Any = None) -> Any:
        self.steps, self.seen = self.steps + 1, np.asarray(obs["achieved_goal"])
        return np.full(2, 0.01 * self.steps)


def test_an_agent_that_defines_neither_way_of_acting_is_refused_by_name() -> None:
    with pytest.raises(TypeError, match=r"Idle must define compute_action\(state, obs, info\)"):

        class Idle(Agent):
            def new_state(self, obs: Any, info: Any) -> Any:
                return 0

    with pytest.raises(TypeError, match="Agent is the base of agents: subclass it"):
        Agent()


def test_an_agent_of_compute_action_alone_acts_and_predicts_a_batch() -> None:
    env = gym.make(ENV_ID)
    agent = Proportional(env.action_space)
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    raw = 1e-5 * (obs["desired_goal"] - obs["achieved_goal"])
    agent.gain = 1e-5
    expect = np.clip(raw, env.action_space.low, env.action_space.high)
    assert np.abs(raw).max() < env.action_space.high.max()  # not clipped: the action itself
    np.testing.assert_allclose(agent.act(obs, info), expect.astype(np.float32), rtol=1e-6)
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    actions, states = agent.predict(batch)
    assert actions.shape == (2, 2) and states == (None, None)


def test_an_agent_that_overrides_act_and_reset_runs_under_predict_on_one_env() -> None:
    env = gym.make(ENV_ID, max_episode_steps=5)
    agent = Counting(env.action_space)
    venv = make_vec_env(ENV_ID, n_envs=1, env_kwargs={"max_episode_steps": 5})
    _, lengths = evaluate_policy(agent, venv, n_eval_episodes=2, return_episode_rewards=True)
    assert lengths == [5, 5] and agent.steps == 5  # reset at each episode start: 1..5 again
    assert agent.goal.shape == agent.seen.shape == (2,)  # each called with the observation
    obs, _ = env.reset(seed=0)
    batch = {k: np.stack([v, v]) for k, v in obs.items()}
    with pytest.raises(ValueError, match="Counting overrides act and keeps its episode on self"):
        agent.predict(batch)


def test_an_act_override_that_calls_the_base_act_is_told_what_to_define() -> None:
    class Delegating(Agent):
        def act(self, obs: Any, info: Any = None) -> Any:
            return super().act(obs, info)

    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0)
    with pytest.raises(NotImplementedError, match=r"define compute_action\(state, obs, info\)"):
        Delegating(env.action_space).act(obs, info)


def test_an_abstract_intermediate_agent_need_not_act_until_its_subclasses_do() -> None:
    class Gain(Agent):
        @abstractmethod
        def gain(self) -> float: ...

    class Half(Gain):
        def gain(self) -> float:
            return 0.5

        def compute_action(self, state: Any, obs: dict[str, Any], info: Any) -> Any:
            return self.gain() * np.ones(2)

    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0)
    assert Half(None).act(obs, info).tolist() == [0.5, 0.5]
