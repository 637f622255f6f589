"""MicroPosition-v0 and MicroTrajectory-v0: the microscope, the stage, the zoom, the contract."""

from __future__ import annotations

import pickle

import cv2
import gymnasium as gym
import numpy as np
import pytest

from tests.conftest import INFO_KEYS, checker_warnings
from uvs_gym.metrics import accuracy_precision

POSITION = "uvs_gym/MicroPosition-v0"
TRAJECTORY = "uvs_gym/MicroTrajectory-v0"
MICRO_IDS = (POSITION, TRAJECTORY)


def true_jacobian_step(env: gym.Env, obs: dict, gain: float = 4.0) -> np.ndarray:
    """Test-only proportional controller on the true Jacobian (m/s)."""
    jac = env.unwrapped.true_jacobian()
    return -gain * np.linalg.pinv(jac) @ (obs["achieved_goal"] - obs["desired_goal"])


@pytest.mark.parametrize("env_id", MICRO_IDS)
@pytest.mark.parametrize("features", ["model", "pixels"])
def test_env_checkers(env_id: str, features: str) -> None:
    assert checker_warnings(env_id, features=features) == []


@pytest.mark.parametrize("zoom", [1.0, 4.0])
def test_contract_and_calibration(zoom: float) -> None:
    env = gym.make(POSITION, zoom=zoom)
    obs, info = env.reset(seed=0)
    assert set(info) == INFO_KEYS | {"zoom"} and info["zoom"] == zoom
    np.testing.assert_allclose(env.action_space.high, 1.5e-3, rtol=1e-6)
    assert env.unwrapped.dt == pytest.approx(1.0 / 33.0, rel=1e-3)
    assert env.unwrapped.metadata["render_fps"] == 33
    assert info["true_error_px"] == pytest.approx(np.hypot(50.0, 50.0))
    pixel = 6.18e-6 / zoom
    assert info["error_m"] == pytest.approx(info["true_error_px"] * pixel)
    cal = env.unwrapped.calibration
    assert cal.pixel_size_m == pytest.approx(pixel)
    np.testing.assert_allclose(cal.jacobian(obs["observation"])[:3], np.eye(3)[:, :2], atol=1e-12)
    # encoders read in 50 nm steps
    np.testing.assert_allclose(obs["observation"] / 50e-9, np.round(obs["observation"] / 50e-9))


@pytest.mark.parametrize("zoom", [1.0, 4.0])
@pytest.mark.parametrize("features", ["model", "pixels"])
def test_pixel_size_and_stage_angle(zoom: float, features: str) -> None:
    """Moving the x stage by d moves the feature by d / pixel size, along the episode's
    stage direction in the image (rotated by its unknown angle), within 1 %."""
    env = gym.make(POSITION, zoom=zoom, features=features, noise_px=0.0, latency_frames=0)
    obs, _ = env.reset(seed=3)
    u = env.unwrapped
    start_q, start_s = obs["observation"].copy(), obs["achieved_goal"].copy()
    for _ in range(20):
        obs, *_ = env.step(np.array([0.6e-3 / zoom, 0.0]))
    for _ in range(10):
        obs, *_ = env.step(np.zeros(2))
    moved = obs["observation"] - start_q
    shift = obs["achieved_goal"] - start_s
    expected_px = abs(moved[0]) / (6.18e-6 / zoom)
    assert expected_px > 50.0 and abs(moved[1]) < 1e-7
    assert np.linalg.norm(shift) == pytest.approx(expected_px, rel=0.01)
    angle = u.task.camera.angle
    direction = np.array([np.cos(angle), np.sin(angle)])  # image of the stage x axis
    np.testing.assert_allclose(shift / np.linalg.norm(shift), direction, atol=0.01)


def test_stage_angles_differ_between_episodes() -> None:
    env = gym.make(POSITION)
    angles = set()
    for seed in range(5):
        env.reset(seed=seed)
        angles.add(round(env.unwrapped.task.camera.angle, 6))
    assert len(angles) == 5 and max(abs(a) for a in angles) <= np.deg2rad(20.0)


@pytest.mark.parametrize(
    ("zoom", "size"), [(1.0, (640, 480)), (4.0, (640, 480)), (4.0, (960, 720))]
)
def test_model_and_pixel_feature_agree(zoom: float, size: tuple[int, int]) -> None:
    env = gym.make(POSITION, zoom=zoom, features="pixels", latency_frames=0, image_size=size)
    obs, _ = env.reset(seed=1)
    u = env.unwrapped
    worst = 0.0
    for _ in range(60):
        obs, _, terminated, _, info = env.step(true_jacobian_step(env, obs, gain=2.0))
        assert info["features_valid"] and not terminated
        worst = max(worst, float(np.abs(obs["achieved_goal"] - u.task.true_features(u.data)).max()))
    assert worst < 0.5


