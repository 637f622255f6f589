"""The views: sensor (with or without the overlay) and scene cameras, sizes, the human mode's
error without a display, the argument checks, and scripts/record.py's videos."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import cv2
import gymnasium as gym
import mujoco
import numpy as np
import pytest

import uvs_gym
from tests.conftest import load_script
from uvs_gym.envs.view import SCENE_VIEW_SIZE
from uvs_gym.sim.camera import MARKER_RGBA
from uvs_gym.sim.scene import HIDDEN_GROUP, SCENE_CAMERA, VIEW_GROUP
from uvs_gym.vision import draw_features

ROOT = Path(__file__).resolve().parents[1]
SHAPE = "uvs_gym/PA10ShapeAlign-v0"
MICRO = "uvs_gym/MicroPosition-v0"


@pytest.mark.parametrize("env_id", [SHAPE, MICRO])
def test_the_overlay_changes_pixels_and_the_raw_view_is_the_camera_image(env_id: str) -> None:
    marked = gym.make(env_id, render_mode="rgb_array")
    raw = gym.make(env_id, render_mode="rgb_array", render_overlay=False)
    for env in (marked, raw):
        env.reset(seed=2)
        env.step(env.action_space.high * 0.2)
    camera = raw.unwrapped.camera_image().copy()
    plain = raw.render()
    assert np.array_equal(plain, camera)
    drawn = marked.render()
    assert drawn.shape == camera.shape and (drawn != camera).any(axis=2).sum() > 20
    assert np.array_equal(marked.unwrapped.camera_image(), camera)  # drawn on a copy
    for env in (marked, raw):
        env.close()


@pytest.mark.parametrize("env_id", [SHAPE, "uvs_gym/PA10Trajectory-v0"])
def test_views_never_change_the_pixel_features(env_id: str) -> None:
    """Rendering every view after every step, with or without the overlay, leaves the
    features measured on the images exactly as without rendering."""
    runs = []
    for kwargs in ({}, {"render_mode": "rgb_array"}, {"render_overlay": False}):
        env = gym.make(env_id, features="pixels", **kwargs)
        obs, _ = env.reset(seed=1)
        features = [obs["achieved_goal"]]
        for _ in range(3):
            if env.render_mode:
                env.render()
                env.unwrapped.view("scene")
            features.append(env.unwrapped.measure()[0])  # the same state, measured again
            obs, *_ = env.step(env.action_space.high * 0.1)
            features.append(obs["achieved_goal"])
        runs.append(np.array(features))
        env.close()
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


def _scene_camera(model: mujoco.MjModel, data: mujoco.MjData, segmentation: bool) -> np.ndarray:
    """The scene camera rendered here at 320x240, with the view-only geoms: RGB, or the geom
    ids it shows (MuJoCo's segmentation render)."""
    renderer = mujoco.Renderer(model, 240, 320)
    if segmentation:
        renderer.enable_segmentation_rendering()
    option = mujoco.MjvOption()
    option.geomgroup[VIEW_GROUP] = 1
    renderer.update_scene(data, SCENE_CAMERA, scene_option=option)
    image = renderer.render()
    renderer.close()
    if not segmentation:
        return image
    return np.unique(image[..., 0][image[..., 1] == mujoco.mjtObj.mjOBJ_GEOM])


@pytest.mark.parametrize(
    ("env_id", "bodies"),
    [
        (SHAPE, {"link1", "link2", "link4", "plate"}),
        ("uvs_gym/PA10Trajectory-v0", {"link2", "link4", "plate"}),
        (MICRO, {"gripper"}),
    ],
)
def test_the_scene_view_shows_the_robot_the_camera_and_the_target(
    env_id: str, bodies: set[str]
) -> None:
    env = gym.make(env_id, render_mode="rgb_array", render_camera="scene", render_size=(320, 240))
    env.reset(seed=0)
    u = env.unwrapped
    seen = {int(g) for g in _scene_camera(u.model, u.data, segmentation=True)}
    shown_bodies = {u.model.body(int(u.model.geom_bodyid[g])).name for g in seen}
    assert bodies <= shown_bodies, shown_bodies
    view_geoms = {g for g in range(u.model.ngeom) if u.model.geom_group[g] == VIEW_GROUP}
    assert view_geoms & seen  # the camera housing or the microscope
    image = env.render()
    assert image.shape == (240, 320, 3)
    red = np.all(np.abs(image.astype(int) - MARKER_RGBA[:3] * 255) < 60, axis=2)
    plain = u.view("scene", overlay=False)
    raw = _scene_camera(u.model, u.data, segmentation=False)
    if u.model.nlight == 0:  # the PA10 cells: the view is the scene camera's image
        assert np.array_equal(plain, raw)
    else:  # the workstation: the view's own lights, and the microscope's field drawn
        assert np.abs(plain.astype(int) - raw).mean() > 5
    plain_red = np.all(np.abs(plain.astype(int) - MARKER_RGBA[:3] * 255) < 60, axis=2)
    assert red.sum() > plain_red.sum() + 10  # the goal's markers
    env.close()


@pytest.mark.parametrize("env_id", [SHAPE, MICRO])
def test_a_view_before_the_first_reset_shows_the_models_initial_pose(env_id: str) -> None:
    """Before any reset the sensor's view is the model's initial state (its kinematics
    computed), without an overlay: nothing is measured yet."""
    from uvs_gym.sim.camera import CameraRenderer

    env = gym.make(env_id)
    u = env.unwrapped
    initial = mujoco.MjData(u.model)
    mujoco.mj_forward(u.model, initial)
    c = u.camera
    expected = CameraRenderer(
        u.model, c.name, c.width, c.height, psf_px=c.psf_px, skybox=False
    ).rgb(initial)
    np.testing.assert_array_equal(u.view(), expected)
    env.close()


def test_the_scene_view_never_draws_the_hidden_geoms() -> None:
    """The geoms the scene hides (``HIDDEN_GROUP``: the plate's full outline, which gives it
    its inertia) are simulated, not drawn: painting them magenta leaves the scene view as it
    was."""
    env = gym.make(SHAPE)
    env.reset(seed=0)
    u = env.unwrapped
    hidden = [g for g in range(u.model.ngeom) if u.model.geom_group[g] == HIDDEN_GROUP]
    assert hidden
    before = u.view("scene", overlay=False)
    u.model.geom_rgba[hidden] = [1.0, 0.0, 1.0, 1.0]
    np.testing.assert_array_equal(u.view("scene", overlay=False), before)
    env.close()


@pytest.mark.parametrize(("size", "camera"), [((800, 600), "scene"), ((64, 48), "scene")])
def test_render_size_sets_the_scene_view(size: tuple[int, int], camera: str) -> None:
    env = gym.make(MICRO, render_mode="rgb_array", render_camera=camera, render_size=size)
    env.reset(seed=0)
    assert env.render().shape == (size[1], size[0], 3) and env.unwrapped.render_size == size
    depth = gym.make(MICRO, render_mode="depth_array", render_camera="scene", render_size=size)
    depth.reset(seed=0)
    assert depth.render().shape == (size[1], size[0])
    sensor = gym.make(MICRO, render_mode="rgb_array", render_size=size)
    sensor.reset(seed=0)
    assert sensor.render().shape == (480, 640, 3)  # the sensor keeps its own size
    for e in (env, depth, sensor):
        e.close()


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"render_camera": "top"}, "render_camera"),
        ({"render_camera": 1}, "render_camera"),
        ({"render_overlay": "yes"}, "render_overlay"),
        ({"render_size": (0, 100)}, "render_size"),
        ({"render_size": (640.0, 480)}, "render_size"),
        ({"render_size": "640x480"}, "render_size"),
        ({"render_size": (640, 480, 3)}, "render_size"),
        ({"render_size": (True, 480)}, "render_size"),
    ],
)
def test_bad_view_arguments_raise_naming_them(kwargs: dict[str, object], name: str) -> None:
    with pytest.raises((TypeError, ValueError), match=f"^{name}="):
        gym.make(SHAPE, **kwargs)


