"""PA10ShapeAlign-v0: the contract, determinism, both feature modes, solvability, bad input."""

from __future__ import annotations

import pickle
import warnings

import cv2
import gymnasium as gym
import numpy as np
import pytest

from tests.conftest import INFO_KEYS, checker_warnings
from uvs_gym.calibration import Calibration
from uvs_gym.vision import bitangents

ENV_ID = "uvs_gym/PA10ShapeAlign-v0"


def true_jacobian_step(env: gym.Env, obs: dict, gain: float = 3.0) -> np.ndarray:
    """Test-only proportional controller on the true composite Jacobian: qdot = -g J^+ e."""
    jac = env.unwrapped.true_jacobian()
    return -gain * np.linalg.pinv(jac) @ (obs["achieved_goal"] - obs["desired_goal"])


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_env_checkers(features: str) -> None:
    """Gymnasium's and SB3's env checkers pass with only the documented warning."""
    assert checker_warnings(ENV_ID, features=features) == []


def test_spaces_info_and_calibration() -> None:
    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=3)
    assert set(info) == INFO_KEYS
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (3,)
    np.testing.assert_allclose(env.action_space.high, [1.0, 2.0, 2 * np.pi])
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (6,)
    u = env.unwrapped
    assert u.dt == pytest.approx(1.0 / 30.0)
    assert u.frame_skip * u.model.opt.timestep == pytest.approx(u.dt)
    cal = u.calibration
    assert isinstance(cal, Calibration)
    np.testing.assert_allclose(cal.K, [[1000, 0, 160], [0, 1000, 120], [0, 0, 1]])
    np.testing.assert_allclose(cal.R, [[-1, 0, 0], [0, 0, -1], [0, -1, 0]])
    np.testing.assert_allclose(cal.t, [0.0, 1.0, 2.0])
    jac = cal.jacobian(obs["observation"])
    assert jac.shape == (6, 3)
    # joints 2, 4, 6 move the tool in the xz-plane only: no V_y, Omega_x, Omega_z
    np.testing.assert_allclose(jac[[1, 3, 5]], 0.0, atol=1e-9)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert set(info) == INFO_KEYS
    env.close()


def test_calibration_error_perturbs_what_ibvs_reads() -> None:
    env = gym.make(ENV_ID, calibration_error=0.1)
    obs, _ = env.reset(seed=0)
    cal = env.unwrapped.calibration
    assert cal.error == 0.1
    assert {round(cal.K[0, 0]), round(cal.K[1, 1])} <= {900, 1100}
    assert cal.depth_m in (pytest.approx(1.8), pytest.approx(2.2))
    exact = gym.make(ENV_ID).unwrapped
    exact.reset(seed=0)
    j_true = exact.calibration.jacobian(obs["observation"])[:3]
    j_cal = cal.jacobian(obs["observation"])[:3]
    big = np.abs(j_true) > 1e-6
    ratio = j_cal[big] / j_true[big]
    np.testing.assert_allclose(ratio, ratio[0])
    assert ratio[0] in (pytest.approx(0.9), pytest.approx(1.1))
    env.close()


CUSTOM_K = [[900.0, 0.0, 150.0], [0.0, 1100.0, 130.0], [0.0, 0.0, 1.0]]


@pytest.mark.parametrize(
    "camera", [{}, {"image_size": (480, 360)}, {"image_size": (256, 200)}, {"K": CUSTOM_K}]
)
def test_projection_matches_rendering(camera: dict) -> None:
    """The plate's outline projected with the Calibration numbers covers the pixels the
    renderer shows dark: their centroids agree within 0.5 px (the thesis 5.1.1 camera, at
    other sizes, and with another K)."""
    env = gym.make(ENV_ID, render_mode="rgb_array", render_overlay=False, **camera)
    env.reset(seed=1)
    u = env.unwrapped
    for action in ([0.0, 0.0, 0.0], [0.05, -0.1, 0.3]):
        for _ in range(5):
            env.step(np.array(action))
        cal = u.calibration
        world = u.task._to_world(u.data, u.task._outline)
        cam = world @ cal.R.T + cal.t
        px = (cam[:, :2] / cam[:, 2:]) * [cal.K[0, 0], cal.K[1, 1]] + cal.K[:2, 2]
        m = cv2.moments(px.astype(np.float32))
        expected = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
        gray = cv2.cvtColor(env.render(), cv2.COLOR_RGB2GRAY)
        dark = (gray < 128).astype(np.float64)
        ys, xs = np.nonzero(dark)
        measured = np.array([xs.mean(), ys.mean()])
        assert np.linalg.norm(measured - expected) < 0.5, (measured, expected)
    env.close()


