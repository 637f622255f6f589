"""rl-baselines3-zoo out of the box: the shipped hyperparameter file and a run of its trainer."""

from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import yaml

if importlib.util.find_spec("rl_zoo3") is None:  # not imported here: see rl_zoo below
    pytest.skip("rl_zoo3 is not installed", allow_module_level=True)

import uvs_gym
from agents.sb3.zoo import HYPERPARAMS, ZooEnv, zoo_agent
from tests.conftest import ROOT
from uvs_gym.profile import servoing_profile

ENTRIES: dict[str, Any] = yaml.safe_load(HYPERPARAMS.read_text())
PATCHED = ("gymnasium.wrappers", "gymnasium.wrappers.common", "gymnasium.envs.registration")
TIME_LIMIT = gym.wrappers.common.TimeLimit  # gymnasium's own (rl_zoo3 is not imported yet)


@pytest.fixture
def rl_zoo(monkeypatch: pytest.MonkeyPatch) -> Any:
    """rl_zoo3, imported inside the test that needs it: its import replaces gymnasium's
    TimeLimit everywhere (rl_zoo3.gym_patches), which would change every later ``gym.make`` of
    the test session (its pickling, its info keys); the originals come back after the test."""
    for module in PATCHED:
        monkeypatch.setattr(f"{module}.TimeLimit", TIME_LIMIT, raising=False)
    import rl_zoo3

    return rl_zoo3


RUN_ID = "uvs_gym/MicroPosition-v0"  # the fastest goal ID: HER, conditions, history


def test_the_file_has_an_entry_for_every_id_with_her_exactly_on_the_goal_tasks() -> None:
    """MultiInputPolicy everywhere; HER on the position and alignment IDs, never on a
    trajectory (it would relabel a moving goal as a fixed one)."""
    missing = sorted(set(uvs_gym.ENV_IDS) - set(ENTRIES))
    assert not missing, f"{HYPERPARAMS.name} has no entry for {missing}"
    for env_id in uvs_gym.ENV_IDS:
        entry = ENTRIES[env_id]
        env = gym.make(env_id)
        goal_task = servoing_profile(env).task != "trajectory"
        env.close()
        assert entry["policy"] == "MultiInputPolicy", env_id
        assert (entry.get("replay_buffer_class") == "HerReplayBuffer") is goal_task, env_id
        assert (entry.get("env_kwargs") or {}).get("terminate_on_success", True) is not goal_task
        wrappers = entry["env_wrapper"]
        assert next(iter(wrappers[0])) == "agents.sb3.zoo.ZooEnv", env_id  # first: it rebuilds
        assert entry["callback"] == "agents.sb3.zoo.ZooMeta", env_id


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_every_entry_builds_rl_zoo_s_training_env(env_id: str, tmp_path: Path, rl_zoo: Any) -> None:
    """rl-zoo's own parsing of each entry: the goal-error extractor, HER where it belongs, and
    a vectorised env that is the project's training env (history appended, observation
    normalised, actions on [-1, 1])."""
    from rl_zoo3.exp_manager import ExperimentManager
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.sb3.features import GoalErrorExtractor

    manager = ExperimentManager(
        argparse.Namespace(), "sac", env_id, str(tmp_path), config=str(HYPERPARAMS), verbose=0
    )
    params, wrapper, _, _ = manager._preprocess_hyperparams(manager.read_hyperparameters()[0])
    manager.env_wrapper = wrapper  # as its setup_experiment does
    assert params["policy_kwargs"]["features_extractor_class"] is GoalErrorExtractor
    assert (params.get("replay_buffer_class") is HerReplayBuffer) is ("Trajectory" not in env_id)
    assert wrapper is not None and manager.normalize_kwargs["norm_obs_keys"] == ["observation"]
    venv = manager.create_envs(1, no_log=True)
    try:
        assert isinstance(venv, VecNormalize)
        raw = gym.make(env_id)
        n, m = raw.action_space.shape[0], raw.observation_space["achieved_goal"].shape[0]
        k = 4  # actions, encoder, feature and goal changes
        assert venv.observation_space["observation"].shape == (n + k * (2 * n + 2 * m),)
        assert np.all(venv.action_space.low == -1.0) and np.all(venv.action_space.high == 1.0)
        (zoo,) = venv.venv.envs  # type: ignore[attr-defined]
        assert isinstance(zoo, ZooEnv)
        assert zoo.zoo_meta["conditions"] is not None  # the study's conditions, drawn per episode
        assert zoo.zoo_meta["config"]["env_kwargs"] == ENTRIES[env_id].get("env_kwargs", {})
        venv.reset()
        venv.step(np.zeros((1, n)))
    finally:
        venv.close()