def test_view_arguments_are_common_and_numpy_sizes_pass() -> None:
    from uvs_gym.envs.base import COMMON_KWARGS

    assert {"render_camera", "render_overlay", "render_size"} <= set(COMMON_KWARGS)
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id, render_camera="scene", render_size=np.array([96, 72]))
        assert "human" in env.metadata["render_modes"]
        env.close()


def test_human_mode_without_a_display_raises_a_clear_error(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is the Linux one")
    with pytest.raises(RuntimeError, match=r"render_mode='human'.*display"):
        gym.make(SHAPE, render_mode="human")


def _record(tmp_path: Path, out: str, *extra: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "record.py"), "--out", str(tmp_path / out), *extra],
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )


def test_record_writes_an_h264_mp4_a_browser_plays(tmp_path: Path) -> None:
    """30 steps of an agent: 31 frames (the reset's and one per step), the views side by side
    over the error strip, in H.264 with 4:2:0 colour at an even size (an odd height, 119 + 90
    px, is padded by a row), read back through ffmpeg."""
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    args = ["--env", "uvs_gym/PA10Trajectory-v0", "--agent", "rls-gauss-newton"]
    done = _record(tmp_path, "run.mp4", *args, "--max-steps", "30", "--height", "119")
    assert done.returncode == 0, done.stderr
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "run.mp4"))
    meta = next(reader)
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p"), meta
    assert meta["size"] == (159 + 159, 119 + 90 + 1)  # 4:3 sensor and scene views + strip
    frames = [np.frombuffer(f, np.uint8).reshape(210, 318, 3) for f in reader]
    assert len(frames) == 31
    assert np.abs(frames[-1].astype(int) - frames[0]).max() > 50  # the views move
    head = (tmp_path / "run.mp4").read_bytes()[:4096]
    moov, mdat = head.find(b"moov"), head.find(b"mdat")
    assert moov >= 0 and (mdat < 0 or moov < mdat)  # the index first: plays while loading


