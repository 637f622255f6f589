"""What every registered env shares: ids, info keys, dropouts, argument checks."""

from __future__ import annotations

import importlib
import inspect
import re
import warnings

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import uvs_gym
from tests.conftest import INFO_KEYS
from uvs_gym.envs.base import COMMON_KWARGS, steps_per_frame

DOC_SECTIONS = (
    "## Description",
    "## Action Space",
    "## Observation Space",
    "## Rewards",
    "## Starting State",
    "## Reset Options",
    "## Episode End",
    "## Arguments",
    "## Info Keys",
    "## Version History",
)


def test_every_id_is_registered_and_documented() -> None:
    assert len(uvs_gym.ENV_IDS) == 5
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id)
        obs, info = env.reset(seed=0)
        assert INFO_KEYS <= set(info)
        assert env.observation_space.contains(obs)
        cls = type(env.unwrapped)
        doc = cls.__doc__ or ""
        assert [s for s in DOC_SECTIONS if s not in doc] == [], env_id
        own = [p for p in inspect.signature(cls.__init__).parameters if p not in ("self", "kwargs")]
        arguments = doc[doc.index("## Arguments") : doc.index("## Info Keys")]
        assert [a for a in (*own, *COMMON_KWARGS) if f"| `{a}`" not in arguments] == [], env_id
        assert [k for k in info if f"| `{k}`" not in doc] == [], env_id
        env.close()


@pytest.mark.parametrize(
    ("env_id", "fps"), list(zip(uvs_gym.ENV_IDS, (30.0, 30.0, 30.0, 33.0, 33.0), strict=True))
)
def test_the_camera_rate_sets_the_frame_and_render_rate(env_id: str, fps: float) -> None:
    env = gym.make(env_id)
    assert env.unwrapped.dt == pytest.approx(1.0 / fps, rel=1e-12)
    assert env.metadata["render_fps"] == fps
    assert env.unwrapped.frame_skip * env.unwrapped.model.opt.timestep == env.unwrapped.dt
    env.close()


def test_a_camera_period_must_be_a_whole_number_of_physics_steps() -> None:
    assert steps_per_frame(30.0, 1.0 / 1200.0) == 40
    assert steps_per_frame(33.0, 1.0 / 990.0) == 30
    with pytest.raises(ValueError, match="whole number of physics steps"):
        steps_per_frame(30.0, 1e-3)  # 33.3 steps
    with pytest.raises(ValueError, match="whole number"):
        steps_per_frame(2000.0, 1e-3)  # half a step
    with pytest.raises(ValueError, match=r"^camera_fps=0\.0 must be > 0"):
        steps_per_frame(0.0, 1e-3)
    assert steps_per_frame(1.0, 1e-3) == 1000  # any positive rate: 1 fps, and slower
    assert steps_per_frame(0.5, 1e-3) == 2000
    assert steps_per_frame(1000.0, 1e-3) == 1  # one physics step a frame
    # a timestep written to 8 digits (1/1200 = 0.00083333333...) is 1/1200 within the
    # tolerance, 1e-6 of the period: 40.00000016 steps are 40
    assert steps_per_frame(30.0, 0.00083333333) == 40
    with pytest.raises(ValueError, match="whole number"):
        steps_per_frame(30.0, 0.0008333)  # 40.0016 steps: 4e-5 off, beyond the tolerance


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_dropouts_hold_the_features_without_ending_the_episode(env_id: str) -> None:
    env = gym.make(env_id, dropout_prob=0.5, latency_frames=0, terminate_on_success=False)
    obs, _ = env.reset(seed=1)
    valid = []
    for _ in range(60):
        previous = obs["achieved_goal"]
        obs, _, terminated, _, info = env.step(np.zeros(env.action_space.shape))
        assert not terminated and not info["features_lost"]
        valid.append(info["features_valid"])
        if not info["features_valid"]:
            np.testing.assert_array_equal(obs["achieved_goal"], previous)
    assert 0.3 < np.mean(valid) < 0.7
    env.close()


def test_dropout_and_latency_arguments_are_checked() -> None:
    for value in (-0.1, 1.0, float("nan")):
        with pytest.raises(ValueError, match="dropout_prob"):
            gym.make(uvs_gym.ENV_IDS[0], dropout_prob=value)
    with pytest.raises(TypeError, match="dropout_prob='often' must be a number"):
        gym.make(uvs_gym.ENV_IDS[0], dropout_prob="often")


