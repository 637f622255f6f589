"""``reset(seed=s)`` forgets every episode before it: an env's episode after others, of other
seeds and with the camera bumped or the zoom changed mid-way, is the one a fresh env gives.
The study relies on it to run consecutive episodes in one env (``agents.study.execute``)."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import uvs_gym
from tests.test_rollouts import record

gym.register_envs(uvs_gym)

BUMP = (0.2, 10.0, 0.02)  # within the first episode's frames
# Each ID with the arguments whose state outlives a frame: the bumped camera, the zoom change,
# the look-alikes, latency and dropout buffers, and the trajectory's progress.
KWARGS: dict[str, dict[str, Any]] = {
    "uvs_gym/PA10ShapeAlign-v0": {"camera_bump": BUMP, "dropout_prob": 0.2},
    "uvs_gym/PA10ShapeAlign6D-v0": {"camera_bump": BUMP, "latency_frames": 2},
    "uvs_gym/PA10Trajectory-v0": {"camera_bump": BUMP, "trajectory": "sine"},
    "uvs_gym/MicroPosition-v0": {"zoom": 1.0, "zoom_schedule": [(0.2, 4.0)]},
    "uvs_gym/MicroTrajectory-v0": {"zoom": 4.0, "zoom_schedule": [(0.2, 1.0)], "noise_px": 0.5},
}
PIXEL_EXTRA = {"uvs_gym/PA10ShapeAlign-v0": {"distractors": 2}}
STEPS = 12
SPEED = 0.3  # the random actions, a fraction of the action bounds


@pytest.mark.parametrize("features", ["model", "pixels"])
@pytest.mark.parametrize("env_id", sorted(KWARGS))
def test_an_episode_after_others_is_the_one_a_fresh_env_gives(env_id: str, features: str) -> None:
    kwargs = {**KWARGS[env_id], "features": features, "terminate_on_success": False}
    if features == "pixels":
        kwargs.update(PIXEL_EXTRA.get(env_id, {}))
    fresh = gym.make(env_id, **kwargs)
    expected = record(fresh, 0, STEPS, SPEED)
    fresh.close()
    used = gym.make(env_id, **kwargs)
    before = record(used, 3, STEPS, SPEED)
    assert not np.array_equal(before["q"], expected["q"])  # a different episode went before
    assert before["time_s"][-1] > BUMP[0]  # and passed the bump or zoom change
    again = record(used, 0, STEPS, SPEED)
    used.close()
    for key, values in expected.items():
        np.testing.assert_array_equal(again[key], values, err_msg=key)


def _boom(env: gym.Env[Any, Any]) -> Any:
    """An agent whose first step fails."""
    from agents.factory import make

    def fail(obs: Any, info: Any) -> np.ndarray:
        raise RuntimeError("boom")

    agent = make("ibvs", env)
    agent.act = fail  # type: ignore[method-assign]
    return agent


def test_the_study_reuses_an_env_while_the_runs_share_it(monkeypatch: pytest.MonkeyPatch) -> None:
    """Consecutive episodes of runs with the same env run in one env; another env, an episode
    that failed and an ID from outside uvs_gym get a new one; the episodes are the same as
    in fresh envs."""
    from agents import factory
    from agents.study import execute
    from agents.study.plan import Run

    monkeypatch.setitem(factory._REGISTERED, "boom", _boom)
    gym.register("reuse_test/Micro-v0", entry_point="uvs_gym.envs.micro_position:MicroPositionEnv")
    built: list[gym.Env[Any, Any]] = []
    closed: list[gym.Env[Any, Any]] = []

    def build(run: Run) -> gym.Env[Any, Any]:
        env = gym.make(run.env_id, **run.env_kwargs, max_episode_steps=run.max_episode_steps)
        built.append(env)
        monkeypatch.setattr(env, "close", lambda: closed.append(env))
        return env

    monkeypatch.setattr(execute, "_env", build)
    micro = "uvs_gym/MicroPosition-v0"
    runs = [
        Run("a", micro, {"zoom": 1.0}, "ibvs", "position", max_episode_steps=8),
        Run("a", micro, {"zoom": 1.0}, "rls-gauss-newton", "position", max_episode_steps=8),
        Run("a", micro, {"zoom": 1.0}, "boom", "position", max_episode_steps=8),
        Run("c", "reuse_test/Micro-v0", {"zoom": 4.0}, "ibvs", "position", max_episode_steps=8),
        Run("b", micro, {"zoom": 4.0}, "ibvs", "position", max_episode_steps=8),
    ]
    results = execute.run_all(runs, [0, 1])
    # runs 0-1 and the first failed episode share one env; the second failed episode gets a
    # new one, and drops it too; then one env per episode of the outside ID, and one for run 4
    assert [len(r) for r in results] == [2] * 5
    assert [ep.failed for ep in results[2]] == ["RuntimeError: boom"] * 2
    assert len(built) == 1 + 1 + 2 + 1
    assert closed == built  # each closed, in order, the last one when the study ended
    monkeypatch.undo()
    for run, episodes in zip(runs[:2], results, strict=False):
        alone = execute.run_all([run], [1])[0][0]
        np.testing.assert_array_equal(alone.s, episodes[1].s)
        np.testing.assert_array_equal(alone.q, episodes[1].q)