def test_even_pads_odd_frames_by_their_last_row_and_column() -> None:
    even = load_script("record").even
    frame = np.arange(3 * 5 * 3, dtype=np.uint8).reshape(3, 5, 3)
    padded = even(frame)
    assert padded.shape == (4, 6, 3)
    np.testing.assert_array_equal(padded[:3, :5], frame)
    np.testing.assert_array_equal(padded[3, :5], frame[2])
    np.testing.assert_array_equal(padded[:3, 5], frame[:, 4])
    square = np.zeros((4, 6, 3), np.uint8)
    assert even(square) is square


def test_record_writes_gifs_and_refuses_bad_arguments(tmp_path: Path) -> None:
    from PIL import Image

    args = ["--env", MICRO, "--agent", "rls-gauss-newton", "--height", "96"]
    done = _record(tmp_path, "run.gif", *args, "--max-steps", "12", "--stride", "4")
    assert done.returncode == 0, done.stderr
    with Image.open(tmp_path / "run.gif") as gif:
        assert gif.n_frames == 4  # frames 0, 4, 8, 12
        assert gif.size == (128 + 128, 96 + 90)
    bad = _record(tmp_path, "run.avi", *args)
    assert bad.returncode == 2 and "--out" in bad.stderr
    bad = _record(tmp_path, "x.mp4", "--env", MICRO, "--agent", "nope")
    assert bad.returncode == 2 and "nope" in bad.stderr


def test_the_sensor_skips_the_sky_the_scene_view_draws() -> None:
    """The wall fills the sensor's view, so its renderer does not draw the sky (the software
    rasteriser would fill every pixel with it); the scene view, which sees it, does."""
    import mujoco

    env = gym.make("uvs_gym/PA10ShapeAlign-v0", render_camera="scene", render_mode="rgb_array")
    env.reset(seed=0)
    u = env.unwrapped
    u.camera_image()
    env.render()
    sky = mujoco.mjtRndFlag.mjRND_SKYBOX
    assert u._renderer._renderer.scene.flags[sky] == 0
    assert u._scene_renderer._renderer.scene.flags[sky] == 1
    env.close()


@pytest.mark.parametrize(("env_id", "psf_px"), [(MICRO, 0.8), (SHAPE, 0.0)])
def test_the_sensor_image_is_blurred_by_the_cameras_psf(env_id: str, psf_px: float) -> None:
    """The sensor's image is the scene through the camera's optics: the microscope's
    drawn without multisampling and blurred by its point-spread function (a Gaussian of
    ``psf_px``), the PA10 camera's not blurred."""
    from uvs_gym.sim.camera import CameraRenderer

    env = gym.make(env_id)
    env.reset(seed=0)
    u = env.unwrapped
    assert u.camera.psf_px == psf_px
    sharp = CameraRenderer(
        u.model, u.camera.name, u.camera.width, u.camera.height, skybox=False
    ).rgb(u.data)
    image = u.camera_image()
    if psf_px:
        assert not np.array_equal(image, sharp)
        np.testing.assert_array_equal(image, cv2.GaussianBlur(sharp, (0, 0), psf_px))
    else:
        np.testing.assert_array_equal(image, sharp)
    env.close()