NUMPY_KWARGS = {  # numpy scalars and arrays where Python numbers, bools and pairs are taken
    "uvs_gym/PA10ShapeAlign-v0": {"latency_frames": np.int64(2), "noise_px": np.float32(0.5)},
    "uvs_gym/PA10ShapeAlign6D-v0": {"latency_frames": np.int32(0), "noise_px": np.float64(0.3)},
    "uvs_gym/PA10Trajectory-v0": {"n_p": np.float32(2.0), "reference_size": np.int32(60)},
    "uvs_gym/MicroPosition-v0": {
        "zoom": np.float32(4),
        "step_px": np.array([30, -20]),
        "zoom_schedule": np.array([[0.5, 2.0]]),
        "terminate_on_success": np.bool_(False),
    },
    "uvs_gym/MicroTrajectory-v0": {"zoom": np.int64(2), "success_px": np.float16(2.0)},
}


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_numpy_scalars_are_taken_as_the_python_numbers_they_hold(env_id: str) -> None:
    numpy_kwargs = NUMPY_KWARGS[env_id]
    python_kwargs = {k: np.asarray(v).tolist() for k, v in numpy_kwargs.items()}
    runs = []
    for kwargs in (numpy_kwargs, python_kwargs):
        env = gym.make(env_id, **kwargs)
        obs, _ = env.reset(seed=4)
        for _ in range(5):
            obs, *_ = env.step(np.full(env.action_space.shape, 1e-4))
        runs.append(obs["achieved_goal"])
        assert env.unwrapped.servoing_profile.latency_frames == kwargs.get("latency_frames", 1)
        env.close()
    np.testing.assert_array_equal(*runs)


@pytest.mark.parametrize(
    ("env_id", "name", "value"),
    [
        ("uvs_gym/MicroPosition-v0", "zoom", "4"),
        ("uvs_gym/MicroTrajectory-v0", "zoom", np.array(4.0)),
        ("uvs_gym/MicroPosition-v0", "step_px", "50"),
        ("uvs_gym/PA10Trajectory-v0", "n_p", "1"),
        ("uvs_gym/PA10ShapeAlign-v0", "latency_frames", np.array([1])),
        ("uvs_gym/PA10ShapeAlign-v0", "features", np.array(["model", "pixels"])),
        ("uvs_gym/PA10ShapeAlign-v0", "terminate_on_success", "False"),
    ],
)
def test_a_string_or_array_for_a_number_or_choice_is_a_type_error(
    env_id: str, name: str, value: object
) -> None:
    with pytest.raises(TypeError, match=f"^{name}="):
        gym.make(env_id, **{name: value})


@pytest.mark.parametrize(
    ("name", "value", "error"),
    [
        ("features", "edges", ValueError),
        ("noise_px", -1.0, ValueError),
        ("noise_px", "0.2", TypeError),
        ("latency_frames", -1, ValueError),
        ("latency_frames", 1.5, TypeError),
        ("reward_type", "shaped", ValueError),
        ("reward_type", 0, TypeError),
        ("success_px", 0.0, ValueError),
        ("terminate_on_success", 1, TypeError),
        ("calibration_error", -0.1, ValueError),
    ],
)
def test_a_bad_common_argument_raises_naming_it_first(
    name: str, value: object, error: type[Exception]
) -> None:
    """Every ID checks the common arguments at construction; the message starts with the
    argument's name and value (``name=value ...``)."""
    for env_id in (uvs_gym.ENV_IDS[0], "uvs_gym/MicroPosition-v0"):
        with pytest.raises(error, match=f"^{name}="):
            gym.make(env_id, **{name: value})