def test_seeded_determinism_and_pickle() -> None:
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, (100, 3))

    def rollout(env: gym.Env) -> list:
        out = [env.reset(seed=42)]
        for a in actions:
            out.append(env.step(a))
        return out

    env_a, env_b = gym.make(ENV_ID), gym.make(ENV_ID)
    ra, rb = rollout(env_a), rollout(env_b)
    assert pickle.dumps(ra) == pickle.dumps(rb)
    clone = pickle.loads(pickle.dumps(env_a.unwrapped))
    assert pickle.dumps(rollout(clone)) == pickle.dumps(ra)
    other = env_a.reset(seed=43)[0]["desired_goal"]
    assert not np.allclose(other, ra[0][0]["desired_goal"])


def test_reset_options_fix_the_taught_pose() -> None:
    env = gym.make(ENV_ID, noise_px=0.0)
    motion = (0.04, -0.03, 0.2, 1.0)
    g1 = env.reset(seed=1, options={"teach_motion": motion})[0]["desired_goal"]
    g2 = env.reset(seed=2, options={"teach_motion": motion})[0]["desired_goal"]
    np.testing.assert_array_equal(g1, g2)
    start = env.reset(seed=1, options={"teach_motion": (0, 0, 0, 1.0)})[0]
    np.testing.assert_allclose(start["achieved_goal"], start["desired_goal"], atol=1e-9)
    with pytest.raises(ValueError, match="teach_motion"):
        env.reset(options={"teach_motion": (0.5, 0, 0, 3.0)})  # 1.5 m: out of view
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"goal": 1})
    env.close()


def test_model_features_equal_bitangents_of_projected_outline() -> None:
    """Model mode projects the plate's tangent points; the bitangents of the projected
    outline give the same midpoints (projective invariance, thesis 4.2.1)."""
    env = gym.make(ENV_ID, noise_px=0.0, latency_frames=0)
    obs, _ = env.reset(seed=5)
    u = env.unwrapped
    for _ in range(30):
        outline = u.task.outline_pixels(u.data)
        segs = bitangents(outline)
        np.testing.assert_allclose(segs.mean(axis=1).ravel(), obs["achieved_goal"], atol=0.1)
        obs, *_ = env.step(np.array([0.03, -0.05, 0.2]))


def test_model_and_pixel_features_agree() -> None:
    """Over a seeded rollout the pipeline on the rendering and the model projection agree
    within 1 px per coordinate (measured: well below that; see the benchmark)."""
    env = gym.make(ENV_ID, features="pixels", latency_frames=0)
    obs, info = env.reset(seed=7)
    u = env.unwrapped
    worst = 0.0
    for k in range(40):
        true = u.task.true_features(u.data)
        worst = max(worst, float(np.abs(obs["achieved_goal"] - true).max()))
        action = true_jacobian_step(env, obs, gain=1.0) if k < 30 else np.array([0.05, -0.1, 0.4])
        obs, _, terminated, _, info = env.step(action)
        assert not terminated or info["is_success"]
        if terminated:
            obs, info = env.reset()
    assert worst < 1.0
    env.close()


