"""Model-mode rollouts stay bit-identical: a fixed-seed rollout per ID against one recorded.

The recording (``tests/data/model_rollouts.npz``) pins the env's dynamics, noise draws, goals
and ``info`` values; a refactor of the env core must reproduce it exactly, so the shipped
models and the study's model-mode numbers do not move. Re-record only for an intended change
of the envs: ``python -m tests.test_rollouts``.
"""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import uvs_gym

DATA = Path(__file__).parent / "data" / "model_rollouts.npz"
# IDs added after the first recording have their own file, so recording one leaves the others'
# arrays untouched.
OWN_FILE = {"uvs_gym/PA10ShapeAlign6D-v0": DATA.with_name("model_rollouts_6d.npz")}
STEPS = 60
SEED = 7
INFO = ("error_px", "true_error_px", "error_m", "features_valid", "time_s", "action_clipped")
# Each ID with the arguments that reach its less common branches (zoom change, dropouts).
KWARGS = {
    "uvs_gym/PA10ShapeAlign-v0": {"dropout_prob": 0.2},
    "uvs_gym/PA10ShapeAlign6D-v0": {"dropout_prob": 0.2},
    "uvs_gym/PA10Trajectory-v0": {"trajectory": "sine", "latency_frames": 2},
    "uvs_gym/MicroPosition-v0": {"zoom": 1.0, "zoom_schedule": [(0.9, 4.0)]},
    "uvs_gym/MicroTrajectory-v0": {"zoom": 4.0, "noise_px": 0.5},
}


def record(env: gym.Env, seed: int, steps: int, speed: float) -> dict[str, np.ndarray]:
    """Observations, rewards and info values of an episode from ``reset(seed=seed)`` under
    actions drawn from ``seed``, up to ``speed`` times the action bounds, for ``steps`` steps
    or until it ends."""
    obs, info = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    high = env.action_space.high
    rows: dict[str, list] = {k: [] for k in ("q", "s", "g", "r", *INFO)}

    def keep(o: dict, i: dict, r: float) -> None:
        rows["q"].append(o["observation"])
        rows["s"].append(o["achieved_goal"])
        rows["g"].append(o["desired_goal"])
        rows["r"].append(r)
        for k in INFO:
            rows[k].append(i[k])

    keep(obs, info, 0.0)
    for _ in range(steps):
        action = (speed * high * rng.uniform(-1, 1, high.shape)).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(action)
        keep(obs, info, reward)
        if terminated or truncated:
            break
    return {k: np.array(v) for k, v in rows.items()}


def rollout(env_id: str) -> dict[str, np.ndarray]:
    """The recorded rollout of ``env_id``: a seeded episode under seeded actions."""
    env = gym.make(env_id, terminate_on_success=False, **KWARGS[env_id])
    out = record(env, SEED, STEPS, 0.05)
    env.close()
    return out


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_model_mode_rollout_is_bit_identical_to_the_recording(env_id: str) -> None:
    recorded = np.load(OWN_FILE.get(env_id, DATA))
    now = rollout(env_id)
    for key, value in now.items():
        np.testing.assert_array_equal(value, recorded[f"{env_id}|{key}"], err_msg=f"{env_id} {key}")


if __name__ == "__main__":
    import sys

    # python -m tests.test_rollouts [ID ...]: re-record the files of those IDs (default: all)
    chosen = sys.argv[1:] or list(uvs_gym.ENV_IDS)
    for path in {OWN_FILE.get(i, DATA) for i in chosen}:
        ids = [i for i in uvs_gym.ENV_IDS if OWN_FILE.get(i, DATA) == path]
        arrays = {f"{i}|{k}": v for i in ids for k, v in rollout(i).items()}
        np.savez_compressed(path, **arrays)
        print(f"recorded {len(arrays)} arrays of {ids} to {path}")