def test_render_mode_is_a_checked_choice() -> None:
    from uvs_gym.envs.shape_align import PA10ShapeAlignEnv

    with pytest.raises(TypeError, match="render_mode=array"):
        PA10ShapeAlignEnv(render_mode=np.array(["rgb_array"]))
    with pytest.raises(ValueError, match="render_mode='ansi' is not valid"):
        PA10ShapeAlignEnv(render_mode="ansi")


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize("noise_px", [50.0, 1e4])
def test_observations_stay_in_the_space_under_any_noise(env_id: str, noise_px: float) -> None:
    env = gym.make(env_id, noise_px=noise_px, latency_frames=0, terminate_on_success=False)
    width, height = env.unwrapped.camera.width, env.unwrapped.camera.height
    obs, _ = env.reset(seed=0)
    seen = [obs["achieved_goal"]]
    for _ in range(10):
        assert env.observation_space.contains(obs)
        obs, *_ = env.step(np.zeros(env.action_space.shape))
        seen.append(obs["achieved_goal"])
    pixels = np.reshape(seen, (-1, 2))
    assert (pixels >= -0.5).all() and (pixels <= [width - 0.5, height - 0.5]).all()  # the sensor
    if noise_px > width:  # the noise did reach past the sensor's edges: it was clipped
        assert (pixels == -0.5).any() and (pixels == [width - 0.5, height - 0.5]).any()
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_step_reward_is_compute_reward_to_the_bit(env_id: str) -> None:
    env = gym.make(env_id, terminate_on_success=False, noise_px=0.5)
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(3)
    for _ in range(30):
        obs, reward, *_, info = env.step(rng.uniform(-0.2, 0.2, env.action_space.shape))
        again = env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
        assert reward == again == -info["error_px"]
    env.close()


def _documented_default(env_id: str, name: str) -> str:
    """The default of argument ``name`` in the ``## Arguments`` table of the ID's docstring."""
    module, _, name_of_class = str(gym.spec(env_id).entry_point).partition(":")
    cls = getattr(importlib.import_module(module), name_of_class)
    found = re.search(rf"\| `{name}` +\|[^|]+\| `([^`]+)`", cls.__doc__ or "")
    assert found, (env_id, name)
    return found.group(1)


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_sparse_reward_and_success_agree_at_the_boundary(env_id: str) -> None:
    """Success is a true error below ``success_px`` (strictly), and the sparse reward is 0
    exactly then: replayed with ``success_px`` set to a step's own error, that step is no
    success and earns -1; with the next float above it, a success earning 0."""
    exact = {"noise_px": 0.0, "latency_frames": 0, "reward_type": "sparse"}  # s = true s

    def last_step(success_px: float) -> tuple[float, dict]:
        env = gym.make(env_id, terminate_on_success=False, success_px=success_px, **exact)
        env.reset(seed=5)
        rng = np.random.default_rng(5)
        for _ in range(4):
            _, reward, *_, info = env.step(0.05 * env.action_space.high * rng.uniform(-1, 1))
        env.close()
        return reward, info

    _, info = last_step(1.0)
    error = info["true_error_px"]
    assert info["error_px"] == error > 0
    reward, info = last_step(error)
    assert info["true_error_px"] == error and (reward, info["is_success"]) == (-1.0, False)
    reward, info = last_step(float(np.nextafter(error, np.inf)))
    assert info["true_error_px"] == error and (reward, info["is_success"]) == (0.0, True)
    env = gym.make(env_id, reward_type="sparse", success_px=2.0).unwrapped
    goal = np.full((3, env.task.n_features), 100.0)
    achieved = goal.copy()
    achieved[:, 0] += [1.5, 2.0, 2.5]  # distances below, at and above the bound
    np.testing.assert_array_equal(env.compute_reward(achieved, goal, {}), [0.0, -1.0, -1.0])
    env.close()
    assert _documented_default(env_id, "success_px") == "1.0"  # the default bound: 1 px
    env = gym.make(env_id, reward_type="sparse").unwrapped
    achieved[:, 0] = goal[:, 0] + [0.5, 1.0, 1.5]
    np.testing.assert_array_equal(env.compute_reward(achieved, goal, {}), [0.0, -1.0, -1.0])
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_an_action_beyond_the_bounds_moves_exactly_as_the_clipped_one(env_id: str) -> None:
    """The env clips each axis's speed into the action space: commanding 3x the bound (and
    -3x) sends the actuators the bound itself and gives, to the bit, its motion, flagged
    ``action_clipped`` (the actuators' own ctrlrange would clamp the motion alone, not the
    command)."""
    env = gym.make(env_id, terminate_on_success=False)
    high = env.action_space.high.astype(np.float64)
    q0 = env.reset(seed=2)[0]["observation"]
    signs = np.resize([3.0, -3.0, 0.5], high.shape)  # beyond +, beyond -, inside
    runs = []
    for action in (signs * high, np.clip(signs, -1, 1) * high):
        env.reset(seed=2)
        runs.append([(*env.step(action), env.unwrapped.data.ctrl.copy()) for _ in range(3)])
    env.close()
    for (obs, r, *_, info, ctrl), (obs_c, r_c, *_, info_c, ctrl_c) in zip(*runs, strict=True):
        assert info["action_clipped"] and not info_c["action_clipped"]
        np.testing.assert_array_equal(ctrl, ctrl_c)
        for key in obs:
            np.testing.assert_array_equal(obs[key], obs_c[key])
        assert r == r_c and info["true_error_px"] == info_c["true_error_px"]
    assert np.any(runs[1][-1][0]["observation"] != q0)  # the bound did move the axes