@pytest.mark.parametrize(("features", "tolerance_px"), [("model", 1.0), ("pixels", 1.5)])
def test_true_jacobian_controller_solves_the_task(features: str, tolerance_px: float) -> None:
    """With the true Jacobian the task is solvable: model features settle below 1 px (the
    thesis's calibrated result); on rendered images the bitangent pipeline's own error
    (about 0.3 px per tangent point) leaves the true error near 1 px (measured 0.6-1.1)."""
    env = gym.make(ENV_ID, features=features, terminate_on_success=False)
    obs, info = env.reset(seed=11)
    start_error = info["true_error_px"]
    errors = []
    for _ in range(150):
        obs, _, terminated, _truncated, info = env.step(true_jacobian_step(env, obs))
        errors.append(info["true_error_px"])
        assert not terminated
    assert start_error > 5.0
    assert max(errors[-30:]) < tolerance_px
    env.close()


def test_bad_input() -> None:
    env = gym.make(ENV_ID)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0, 0.0]))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4))
    _, _, _, _, info = env.step(np.array([0.0, 100.0, 0.0]))
    assert info["action_clipped"]
    _, _, _, _, info = env.step(np.zeros(3))
    assert not info["action_clipped"]
    for kwargs, pattern in [
        ({"features": "foo"}, "features='foo'.*'model', 'pixels'"),
        ({"reward_type": "shaped"}, "reward_type"),
        ({"render_mode": "rgb"}, "render_mode"),
        ({"noise_px": -1.0}, "noise_px"),
        ({"latency_frames": -1}, "latency_frames"),
        ({"success_px": 0.0}, "success_px"),
        ({"calibration_error": float("nan")}, "calibration_error"),
        ({"zoom": 2.0}, "unknown argument.*zoom"),
    ]:
        with warnings.catch_warnings(), pytest.raises(ValueError, match=pattern):
            warnings.filterwarnings("ignore", ".*initialised with render_mode")
            gym.make(ENV_ID, **kwargs)  # gymnasium warns on the bad render_mode, then we raise
    with pytest.raises(TypeError, match=r"latency_frames=1\.5 must be an integer"):
        gym.make(ENV_ID, latency_frames=1.5)
    env.close()


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_shape_leaving_the_image_ends_the_episode_cleanly(features: str) -> None:
    env = gym.make(ENV_ID, features=features)
    env.reset(seed=0)
    for _ in range(120):
        obs, reward, terminated, _truncated, info = env.step(np.array([0.0, 0.0, 3.0]))
        assert np.isfinite(reward) and env.observation_space.contains(obs)
        if terminated:
            break
    assert terminated and info["features_lost"] and not info["features_valid"]
    assert not info["is_success"]
    env.close()


def test_compute_reward_batches_and_sparse() -> None:
    env = gym.make(ENV_ID, reward_type="sparse", success_px=2.0)
    u = env.unwrapped
    a = np.zeros((4, 6))
    d = np.zeros((4, 6))
    d[:, 0] = [0.0, 1.0, 2.5, 10.0]
    np.testing.assert_array_equal(u.compute_reward(a, d, {}), [0.0, 0.0, -1.0, -1.0])
    dense = gym.make(ENV_ID).unwrapped
    np.testing.assert_allclose(dense.compute_reward(a, d, {}), -d[:, 0])
    _obs, _info = env.reset(seed=0)
    _, reward, *_ = env.step(np.zeros(3))
    assert reward in (0.0, -1.0)


def test_render_modes() -> None:
    env = gym.make(ENV_ID, render_mode="rgb_array")
    env.reset(seed=0)
    img = env.render()
    assert img.shape == (240, 320, 3) and img.dtype == np.uint8
    depth_env = gym.make(ENV_ID, render_mode="depth_array")
    depth_env.reset(seed=0)
    depth = depth_env.render()
    assert depth.shape == (240, 320)
    centre = depth[120, 160]
    assert 1.7 < centre < 2.0  # the plate, ~1.88 m in front of the camera
    env.close()
    depth_env.close()
    env.close()  # closing twice is harmless


