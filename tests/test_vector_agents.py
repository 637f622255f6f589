"""Agents driving Gymnasium vector envs through ``predict`` under each autoreset mode."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import agents
import uvs_gym

gym.register_envs(uvs_gym)
ENV_ID = "uvs_gym/MicroPosition-v0"
NEXT, SAME = AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP


def run(mode: AutoresetMode, agent_mode: AutoresetMode | None, steps: int = 400) -> dict:
    """An SB3-style ``predict`` loop on 3 envs: each finished episode's success, the goals the
    agent started its episode states on, and the goals each new episode really had."""
    venv = gym.make_vec(
        ENV_ID, num_envs=3, vectorization_mode="sync", vector_kwargs={"autoreset_mode": mode}
    )
    agent = agents.make("rls-gauss-newton", venv)
    if agent_mode is not None:
        agent.autoreset_mode = agent_mode  # an agent unaware of the vector env's mode
    started: list[tuple[float, ...]] = []
    new_state = agent.new_state

    def spy(o: dict[str, Any], info: Any) -> Any:
        started.append(tuple(o["desired_goal"]))
        return new_state(o, info)

    agent.new_state = spy  # type: ignore[method-assign]
    obs, _ = venv.reset(seed=10)
    goals = [tuple(g) for g in obs["desired_goal"]]
    state, starts, pending = None, np.ones(3, dtype=bool), np.zeros(3, dtype=bool)
    successes = []
    for _ in range(steps):
        actions, state = agent.predict(obs, state, starts)
        obs, _, terminated, truncated, infos = venv.step(actions)
        for i in np.flatnonzero(pending):  # NEXT_STEP: this step was env i's reset
            goals.append(tuple(obs["desired_goal"][i]))
        pending[:] = False
        starts = terminated | truncated
        for i in np.flatnonzero(starts):
            if mode == SAME:  # the reset came with the step: the last info is final_info
                successes.append(bool(infos["final_info"]["is_success"][i]))
                goals.append(tuple(obs["desired_goal"][i]))
            else:
                successes.append(bool(infos["is_success"][i]))
                pending[i] = True
    venv.close()
    return {"successes": successes, "started": started, "goals": goals}


@pytest.mark.parametrize("mode", [NEXT, SAME])
def test_vector_episodes_start_their_agent_state_on_their_own_first_observation(
    mode: AutoresetMode,
) -> None:
    out = run(mode, None)
    assert len(out["successes"]) >= 15 and all(out["successes"])
    n = len(out["started"])
    assert out["started"] == out["goals"][:n] and n >= len(out["successes"])


def test_an_agent_unaware_of_next_step_autoreset_starts_on_the_last_episode() -> None:
    out = run(NEXT, SAME)
    wrong = [s for s, g in zip(out["started"][3:], out["goals"][3:], strict=False) if s != g]
    assert len(wrong) >= 10  # it started each new episode on the old episode's final goal


def test_make_reads_the_profile_and_the_mode_of_a_vector_env() -> None:
    venv = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync")
    assert agents.make("ibvs", venv).autoreset_mode == NEXT
    assert agents.make("ibvs", gym.make(ENV_ID)).autoreset_mode == SAME
    venv.close()