def test_rl_zoo_trains_saves_and_the_model_loads(tmp_path: Path, rl_zoo: Any) -> None:
    """``python -m rl_zoo3.train`` with the shipped file: 300 steps (updates with HER after the
    first episode, logged by rl-zoo's Monitor; one evaluation) save a model that rl-zoo loads
    and that ``agents.SB3Agent`` runs: its physical action is the rescaled, bent action of
    rl-zoo's policy."""
    from rl_zoo3.utils import create_test_env, get_saved_hyperparams
    from stable_baselines3 import SAC

    logs = tmp_path / "logs"
    flags = f"--algo sac --env {RUN_ID} --gym-packages uvs_gym --num-threads 1 --seed 0 -n 300"
    flags += " --hyperparams learning_starts:200 --eval-freq 250 --eval-episodes 1 --verbose 0"
    command = [sys.executable, "-m", "rl_zoo3.train", *flags.split()]
    command += ["--conf-file", str(HYPERPARAMS), "-f", str(logs)]
    env_vars = {**os.environ, "MUJOCO_GL": "egl"}
    done = subprocess.run(command, cwd=ROOT, env=env_vars, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-3000:]
    run = logs / "sac" / f"{RUN_ID.replace('/', '-')}_1"
    stats = run / RUN_ID.replace("/", "-")
    assert (run / "best_model.zip").is_file() and (stats / "vecnormalize.pkl").is_file()
    episodes = (run / "0.monitor.csv").read_text().splitlines()[2:]  # rl-zoo's Monitor log
    assert episodes and all(0 < int(row.split(",")[1]) <= 200 for row in episodes)

    # rl-zoo's own loading (rl_zoo3.enjoy): its test env from the saved config and statistics
    saved, stats_path = get_saved_hyperparams(str(stats), test_mode=True)
    venv = create_test_env(
        RUN_ID,
        stats_path=stats_path,
        seed=3,
        should_render=False,
        hyperparams=saved,
        env_kwargs=saved.get("env_kwargs"),
    )
    model = SAC.load(run / f"{stats.name}.zip", env=venv, buffer_size=1)
    assert model.num_timesteps == 300
    obs = venv.reset()
    unit, _ = model.predict(obs, deterministic=True)  # type: ignore[arg-type]

    # the same model through agents.SB3Agent, on the raw observation rl-zoo's env started from
    env = gym.make(RUN_ID)
    agent = zoo_agent(run, env)
    raw = venv.get_original_obs()
    n_obs = env.observation_space["observation"].shape[0]
    first = {k: np.asarray(v[0], dtype=np.float64) for k, v in raw.items()}
    first["observation"] = first["observation"][:n_obs]  # without the (empty) history
    agent.reset(first)
    action = agent.act(first)
    venv.close()
    high = np.asarray(env.action_space.high, dtype=np.float64)  # symmetric bounds
    u = np.asarray(unit[0], dtype=np.float64)
    expected = 0.3 * high * np.sign(u) * np.abs(u) ** 2  # action_scale 0.3, action_power 2
    np.testing.assert_allclose(action, expected, rtol=1e-4, atol=1e-6 * float(high.max()))
    assert agent.meta["trainer"] == "rl_zoo3" and agent.meta["algo"] == "sac"
    best = zoo_agent(run, env, best=True)
    best.reset(first)
    assert env.action_space.contains(best.act(first).astype(env.action_space.dtype))


def test_rl_zoo_s_timelimit_patch_stays_inside_the_tests_that_import_it() -> None:
    """Whatever ran before, gym.make wraps in gymnasium's own TimeLimit (which pickles)."""
    import pickle
    import sys

    TimeLimit = TIME_LIMIT
    assert "rl_zoo3" not in TimeLimit.__module__
    for module in PATCHED:
        assert getattr(sys.modules[module], "TimeLimit", TimeLimit) is TimeLimit, module
    env, limits = gym.make(RUN_ID, max_episode_steps=5), []
    while isinstance(env, gym.Wrapper):
        limits += [type(env)] if "TimeLimit" in type(env).__name__ else []
        env = env.env
    assert limits == [TimeLimit]
    pickle.loads(pickle.dumps(TimeLimit(env, 5)))
