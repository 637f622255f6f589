"""Property-based tests (Hypothesis): bad and odd input never crashes an env or an agent.

Example counts come from the "ci" profile of conftest.py; `--hypothesis-profile=thorough`
searches much longer.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import agents
import uvs_gym
from tests.conftest import INFO_KEYS

SPECIAL = [0.0, -0.0, 1e-300, -1e-300, 1e300, -1e300, np.nan, np.inf, -np.inf]


def actions(n: int) -> st.SearchStrategy[list[list[float]]]:
    value = st.one_of(
        st.floats(-1.0, 1.0),  # scaled by the bound below: normal and boundary values
        st.sampled_from([-1.0, 1.0]),
        st.sampled_from(SPECIAL),
    )
    return st.lists(st.lists(value, min_size=n, max_size=n), min_size=1, max_size=12)


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize("features", ["model", "pixels"])
def test_random_action_sequences(env_id: str, features: str) -> None:
    env = gym.make(env_id, features=features)
    n = env.action_space.shape[0]
    high = env.action_space.high.astype(float)

    budget = settings().max_examples  # the profile's count; pixel mode renders: a third

    @settings(max_examples=max(2, budget // 3) if features == "pixels" else budget)
    @given(sequence=actions(n), seed=st.integers(0, 2**16))
    def check(sequence: list[list[float]], seed: int) -> None:
        obs, info = env.reset(seed=seed)
        for raw in sequence:
            a = np.array(raw) * np.where(np.abs(raw) <= 1.0, high, 1.0)
            if not np.isfinite(a).all():
                with pytest.raises(ValueError, match="finite"):
                    env.step(a)
                continue
            obs, reward, terminated, truncated, info = env.step(a)
            assert np.isfinite(reward)
            assert all(np.isfinite(v).all() for v in obs.values())
            assert env.observation_space.contains(obs)
            assert INFO_KEYS <= set(info)
            assert info["action_clipped"] == bool(np.any(np.abs(a) > high * (1 + 1e-6)))
            if terminated or truncated:
                obs, info = env.reset()

    check()
    env.close()


VALID = {
    "noise_px": st.floats(0.0, 5.0),
    "latency_frames": st.integers(0, 4),
    "calibration_error": st.floats(0.0, 0.5),
    "dropout_prob": st.floats(0.0, 0.9),
    "success_px": st.floats(0.1, 10.0),
    "reward_type": st.sampled_from(["dense", "sparse"]),
}
EXTRA = {
    "uvs_gym/PA10Trajectory-v0": {
        "trajectory": st.sampled_from(["square", "circle", "sine"]),
        "n_p": st.floats(0.2, 6.0),
    },
    "uvs_gym/MicroPosition-v0": {"zoom": st.floats(0.75, 11.25)},
    "uvs_gym/MicroTrajectory-v0": {
        "zoom": st.floats(0.75, 11.25),
        "trajectory": st.sampled_from(["square", "circle", "sine"]),
        "n_p": st.floats(0.2, 6.0),
    },
}
INVALID = {  # the right type, out of range or not a choice: ValueError
    "noise_px": st.sampled_from([-1.0, np.nan, np.inf]),
    "latency_frames": st.sampled_from([-1, np.int64(-2)]),
    "calibration_error": st.sampled_from([-0.1, np.nan]),
    "dropout_prob": st.sampled_from([-0.5, 1.0, 2.0, np.float32(1.0)]),
    "success_px": st.sampled_from([0.0, -1.0, np.inf]),
    "reward_type": st.sampled_from(["shaped", ""]),
    "features": st.sampled_from(["rgb", np.str_("ccd")]),
}
WRONG_TYPE = {  # a string, an array, None or a float where another type is expected: TypeError
    "noise_px": st.sampled_from(["loud", "0.2", None, np.array([0.2]), True]),
    "latency_frames": st.sampled_from([1.5, 2.0, "one", np.array(1)]),
    "calibration_error": st.sampled_from(["0.1", np.array([0.1])]),
    "dropout_prob": st.sampled_from(["often", None]),
    "success_px": st.sampled_from(["1", np.ones(2)]),
    "reward_type": st.sampled_from([None, 1, np.array(["dense"])]),
    "features": st.sampled_from([None, np.array(["model", "pixels"])]),
    "terminate_on_success": st.sampled_from(["yes", 2, 1, None, np.array([True])]),
}  # render_mode is left out: gym.make reads it first (test_common checks it on the class)


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize(("error", "table"), [(ValueError, INVALID), (TypeError, WRONG_TYPE)])
def test_random_invalid_arguments_raise_naming_them(
    env_id: str, error: type[Exception], table: dict[str, st.SearchStrategy[object]]
) -> None:
    @given(name=st.sampled_from(sorted(table)), data=st.data())
    def check(name: str, data: st.DataObject) -> None:
        value = data.draw(table[name])
        with pytest.raises(error, match=f"^{name}="):
            gym.make(env_id, **{name: value})

    check()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_reset_step_close_in_random_orders(env_id: str) -> None:
    """Step before reset (or after close) is a clear RuntimeError; close twice is harmless;
    reset after close makes the env usable again, as with Gymnasium's MuJoCo envs."""

    @given(calls=st.lists(st.sampled_from(["reset", "step", "close"]), min_size=1, max_size=8))
    def check(calls: list[str]) -> None:
        env = gym.make(env_id).unwrapped
        ready = False
        for call in calls:
            if call == "reset":
                env.reset(seed=0)
                ready = True
            elif call == "close":
                env.close()
                ready = False
            elif ready:
                env.step(np.zeros(env.action_space.shape))
            else:
                with pytest.raises(RuntimeError, match="reset"):
                    env.step(np.zeros(env.action_space.shape))
        env.close()

    check()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize("name", agents.CLASSICAL_AGENTS)
def test_agents_on_random_observation_sequences(env_id: str, name: str) -> None:
    """Frozen features, dropouts and jumps: actions stay finite and inside the action space."""
    env = gym.make(env_id)
    obs0, info0 = env.reset(seed=0)
    space = env.action_space
    m = obs0["achieved_goal"].size
    n = obs0["observation"].size
    if name in agents.PLATE_ONLY and m < 6:  # one marker is no plate: refused when made
        with pytest.raises(ValueError, match="points of one plate"):
            agents.make(name, env)
        return

    step = st.tuples(
        st.sampled_from(["move", "freeze", "dropout", "jump"]),
        st.lists(st.floats(-1.0, 1.0), min_size=m + n, max_size=m + n),
    )

    @given(sequence=st.lists(step, min_size=1, max_size=40))
    def check(sequence: list[tuple[str, list[float]]]) -> None:
        agent = agents.make(name, env)
        obs = {k: v.copy() for k, v in obs0.items()}
        agent.reset(obs, info0)
        for kind, noise in sequence:
            noise_s, noise_q = np.array(noise[:m]), np.array(noise[m:])
            valid = kind != "dropout"
            if kind == "move":
                obs["achieved_goal"] = obs["achieved_goal"] + noise_s
                obs["observation"] = obs["observation"] + 1e-3 * noise_q * space.high
            elif kind == "jump":
                obs["achieved_goal"] = obs["achieved_goal"] + 80.0 * noise_s
            action = agent.act(obs, {**info0, "features_valid": valid})
            assert np.isfinite(action).all() and space.contains(action)

    check()
    env.close()