def test_depth_comes_from_the_render_camera() -> None:
    """``depth_array`` renders the depth of ``render_camera``: the sensor's, at its own size,
    or the scene view's."""
    sensor = gym.make(MICRO, render_mode="depth_array")
    scene = gym.make(MICRO, render_mode="depth_array", render_camera="scene")
    for env in (sensor, scene):
        env.reset(seed=0)
    near = sensor.render()
    assert near.shape == (480, 640) and near.dtype == np.float32
    u = sensor.unwrapped
    np.testing.assert_array_equal(near, u._renderer.depth(u.data))
    far = scene.render()
    assert far.shape == (SCENE_VIEW_SIZE[1], SCENE_VIEW_SIZE[0])
    v = scene.unwrapped
    np.testing.assert_array_equal(far, v._scene_renderer.depth(v.data))
    for env in (sensor, scene):
        env.close()


class _Window:
    """A stand-in for the OpenCV window: keeps the frames it is shown."""

    def __init__(self, title: str) -> None:
        self.title, self.frames, self.closed = title, [], False

    def show(self, frame: np.ndarray) -> None:
        self.frames.append(frame.copy())

    def close(self) -> None:
        self.closed = True


@pytest.mark.parametrize(
    ("camera", "overlay"), [("sensor", True), ("sensor", False), ("scene", True)]
)
def test_human_mode_shows_every_frame_and_render_shows_one_more(
    monkeypatch: pytest.MonkeyPatch, camera: str, overlay: bool
) -> None:
    """The window shows the view of ``render_camera`` with or without ``render_overlay``, at
    the reset, at every step and at each ``render()``."""
    monkeypatch.setattr("uvs_gym.envs.base.Window", _Window)
    env = gym.make(SHAPE, render_mode="human", render_camera=camera, render_overlay=overlay)
    env.reset(seed=1)
    u = env.unwrapped
    window = u._window
    np.testing.assert_array_equal(window.frames[-1], u.view(camera, overlay))
    env.step(env.action_space.high * 0.2)
    assert window.title == "PA10ShapeAlignEnv" and len(window.frames) == 2  # reset, step
    np.testing.assert_array_equal(window.frames[-1], u.view(camera, overlay))
    assert env.render() is None and len(window.frames) == 3
    np.testing.assert_array_equal(window.frames[-1], u.view(camera, overlay))
    assert not np.array_equal(window.frames[-1], u.view(camera, not overlay))
    env.close()
    assert window.closed


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_the_sensor_renders_once_per_frame(monkeypatch: pytest.MonkeyPatch, features: str) -> None:
    """One sensor image per state: the image a pixel-mode step measures is the one
    ``render()`` and ``camera_image()`` then give, not rendered again (rendering is the
    step's main cost); the next step renders anew."""
    env = gym.make(MICRO, features=features, render_mode="rgb_array", render_overlay=False)
    env.reset(seed=0)
    u = env.unwrapped
    renders = []
    rgb = u._renderer.rgb
    monkeypatch.setattr(u._renderer, "rgb", lambda data: renders.append(1) or rgb(data))
    for k in (1, 2):
        env.step(np.zeros(2))
        image = env.render()
        np.testing.assert_array_equal(image, u.camera_image())
        np.testing.assert_array_equal(u.true_features(), u.task.true_features(u.data))
        assert len(renders) == k
    env.close()


