"""Long runs and processes: determinism across processes, lost features with every agent,
and the short form of the soak (scripts/soak.py)."""

from __future__ import annotations

import importlib.util
import pickle
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
import uvs_gym

ROOT = Path(__file__).resolve().parents[1]
ROLLOUT = """
import pickle, sys
import numpy as np
import gymnasium as gym
import uvs_gym
env = gym.make(sys.argv[1])
obs, _ = env.reset(seed=21)
rows = [obs["achieved_goal"]]
for k in range(40):
    obs, r, *_ = env.step(np.full(env.action_space.shape, 0.02 * np.sin(k)) * env.action_space.high)
    rows.append(obs["achieved_goal"])
sys.stdout.buffer.write(pickle.dumps(np.array(rows)))
"""


def _make(env_id: str) -> gym.Env:
    import uvs_gym  # a spawned worker starts with an empty registry

    gym.register_envs(uvs_gym)
    return gym.make(env_id)


def rollout_here(env_id: str) -> np.ndarray:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=21)
    rows = [obs["achieved_goal"]]
    for k in range(40):
        obs, *_ = env.step(
            np.full(env.action_space.shape, 0.02 * np.sin(k)) * env.action_space.high
        )
        rows.append(obs["achieved_goal"])
    return np.array(rows)


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_same_seed_same_rollout_in_a_fresh_process(env_id: str) -> None:
    out = subprocess.run([sys.executable, "-c", ROLLOUT, env_id], check=True, capture_output=True)
    np.testing.assert_array_equal(pickle.loads(out.stdout), rollout_here(env_id))


def test_same_seed_same_rollout_in_a_subproc_vec_env_worker() -> None:
    vec_env = pytest.importorskip("stable_baselines3.common.vec_env")
    for env_id in (uvs_gym.ENV_IDS[0], uvs_gym.ENV_IDS[2]):
        venv = vec_env.SubprocVecEnv([lambda env_id=env_id: _make(env_id)], start_method="spawn")
        venv.seed(21)
        obs = venv.reset()
        rows = [obs["achieved_goal"][0]]
        high = venv.action_space.high
        for k in range(40):
            obs, *_ = venv.step(np.full((1, *venv.action_space.shape), 0.02 * np.sin(k)) * high)
            rows.append(obs["achieved_goal"][0])
        venv.close()
        np.testing.assert_array_equal(np.array(rows), rollout_here(env_id))


@pytest.mark.parametrize("name", agents.CLASSICAL_AGENTS)
def test_agents_hold_their_estimate_on_invalid_frames(name: str) -> None:
    """On frames with features_valid False (dropouts) the Jacobian estimate is not updated
    (the plate model's parameters, on the plate it is for: its J follows the encoders)."""
    plate = name in agents.PLATE_ONLY
    env_id = "uvs_gym/PA10ShapeAlign6D-v0" if plate else "uvs_gym/MicroPosition-v0"
    env = gym.make(env_id, terminate_on_success=False)
    agent = agents.make(name, env)
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    for _ in range(60 if plate else 30):  # past the probing
        obs, _, _, _, info = env.step(agent.act(obs, info))
    estimator = getattr(agent, "estimator", None)
    state = (lambda: estimator.params) if plate else (lambda: estimator.J)
    before = None if estimator is None else state().copy()
    for _ in range(5):
        jumped = {**obs, "achieved_goal": obs["achieved_goal"] + 40.0}  # garbage
        action = agent.act(jumped, {**info, "features_valid": False})
        assert np.isfinite(action).all() and env.action_space.contains(action)
        obs, _, _, _, info = env.step(action)
    if before is not None:
        np.testing.assert_array_equal(state(), before)


def test_soak_short_form(tmp_path: Path) -> None:
    """1k model-mode steps per env and 20 rendering envs created and closed: no descriptor
    growth, bounded memory growth (the long form is scripts/soak.py)."""
    spec = importlib.util.spec_from_file_location("soak", ROOT / "scripts" / "soak.py")
    assert spec and spec.loader
    soak = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(soak)
    report = soak.soak(model_steps=1000, pixel_steps=0, envs=20, out=tmp_path / "soak.json")
    assert report["fds"]["growth"] <= 0
    assert report["rss_mb"]["growth"] < 10.0
    assert report["heap_mb"]["growth"] < 10.0
    assert (tmp_path / "soak.json").exists()