@pytest.mark.parametrize("zoom", [1.0, 4.0])
@pytest.mark.parametrize("features", ["model", "pixels"])
def test_true_jacobian_step_settles_within_a_pixel(zoom: float, features: str) -> None:
    env = gym.make(POSITION, zoom=zoom, features=features, terminate_on_success=False)
    obs, info = env.reset(seed=2)
    assert info["true_error_px"] == pytest.approx(70.71, abs=0.01)
    errors = []
    for _ in range(120):
        obs, _, terminated, _, info = env.step(true_jacobian_step(env, obs))
        errors.append(info["true_error_px"])
        assert not terminated
    assert max(errors[-30:]) < 1.0


def test_zoom_schedule_changes_the_optics_not_the_calibration() -> None:
    env = gym.make(POSITION, zoom=1.0, zoom_schedule=[(0.5, 4.0)], noise_px=0.0, latency_frames=0)
    obs, info = env.reset(seed=4)
    u = env.unwrapped
    centre = u.task.camera.principal
    calibration = u.calibration
    before = None
    for _ in range(40):
        previous = obs
        obs, _, terminated, _, info = env.step(np.zeros(2))
        assert not terminated
        if info["zoom"] == 4.0 and before is None:
            before = previous
            for key in ("achieved_goal", "desired_goal"):  # both scale about the centre
                np.testing.assert_allclose(
                    obs[key] - centre, 4.0 * (previous[key] - centre), atol=1e-6
                )
            assert info["time_s"] == pytest.approx(0.5, abs=1.0 / 33)
    assert before is not None
    assert u.calibration is calibration and calibration.pixel_size_m == pytest.approx(6.18e-6)


def test_zoom_change_in_pixel_mode_keeps_tracking() -> None:
    env = gym.make(POSITION, zoom=1.0, features="pixels", zoom_schedule=[(0.3, 4.0)])
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    for _ in range(30):
        obs, _, terminated, _, info = env.step(np.zeros(2))
        assert info["features_valid"] and not terminated
    assert info["zoom"] == 4.0
    assert np.abs(obs["achieved_goal"] - u.task.true_features(u.data)).max() < 1.0


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_zoom_change_while_moving_keeps_tracking_the_tip(seed: int) -> None:
    """The stage moves through a 1X -> 4X change: the tracker finds the tip with its template
    scaled by the ratio (not a template grabbed at the predicted spot, which tracked a point
    one frame's motion away, 10-30 px at 4X), so it stays on the tip."""
    env = gym.make(POSITION, zoom=1.0, features="pixels", zoom_schedule=[(0.3, 4.0)])
    obs, _ = env.reset(seed=seed)
    u = env.unwrapped
    towards = obs["desired_goal"] - obs["achieved_goal"]  # the step stays in view at 4X
    image_speed = 3.0 * 33 * towards / np.linalg.norm(towards)  # 3 px per frame at 1X
    velocity = np.linalg.pinv(u.true_jacobian()) @ image_speed
    offsets = []
    for _ in range(16):
        obs, _, terminated, _, info = env.step(velocity)
        assert not terminated
        offsets.append(np.abs(u.task.point.tracker.center - u.task.true_features(u.data)).max())
    assert info["zoom"] == 4.0
    assert max(offsets) < 1.0, offsets


@pytest.mark.parametrize("trajectory", ["square", "circle", "sine"])
def test_micro_trajectory_lap(trajectory: str) -> None:
    env = gym.make(TRAJECTORY, trajectory=trajectory, zoom=4.0, n_p=2.0)
    obs, _ = env.reset(seed=0)
    previous = obs["desired_goal"]
    errors, steps = [], 0
    while True:
        u = env.unwrapped
        velocity = (obs["desired_goal"] - previous) / u.dt
        previous = obs["desired_goal"]
        error = obs["achieved_goal"] - obs["desired_goal"]
        action = np.linalg.pinv(u.true_jacobian()) @ (velocity - 4.0 * error)
        obs, _, terminated, truncated, info = env.step(action)
        steps += 1
        if info["on_trajectory"]:
            errors.append(info["true_error_px"])
        if terminated or truncated:
            break
    assert truncated and not info["features_lost"]
    assert steps == 33 + u.task.schedule.lap_frames
    accuracy, _ = accuracy_precision(np.array(errors))
    assert accuracy < 3.0  # 66 px/s behind a 1-frame latency and the stage's velocity lag