def test_the_feature_distance_matches_numpy_for_every_length() -> None:
    from uvs_gym.envs.base import _distance

    rng = np.random.default_rng(0)
    for n in range(1, 17):
        for _ in range(200):
            a, b = rng.normal(0, 300, (2, n))
            assert _distance(a, b) == np.sqrt(((a - b) * (a - b)).sum())
    # features and a goal of different lengths (a task's bug) are an error, not the distance
    # of the shorter prefix
    for n in (3, 12):
        with pytest.raises(ValueError):
            _distance(np.zeros(n), np.ones(n + 1))


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_features_lag_by_the_latency_and_carry_the_noise(env_id: str) -> None:
    """``latency_frames`` = d: the features of step k are the true ones of step k - d (held at
    the reset's before that); ``noise_px`` = sigma adds N(0, sigma) per coordinate."""
    for d in (0, 2):
        env = gym.make(env_id, latency_frames=d, noise_px=0.0, terminate_on_success=False)
        obs, _ = env.reset(seed=4)
        u = env.unwrapped
        true = [u.task.true_features(u.data)]
        rng = np.random.default_rng(4)
        for k in range(1, 8):
            obs, _, terminated, _, info = env.step(0.3 * env.action_space.high * rng.uniform(-1, 1))
            assert not terminated
            true.append(u.task.true_features(u.data))
            np.testing.assert_array_equal(obs["achieved_goal"], true[max(k - d, 0)])
            assert info["error_px"] == pytest.approx(
                np.linalg.norm(true[max(k - d, 0)] - obs["desired_goal"]), rel=1e-12
            )
        env.close()
    env = gym.make(env_id, latency_frames=0, noise_px=0.5, terminate_on_success=False)
    env.reset(seed=4)
    u = env.unwrapped
    offsets = []
    for _ in range(80):
        obs, *_ = env.step(np.zeros(env.action_space.shape))
        offsets.append(obs["achieved_goal"] - u.task.true_features(u.data))
    offsets = np.ravel(offsets)
    assert abs(offsets.mean()) < 0.05 and offsets.std() == pytest.approx(0.5, rel=0.1)
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_bad_calls_raise_and_the_true_jacobian_predicts_a_small_step(env_id: str) -> None:
    """step before reset or after close, an action of the wrong shape or not finite, an
    unknown argument: clear errors. ``true_jacobian`` maps a small joint step to the feature
    step (first order, 5 %)."""
    with pytest.raises(ValueError, match="unknown argument"):
        gym.make(env_id, colour="red")
    env = gym.make(env_id, noise_px=0.0, latency_frames=0, terminate_on_success=False).unwrapped
    n = env.action_space.shape[0]
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(n))
    obs, _ = env.reset(seed=6)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(n + 1))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.full(n, np.nan))
    J = env.true_jacobian()
    moved, *_ = env.step(0.2 * env.action_space.high * np.resize([1.0, -1.0], n))
    dq = moved["observation"] - obs["observation"]
    ds = moved["achieved_goal"] - obs["achieved_goal"]
    assert np.linalg.norm(ds) > 0
    np.testing.assert_allclose(J @ dq, ds, rtol=0.05, atol=0.05 * np.linalg.norm(ds))
    now = mujoco.MjData(env.model)  # the same state, every quantity computed afresh
    now.qpos[:], now.qvel[:], now.act[:], now.ctrl[:] = (
        env.data.qpos,
        env.data.qvel,
        env.data.act,
        env.data.ctrl,
    )
    mujoco.mj_forward(env.model, now)
    np.testing.assert_allclose(env.true_jacobian(), env.task.feature_jacobian(now), rtol=1e-12)
    env.close()
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(n))


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_episodes_end_on_success_loss_or_the_tasks_end(env_id: str) -> None:
    """terminated = features lost, or a success with ``terminate_on_success``; truncated =
    the task's end (a trajectory's lap), never on a terminating step."""
    default = _documented_default(env_id, "terminate_on_success") == "True"
    for stop in (True, False, None):  # None: the ID's documented default
        chosen = {} if stop is None else {"terminate_on_success": stop}
        env = gym.make(env_id, success_px=1e9, **chosen)  # always a success
        env.reset(seed=0)
        _, _, terminated, truncated, info = env.step(np.zeros(env.action_space.shape))
        expected = default if stop is None else stop
        assert info["is_success"] and (terminated, truncated) == (expected, False)
        env.close()


