"""PA10Trajectory-v0: contract, the three references in both feature modes, solvability."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

from tests.conftest import INFO_KEYS, checker_warnings
from uvs_gym.metrics import accuracy_precision

ENV_ID = "uvs_gym/PA10Trajectory-v0"


def feedforward_step(env: gym.Env, obs: dict, previous_goal: np.ndarray) -> np.ndarray:
    """Test-only controller on the true Jacobian: qdot = J^+ (ds*/dt - 3 e)."""
    u = env.unwrapped
    target_velocity = (obs["desired_goal"] - previous_goal) / u.dt
    error = obs["achieved_goal"] - obs["desired_goal"]
    return np.linalg.pinv(u.true_jacobian()) @ (target_velocity - 3.0 * error)


def run_lap(env: gym.Env, seed: int) -> tuple[list[float], dict]:
    obs, info = env.reset(seed=seed)
    previous = obs["desired_goal"]
    errors = []
    while True:
        action = feedforward_step(env, obs, previous)
        previous = obs["desired_goal"]
        obs, _, terminated, truncated, info = env.step(action)
        if info["on_trajectory"]:
            errors.append(info["true_error_px"])
        if terminated or truncated:
            return errors, info


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_env_checkers(features: str) -> None:
    assert checker_warnings(ENV_ID, features=features) == []


def test_contract_and_moving_target() -> None:
    env = gym.make(ENV_ID, trajectory="circle", n_p=2.0)
    obs, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS | {"on_trajectory"}
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (2,)
    assert env.action_space.shape == (3,)
    goals = [obs["desired_goal"]]
    for _ in range(40):
        obs, *_ = env.step(np.zeros(3))
        goals.append(obs["desired_goal"])
    steps = np.linalg.norm(np.diff(goals, axis=0), axis=1)
    np.testing.assert_allclose(steps[:29], 0.0)  # 1 s lead-in at the start point
    np.testing.assert_allclose(steps[30:], 2.0, atol=1e-3)  # then n_p px per frame (chords)
    env.close()


def test_episode_is_lead_in_plus_one_lap() -> None:
    env = gym.make(ENV_ID, trajectory="square", n_p=3.0)
    env.reset(seed=0)
    steps = 0
    on = 0
    while True:
        *_, terminated, truncated, info = env.step(np.zeros(3))
        steps += 1
        on += info["on_trajectory"]
        if terminated or truncated:
            break
    assert truncated and not terminated
    assert on == 120  # 4 x 90 px at 3 px per frame
    assert steps == 30 + 120


def test_seeded_determinism_and_pickle() -> None:
    actions = np.random.default_rng(1).uniform(-0.05, 0.05, (60, 3))

    def rollout(env: gym.Env) -> bytes:
        out = [env.reset(seed=5)]
        out += [env.step(a) for a in actions]
        return pickle.dumps(out)

    a, b = gym.make(ENV_ID, trajectory="sine"), gym.make(ENV_ID, trajectory="sine")
    assert rollout(a) == rollout(b)
    clone = pickle.loads(pickle.dumps(a.unwrapped))
    assert clone.trajectory == "sine"
    assert rollout(clone) == rollout(a)


@pytest.mark.parametrize(
    ("trajectory", "size"),
    [("square", (320, 240)), ("circle", (320, 240)), ("sine", (320, 240)), ("circle", (480, 400))],
)
def test_model_and_pixel_point_agree(trajectory: str, size: tuple[int, int]) -> None:
    """The window tracker on the rendering follows the projected marker within 0.5 px (the
    thesis's camera, and a larger one with K scaled)."""
    env = gym.make(
        ENV_ID,
        trajectory=trajectory,
        features="pixels",
        latency_frames=0,
        n_p=3.0,
        image_size=size,
    )
    obs, _ = env.reset(seed=2)
    u = env.unwrapped
    previous = obs["desired_goal"]
    worst = 0.0
    for _ in range(80):
        action = feedforward_step(env, obs, previous)
        previous = obs["desired_goal"]
        obs, _, terminated, _, info = env.step(action)
        assert info["features_valid"] and not terminated
        worst = max(worst, float(np.abs(obs["achieved_goal"] - u.task.true_features(u.data)).max()))
    assert worst < 0.5
    env.close()


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_true_jacobian_tracking_of_a_circle_lap(features: str) -> None:
    """Solvable at the default speed: mean tracking error of a lap below 2 px (Table 5.1's
    accuracy; the thesis measured 7.65 px on the real arm with a model-free controller)."""
    env = gym.make(ENV_ID, trajectory="circle", features=features)
    errors, info = run_lap(env, seed=3)
    accuracy, precision = accuracy_precision(np.array(errors))
    assert len(errors) == 283  # 2 pi 45 px at 1 px per frame
    assert accuracy < 2.0 and precision < 1.0
    assert not info["features_lost"]
    env.close()


def test_error_in_metres_uses_the_marker_depth() -> None:
    env = gym.make(ENV_ID)
    _, info = env.reset(seed=0)
    assert info["error_m"] / info["true_error_px"] == pytest.approx(1.88e-3, rel=0.02)


def test_bad_input() -> None:
    for kwargs, pattern in [
        ({"trajectory": "spiral"}, "trajectory='spiral'.*square.*circle.*sine"),
        ({"n_p": 0.0}, "n_p"),
        ({"n_p": -1.0}, "n_p"),
        ({"n_p": float("inf")}, "n_p"),
        ({"reference_size": -5.0}, "reference_size"),
        ({"reference_size": 200.0}, "does not fit|border"),
        ({"reference_size": 100.0, "trajectory": "circle"}, "border"),
        ({"zoom": 4.0}, "unknown argument"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            gym.make(ENV_ID, **kwargs)
    for kwargs, pattern in [
        ({"n_p": "fast"}, "n_p='fast' must be a number"),
        ({"reference_size": "big"}, "reference_size='big' must be a number"),
    ]:
        with pytest.raises(TypeError, match=pattern):
            gym.make(ENV_ID, **kwargs)
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.nan, 0.0]))
    _, _, _, _, info = env.step(np.array([5.0, 0.0, 0.0]))
    assert info["action_clipped"]
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"teach_motion": (0, 0, 0, 1)})


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_marker_leaving_the_image_ends_the_episode_cleanly(features: str) -> None:
    env = gym.make(ENV_ID, features=features)
    env.reset(seed=0)
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(np.array([0.5, 0.0, 0.0]))
        assert np.isfinite(reward) and env.observation_space.contains(obs)
        if terminated or truncated:
            break
    assert terminated and info["features_lost"] and not info["features_valid"]
    env.close()