def test_seeded_determinism_and_pickle() -> None:
    actions = np.random.default_rng(0).uniform(-1e-3, 1e-3, (50, 2))

    def rollout(env: gym.Env) -> bytes:
        out = [env.reset(seed=8)]
        out += [env.step(a) for a in actions]
        return pickle.dumps(out)

    for env_id in MICRO_IDS:
        a = gym.make(env_id, zoom=4.0, zoom_schedule=[(0.5, 2.0)])
        b = gym.make(env_id, zoom=4.0, zoom_schedule=[(0.5, 2.0)])
        first = rollout(a)
        assert first == rollout(b)
        assert rollout(pickle.loads(pickle.dumps(a.unwrapped))) == first


def test_bad_input() -> None:
    for env_id in MICRO_IDS:
        for kwargs, pattern in [
            ({"zoom": 0.5}, "0.75-11.25"),
            ({"zoom": 12.0}, "0.75-11.25"),
            ({"zoom_schedule": [(2.0, 4.0), (1.0, 1.0)]}, "increase"),
            ({"zoom_schedule": [(1.0, 20.0)]}, "0.75-11.25"),
            ({"zoom_schedule": [(-1.0, 2.0)]}, "time"),
            ({"zoom_schedule": [(1.0,)]}, "pairs"),
            ({"features": "ccd"}, "features"),
            ({"trajectory_size": 3}, "unknown argument"),
        ]:
            with pytest.raises(ValueError, match=pattern):
                gym.make(env_id, **kwargs)
        for kwargs, pattern in [
            ({"zoom": "4X"}, "zoom='4X' must be a number"),
            ({"zoom_schedule": "4X at 1 s"}, "list"),
            ({"zoom_schedule": [(1.0, "4X")]}, "zoom_schedule zoom='4X' must be a number"),
            ({"zoom_schedule": [3.0]}, "pairs"),
        ]:
            with pytest.raises(TypeError, match=pattern):
                gym.make(env_id, **kwargs)
    for step in ((600.0, 0.0), (np.nan, 1.0), (1.0, 2.0, 3.0), [(1.0, 2.0), (3.0,)]):
        with pytest.raises(ValueError, match="step_px"):
            gym.make(POSITION, step_px=step)
    for step in ("big", "50", ("50", "50"), None, True):
        with pytest.raises(TypeError, match="step_px"):
            gym.make(POSITION, step_px=step)
    with pytest.raises(ValueError, match="trajectory"):
        gym.make(TRAJECTORY, trajectory="zigzag")
    env = gym.make(POSITION)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.inf, 0.0]))
    _, _, _, _, info = env.step(np.array([1.0, 0.0]))  # 1 m/s: clipped to 1.5 mm/s
    assert info["action_clipped"]


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_gripper_leaving_the_view_ends_the_episode_cleanly(features: str) -> None:
    env = gym.make(POSITION, zoom=4.0, features=features)
    env.reset(seed=0)
    for _ in range(200):
        obs, reward, terminated, truncated, info = env.step(np.array([1.5e-3, 1.5e-3]))
        assert np.isfinite(reward) and env.observation_space.contains(obs)
        if terminated or truncated:
            break
    assert terminated and info["features_lost"] and not info["features_valid"]


def test_step_size_argument() -> None:
    env = gym.make(POSITION, step_px=30.0)
    _, info = env.reset(seed=0)
    assert info["true_error_px"] == pytest.approx(np.hypot(30.0, 30.0))
    env = gym.make(POSITION, step_px=(-40.0, 10.0))
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs["desired_goal"] - obs["achieved_goal"], [-40, 10], atol=1.5)


def test_the_microscope_image_is_blurred_by_its_point_spread_function() -> None:
    import cv2

    from uvs_gym.sim.camera import MICROSCOPE_PSF_PX, CameraRenderer

    env = gym.make("uvs_gym/MicroPosition-v0", features="pixels")
    env.reset(seed=0)
    u = env.unwrapped
    assert u.model.vis.quality.offsamples == 0  # the blur replaces multisampling
    raw = CameraRenderer(u.model, u.camera.name, u.camera.width, u.camera.height)
    sharp = raw.rgb(u.data).copy()
    blurred = cv2.GaussianBlur(sharp, (0, 0), MICROSCOPE_PSF_PX)
    np.testing.assert_array_equal(u.camera_image(), blurred)
    assert np.abs(u.camera_image().astype(int) - sharp).max() > 20  # the edges are softened
    raw.close()
    env.close()