def test_a_lost_feature_terminates_and_a_lap_truncates() -> None:
    env = gym.make("uvs_gym/MicroPosition-v0", terminate_on_success=False)
    env.reset(seed=0)
    for _ in range(400):  # full speed along x: the tip leaves the 4 mm field
        _, _, terminated, truncated, info = env.step(env.action_space.high * [1.0, 0.0])
        if terminated:
            break
    assert terminated and not truncated and info["features_lost"]
    assert not info["features_valid"] and not info["is_success"]
    env.close()
    env = gym.make("uvs_gym/MicroTrajectory-v0", zoom=1.0, n_p=20.0)
    env.reset(seed=0)
    lap = env.unwrapped.task.schedule.lap_frames
    for k in range(1, 33 + lap + 1):
        _, _, terminated, truncated, _ = env.step(np.zeros(2))
        assert not terminated and truncated is (k == 33 + lap)
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_true_features_are_the_noise_free_features_and_none_once_lost(env_id: str) -> None:
    quiet = gym.make(env_id, noise_px=0.0, latency_frames=0)
    noisy = gym.make(env_id, noise_px=1.0, latency_frames=0)
    obs, _ = quiet.reset(seed=3)
    noisy_obs, _ = noisy.reset(seed=3)
    true = quiet.unwrapped.true_features()
    np.testing.assert_array_equal(true, obs["achieved_goal"])
    np.testing.assert_array_equal(noisy.unwrapped.true_features(), true)  # the same state
    noise = noisy_obs["achieved_goal"] - true
    assert np.all(noise != 0) and float(np.sqrt(np.mean(noise**2))) < 5.0  # 1 px of noise
    true[:] = -1.0  # a copy: the env's own state is untouched
    np.testing.assert_array_equal(quiet.unwrapped.true_features(), obs["achieved_goal"])
    for env in (quiet, noisy):
        env.close()
    env = gym.make("uvs_gym/MicroPosition-v0", terminate_on_success=False)
    env.reset(seed=0)
    for _ in range(400):
        *_, terminated, _, info = env.step(env.action_space.high * [1.0, 0.0])
        if terminated:
            break
    assert info["features_lost"] and env.unwrapped.true_features() is None
    env.close()