def test_latency_delays_the_measured_features() -> None:
    """With latency_frames=L the features seen at step k are those of step k - L."""
    actions = np.tile([0.05, -0.1, 0.3], (8, 1))
    seen = {}
    for latency in (0, 2):
        env = gym.make(ENV_ID, noise_px=0.0, latency_frames=latency)
        obs, _ = env.reset(seed=4)
        seen[latency] = [obs["achieved_goal"]]
        for a in actions:
            obs, *_ = env.step(a)
            seen[latency].append(obs["achieved_goal"])
        env.close()
    np.testing.assert_array_equal(seen[2][2:], seen[0][:-2])
    np.testing.assert_array_equal(seen[2][0], seen[2][1])  # before any image arrives: the first


def test_noise_has_the_requested_std_and_true_error_ignores_it() -> None:
    env = gym.make(ENV_ID, noise_px=0.5, latency_frames=0, terminate_on_success=False)
    obs, _ = env.reset(seed=9)
    u = env.unwrapped
    residuals = []
    for _ in range(200):
        obs, _, _, _, info = env.step(np.zeros(3))
        true = u.task.true_features(u.data)
        residuals.append(obs["achieved_goal"] - true)
        expected = np.linalg.norm(true - u.task.desired(0.0)[1])
        assert info["true_error_px"] == pytest.approx(expected)
    assert np.std(residuals) == pytest.approx(0.5, rel=0.1)
    assert abs(np.mean(residuals)) < 0.05


@pytest.mark.parametrize("turn", [-0.3, 0.3])
def test_feature_order_survives_a_rotated_taught_pose(turn: float) -> None:
    """Teach a pose turned by 0.45 rad (26 deg) about the camera axis: the pipeline's midpoints
    keep the model's order (deepest concavity first), each within 1 px of the model's."""
    env = gym.make(ENV_ID, features="pixels", noise_px=0.0)
    obs, info = env.reset(seed=0, options={"teach_motion": (0.0, 0.0, turn, 1.5)})
    u = env.unwrapped
    start_pixels = obs["achieved_goal"]
    np.testing.assert_allclose(start_pixels, u.task.true_features(u.data), atol=1.0)
    np.testing.assert_allclose(obs["desired_goal"], u.task.desired(0.0)[1], atol=1.0)
    assert info["true_error_px"] > 20.0  # the taught pose is really turned
    env.close()


def test_image_size_and_K_set_the_camera_the_spaces_and_the_calibration() -> None:
    env = gym.make(ENV_ID, image_size=(640, 480))
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    np.testing.assert_allclose(u.calibration.K, [[2000, 0, 320], [0, 2000, 240], [0, 0, 1]])
    assert env.render is not None and u.camera_image().shape == (480, 640, 3)
    assert env.observation_space["achieved_goal"].high[:2].tolist() == [960.0, 720.0]
    small = gym.make(ENV_ID)
    small_obs, _ = small.reset(seed=0)  # the same scene seen with twice the pixels
    np.testing.assert_allclose(obs["achieved_goal"], 2 * small_obs["achieved_goal"], atol=1.5)
    custom = gym.make(ENV_ID, K=np.array(CUSTOM_K)).unwrapped
    np.testing.assert_array_equal(custom.calibration.K, CUSTOM_K)
    env.close()


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"image_size": 320}, TypeError, "image_size=320 must be a .width, height. pair"),
        ({"image_size": (320.0, 240)}, TypeError, "pair of integers"),
        ({"image_size": "320x240"}, TypeError, "image_size"),
        ({"image_size": (32, 240)}, ValueError, "each side must be 64-4096 px"),
        ({"image_size": (np.int64(320), np.int32(240))}, None, ""),
        ({"K": "K"}, TypeError, "K='K' must be a 3x3 array"),
        ({"K": np.eye(2)}, ValueError, "K is not a valid camera matrix"),
        ({"K": [[1000, 5, 160], [0, 1000, 120], [0, 0, 1]]}, ValueError, "zero skew"),
        ({"K": [[1000, 0, 400], [0, 1000, 120], [0, 0, 1]]}, ValueError, "outside the 320x240"),
    ],
)
def test_bad_image_size_and_K_are_refused(kwargs: dict, error: type | None, match: str) -> None:
    if error is None:
        gym.make(ENV_ID, **kwargs).close()
        return
    with pytest.raises(error, match=match):
        gym.make(ENV_ID, **kwargs)