def test_view_defaults_to_the_sensor_with_its_overlay_of_the_measured_goal() -> None:
    """``view()`` is the sensor's image with the overlay: the features last measured, the
    desired features as measured when taught (not the true ones) and the segments."""
    env = gym.make(SHAPE, noise_px=10.0, latency_frames=0)
    obs, _ = env.reset(seed=4)
    obs, *_ = env.step(env.action_space.high * 0.2)
    u = env.unwrapped
    assert not np.allclose(obs["desired_goal"], u.task.desired(0.0)[1], atol=1.0)  # noisy s*
    drawn = draw_features(
        u.camera_image(), obs["achieved_goal"], obs["desired_goal"], u.task.segments(u.data)
    )
    np.testing.assert_array_equal(u.view(), drawn)
    np.testing.assert_array_equal(u.view("sensor", True), drawn)
    np.testing.assert_array_equal(u.view(overlay=False), u.camera_image())
    for kwargs, name in (({"camera": "top"}, "camera"), ({"overlay": "yes"}, "overlay")):
        with pytest.raises((TypeError, ValueError), match=f"^{name}="):
            u.view(**kwargs)
    env.close()


def _in_scene_view(model: mujoco.MjModel, data: mujoco.MjData, points: np.ndarray) -> np.ndarray:
    """Pixels (N, 2) of world points in the 480 x 360 scene view (MuJoCo's pinhole: the
    camera looks along its -z axis, y up)."""
    cam = model.camera(SCENE_CAMERA)
    axes = data.cam_xmat[cam.id].reshape(3, 3)
    local = (points - data.cam_xpos[cam.id]) @ axes  # the camera frame
    width, height = SCENE_VIEW_SIZE
    f = 0.5 * height / np.tan(np.deg2rad(cam.fovy[0]) / 2.0)
    return np.column_stack(
        [width / 2 + f * local[:, 0] / -local[:, 2], height / 2 - f * local[:, 1] / -local[:, 2]]
    )


def _corners(model: mujoco.MjModel, data: mujoco.MjData, geoms: np.ndarray) -> np.ndarray:
    """The world corners of the bounding boxes of ``geoms``."""
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
    out = []
    for g in geoms:
        centre, half = model.geom_aabb[g, :3], model.geom_aabb[g, 3:]
        local = centre + signs * half
        out.append(data.geom_xpos[g] + local @ data.geom_xmat[g].reshape(3, 3).T)
    return np.concatenate(out)


@pytest.mark.parametrize("zoom", [0.75, 4.0])
def test_the_micro_scene_view_frames_objective_field_gripper_and_stage(zoom: float) -> None:
    """The scene view holds the whole set-up: every geom only it draws (the objective, the
    stage and its arm), the gripper and the microscope's whole field at the widest zoom; the
    field is drawn as a blue patch whose size follows the zoom."""
    env = gym.make(MICRO, render_mode="rgb_array", render_camera="scene", zoom=zoom)
    env.reset(seed=0)
    u = env.unwrapped
    view = env.render().astype(int)
    model, data = u.model, u.data
    seen = np.flatnonzero(model.geom_group == VIEW_GROUP)
    gripper = np.flatnonzero(model.geom_bodyid == model.body("gripper").id)
    assert len(seen) >= 6 and len(gripper) > 0
    w, h = u.camera.width, u.camera.height
    field = u.camera.backproject(
        np.array([[-0.5, -0.5], [w - 0.5, -0.5], [w - 0.5, h - 0.5], [-0.5, h - 0.5]]),
        np.zeros(3),
    )
    points = np.concatenate([_corners(model, data, seen), _corners(model, data, gripper), field])
    pixels = _in_scene_view(model, data, points)
    width, height = SCENE_VIEW_SIZE
    assert pixels.min() >= 0 and (pixels.max(axis=0) <= [width - 1, height - 1]).all(), pixels
    blue = np.mean(view[:, :, 2] - view[:, :, 0] > 60)  # the field's tint: 11 % and 0.3 %
    assert (0.06 < blue < 0.3) if zoom < 1 else (0.001 < blue < 0.01), blue
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_views_own_lights_leave_the_sensor_image_as_it_is(env_id: str) -> None:
    """The scene view's lights are inactive in the model: the sensor's image is the same
    with them as without, and would change if they were on."""
    env = gym.make(env_id, features="pixels", render_mode="rgb_array", render_camera="scene")
    env.reset(seed=0)
    u = env.unwrapped
    image = u.camera_image().copy()
    env.render()  # the scene view lights its own scene, not the model's
    u._update_kinematics()  # the image is rendered again
    np.testing.assert_array_equal(u.camera_image(), image)
    if u.model.nlight:
        assert not u.model.light_active.any()
        u.model.light_active[:] = 1
        u._update_kinematics()
        assert np.abs(u.camera_image().astype(int) - image).max() > 10
    env.close()