def test_a_vision_failure_with_the_feature_in_view_is_a_loss(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Pixel mode: when the vision pipeline finds no features although the true ones are in
    view, the step is lost (terminated, ``features_lost``), not a dropped frame."""
    env = gym.make("uvs_gym/MicroPosition-v0", features="pixels", terminate_on_success=False)
    env.reset(seed=0)
    u = env.unwrapped
    monkeypatch.setattr(u.task, "image_features", lambda image: None)
    _, _, terminated, _, info = env.step(np.zeros(2))
    assert u.task.true_features(u.data) is not None
    assert terminated and info["features_lost"] and not info["features_valid"]
    env.close()


def test_a_read_of_several_frames_averages_the_noise_and_stops_at_a_failure(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The task's ``read(frames)`` (the taught goal of shape alignment): the mean of
    ``frames`` noisy measurements, one deterministic one otherwise, and (None, true) as soon
    as a measurement fails."""
    env = gym.make("uvs_gym/MicroPosition-v0", noise_px=1.0)
    env.reset(seed=0)
    ctx = env.unwrapped._ctx
    true = env.unwrapped.task.true_features(env.unwrapped.data)
    means = np.array([ctx.read(25)[0] - true for _ in range(40)])
    assert means.std() == pytest.approx(1.0 / 5.0, rel=0.2)  # sigma / sqrt(25)
    env.close()
    env = gym.make("uvs_gym/MicroPosition-v0", features="pixels")
    env.reset(seed=0)
    u = env.unwrapped
    monkeypatch.setattr(u.task, "image_features", lambda image: None)
    measured, seen = u._ctx.read(3)
    assert measured is None and seen is not None
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_reset_reports_valid_features_and_a_seeded_calibration(env_id: str) -> None:
    """reset's ``info``: the start features valid, not lost, the action not clipped (bools,
    as a step's); ``calibration`` is the task's nominal one before the first reset and,
    without ``calibration_error``, after it, else a perturbation drawn from the reset's seed
    (the same seed, the same calibration)."""
    env = gym.make(env_id)
    nominal = env.unwrapped.task.calibration()
    np.testing.assert_array_equal(env.unwrapped.calibration.K, nominal.K)  # before any reset
    _, info = env.reset(seed=0)
    flags = [info[k] for k in ("features_valid", "features_lost", "action_clipped")]
    assert flags == [True, False, False] and all(type(f) is bool for f in flags)
    assert env.unwrapped.calibration is not None
    np.testing.assert_array_equal(env.unwrapped.calibration.K, nominal.K)
    env.close()
    Ks = []
    for seed in (0, 0, 1, 2, 3):
        env = gym.make(env_id, calibration_error=0.1)
        env.reset(seed=seed)
        K = env.unwrapped.calibration.K
        assert {round(K[0, 0] / nominal.K[0, 0], 9), round(K[1, 1] / nominal.K[1, 1], 9)} <= {
            0.9,
            1.1,
        }
        Ks.append(K)
        env.close()
    np.testing.assert_array_equal(Ks[0], Ks[1])
    assert any(not np.array_equal(Ks[0], K) for K in Ks[2:])


def test_a_start_pose_the_vision_cannot_measure_is_an_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Pixel mode: a reset whose first image gives no features although the true ones are in
    view raises a clear RuntimeError (there is nothing to servo from)."""
    env = gym.make("uvs_gym/MicroPosition-v0", features="pixels")
    u = env.unwrapped
    monkeypatch.setattr(u.task, "image_features", lambda image: None)
    with pytest.raises(RuntimeError, match="start pose does not show the features"):
        env.reset(seed=0)
    assert u.task.true_features(u.data) is not None
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_encoders_space_is_the_axis_limits_and_5_percent_more(env_id: str) -> None:
    """``observation`` (the encoders) is bounded by the axis limits plus 5 %, as documented:
    MuJoCo's limits are soft, so a reading at or a little past a limit is in the space."""
    env = gym.make(env_id)
    u = env.unwrapped
    box = env.observation_space["observation"]
    np.testing.assert_allclose(box.high, 1.05 * u.robot.limits, rtol=1e-12)
    np.testing.assert_array_equal(box.low, -box.high)
    obs, _ = env.reset(seed=0)
    for edge in (u.robot.limits, -1.02 * u.robot.limits):
        obs["observation"] = np.asarray(edge, dtype=np.float64)
        assert env.observation_space.contains(obs)
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_feature_spaces_span_half_an_image_either_side(env_id: str) -> None:
    """``achieved_goal`` and ``desired_goal``: x from -0.5 to 1.5 times the image width, y
    likewise in the height (as documented), float64; the action space is float32. Making,
    resetting and stepping an env warns of nothing (no bound's precision lost in a cast)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(env_id)
        env.reset(seed=0)
        env.step(np.zeros(env.action_space.shape, dtype=np.float32))
    u = env.unwrapped
    size = np.tile([u.camera.width, u.camera.height], u.task.n_features // 2)
    for key in ("achieved_goal", "desired_goal"):
        box = env.observation_space[key]
        assert box.dtype == np.float64
        np.testing.assert_array_equal(box.low, -0.5 * size)
        np.testing.assert_array_equal(box.high, 1.5 * size)
    assert env.action_space.dtype == np.float32
    np.testing.assert_array_equal(env.action_space.high, u.robot.max_speed.astype(np.float32))
    env.close()