@pytest.mark.parametrize("env_id", [POSITION, "uvs_gym/MicroTrajectory-v0"])
def test_image_size_keeps_the_field_and_scales_the_pixels(env_id: str) -> None:
    env = gym.make(env_id, image_size=(320, 240), zoom=2.0)
    env.reset(seed=0)
    u = env.unwrapped
    assert u.camera_image().shape == (240, 320, 3)
    assert u.observation_space["desired_goal"].high[:2].tolist() == [480.0, 360.0]
    assert u.task.camera.pixel_size == pytest.approx(2 * 6.18e-6 / 2.0)  # 4 mm over 320 px
    assert u.calibration.K[0, 0] == pytest.approx(1.0 / u.task.camera.pixel_size)
    env.close()


def test_stage_encoders_round_half_to_even_like_numpy() -> None:
    """The encoders quantise to 50 nm exactly as ``(q / step).round() * step`` does, halves
    included (round half to even), bit for bit."""
    from uvs_gym.sim.stage import ENCODER_STEP

    env = gym.make(POSITION)
    env.reset(seed=0)
    u = env.unwrapped
    rng = np.random.default_rng(4)
    halves = (np.arange(-6, 6) + 0.5) * ENCODER_STEP  # ties: 0.5 -> 0, 1.5 -> 2, ...
    for q in [*rng.uniform(-1e-3, 1e-3, (50, 2)), *halves.reshape(-1, 2)]:
        u.data.qpos[u.robot.qpos_adr[:2]] = q
        reading = u.robot.encoders(u.data)
        expected = (q / ENCODER_STEP).round() * ENCODER_STEP
        assert reading.dtype == np.float64 and reading.tobytes() == expected.tobytes(), q


SUPERSAMPLE = 8


def _drawn_gripper(env: gym.Env, shape: tuple[int, int]) -> np.ndarray:
    """The gripper's top faces (its box geoms) drawn where the microscope's projection puts
    them: grey levels of their colours on the backlight's, area-sampled from an 8x image and
    blurred by the optics' point-spread function, as the renderer's image is."""
    u = env.unwrapped
    model, data, camera = u.model, u.data, u.task.camera
    h, w = shape
    big = np.full((h * SUPERSAMPLE, w * SUPERSAMPLE), 0.86, np.float32)
    geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == u.task.scene.gripper_body]
    for g in sorted(geoms, key=lambda g: data.geom_xpos[g][2] + model.geom_size[g][2]):
        sx, sy, sz = model.geom_size[g]
        face = np.array([[-sx, -sy, sz], [sx, -sy, sz], [sx, sy, sz], [-sx, sy, sz]])
        world = data.geom_xpos[g] + face @ data.geom_xmat[g].reshape(3, 3).T
        corners = (camera.project(world) + 0.5) * SUPERSAMPLE - 0.5  # pixel centres at k + 0.5
        grey = float(model.geom_rgba[g][:3].mean())
        cv2.fillPoly(big, [np.round(corners * 256).astype(np.int32)], grey, shift=8)
    small = cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA)
    return cv2.GaussianBlur(small, (0, 0), camera.psf_px)


@pytest.mark.parametrize("zoom", [1.0, 4.0])
def test_the_projected_tip_is_where_the_rendered_image_shows_it(zoom: float) -> None:
    """Projection against rendering, with the stage turned (-16.6 deg for this seed): the
    gripper drawn where ``MicroscopeCamera.project`` puts it and the rendered sensor image
    agree, by phase correlation of a 96 px window around the tip, within 0.5 px. The tracker
    cannot show a projection error (it starts from the projection); this compares absolute
    positions."""
    env = gym.make(POSITION, zoom=zoom)
    env.reset(seed=3)
    u = env.unwrapped
    assert abs(np.rad2deg(u.task.camera.angle)) > 10.0
    image = u.camera_image().mean(axis=2).astype(np.float64)
    drawn = _drawn_gripper(env, image.shape).astype(np.float64)
    tip = u.task.true_features(u.data)
    r = 48
    x, y = np.round(tip).astype(int)
    assert r <= x <= image.shape[1] - r and r <= y <= image.shape[0] - r  # the window in view
    window = cv2.createHanningWindow((2 * r, 2 * r), cv2.CV_64F)
    crop = np.s_[y - r : y + r, x - r : x + r]
    shift, peak = cv2.phaseCorrelate(drawn[crop], image[crop], window)
    assert peak > 0.8  # the same picture, only shifted
    assert np.hypot(*shift) < 0.5, shift  # the rendered tip minus the projected one, px
    env.close()
