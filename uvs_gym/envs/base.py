"""The shared visual-servoing env: a robot and a task composed, like panda-gym's RobotTaskEnv.

The base does what every task shares: argument checks, stepping the physics one camera period,
measuring features (model projection plus noise, or rendering plus vision), latency, reward,
success, termination and ``info``. A task says what its features, goal and reset are.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from numpy.typing import NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.envs.checks import check_choice, check_number
from uvs_gym.envs.docs import documented
from uvs_gym.envs.task import Reading, Task, TaskContext
from uvs_gym.envs.view import RENDER_CAMERAS, SCENE_VIEW_SIZE, Window, check_render_size
from uvs_gym.profile import ServoingProfile
from uvs_gym.sim.camera import CameraRenderer
from uvs_gym.sim.scene import SCENE_CAMERA, VIEW_GROUP
from uvs_gym.trajectories import ReferencePath
from uvs_gym.vision import draw_features

FloatArray = NDArray[np.float64]

FEATURE_MODES = ("model", "pixels")
LIMIT_SLACK = 0.05  # fraction beyond the axis limits that the observation space allows
REWARD_TYPES = ("dense", "sparse")
RENDER_MODES = ("human", "rgb_array", "depth_array")


class Robot(Protocol):
    """What the base env needs of a robot (the PA10 arm, the micro stage)."""

    max_speed: FloatArray  # per actuated axis, the action bounds
    limits: FloatArray  # |position| bound per actuated axis (observation space)
    axis_names: tuple[str, ...]  # the actuated axes, in action order
    axis_unit: str  # "rad" | "m"

    @property
    def n_actuated(self) -> int: ...

    def encoders(self, data: mujoco.MjData) -> FloatArray: ...

    def command(self, data: mujoco.MjData, qdot: Sequence[float]) -> None: ...


class SensorCamera(Protocol):
    """What the base env needs of the sensor camera (pinhole or microscope)."""

    @property
    def name(self) -> str: ...

    @property
    def width(self) -> int: ...

    @property
    def height(self) -> int: ...

    @property
    def psf_px(self) -> float: ...


COMMON_KWARGS = (
    "features",
    "noise_px",
    "latency_frames",
    "reward_type",
    "success_px",
    "terminate_on_success",
    "render_mode",
    "render_camera",
    "render_overlay",
    "render_size",
    "calibration_error",
    "dropout_prob",
)


def check_kwargs(env_name: str, kwargs: dict[str, Any], extra: tuple[str, ...] = ()) -> None:
    """Raise ValueError naming any keyword argument the env does not take."""
    unknown = sorted(set(kwargs) - set(COMMON_KWARGS) - set(extra))
    if unknown:
        raise ValueError(
            f"{env_name} got unknown argument(s) {unknown}; valid: {sorted(COMMON_KWARGS + extra)}"
        )


def steps_per_frame(camera_fps: float, timestep: float) -> int:
    """Physics steps per camera frame, ``(1 / camera_fps) / timestep``; ValueError unless that
    is a whole number (dm_control's ``compute_n_steps``): the camera period must be exact."""
    check_number("camera_fps", camera_fps, 0.0, strict=True)
    steps = (1.0 / camera_fps) / timestep
    if round(steps) < 1 or abs(steps - round(steps)) > 1e-6 * steps:
        raise ValueError(
            f"the camera period 1/{camera_fps:g} s is not a whole number of physics steps of "
            f"{timestep:g} s ({steps:.6g}); choose a timestep that divides it"
        )
    return round(steps)


def _distance(a: FloatArray, b: FloatArray) -> float:
    """||a - b||, to the bit the distance ``compute_reward`` computes with numpy.

    Below 8 values numpy's sum is a left-to-right loop, which Python floats repeat for less
    than the cost of one ufunc call (this is the step's hot path); longer vectors use numpy.
    """
    if len(a) >= 8:
        d = a - b
        return math.sqrt(float((d * d).sum()))
    total = 0.0
    for x, y in zip(a.tolist(), b.tolist(), strict=True):
        total += (x - y) * (x - y)
    return math.sqrt(total)


def json_form(value: Any) -> Any:
    """``value`` in the JSON types (numbers, str, bool, None, lists, str-keyed dicts) where it
    holds NumPy arrays or scalars, tuples or a ``ReferencePath``; anything else as it is."""
    if isinstance(value, ReferencePath):
        return value.to_dict()
    if isinstance(value, np.ndarray | np.generic):
        return value.tolist()
    if isinstance(value, list | tuple):
        return [json_form(v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): json_form(v) for k, v in value.items()}
    return value


@documented()
class ServoEnv(gym.Env[dict[str, Any], NDArray[np.floating[Any]]]):
    """Base of every uvs_gym env; subclasses build the model, robot and task and call this.

    Every ID takes these keyword arguments (each ID's docstring adds its own, and says where
    it sets another default):

    $arguments

    - ``features="model"`` projects the task's feature points through the true camera and
      adds Gaussian noise of std ``noise_px`` (any finite value >= 0), clipped to the sensor
      (-0.5 to width - 0.5 px, likewise in y), as a camera reports only what falls on it, so
      ``achieved_goal`` stays in ``observation_space`` under any noise; ``"pixels"`` renders
      the sensor image and runs the task's vision on it.
    $common_notes

    $info_keys

    Each ID adds its task's keys to these (``on_trajectory``, ``zoom``).
    """

    # render_fps is the camera rate, set per instance from the scene (``__init__``)
    metadata: dict[str, Any] = {"render_modes": list(RENDER_MODES)}  # noqa: RUF012
    _spec: EnvSpec | None = None

    @property
    def spec(self) -> EnvSpec | None:
        """The ``EnvSpec`` that ``gym.make`` gave, its ``kwargs`` in JSON forms (arrays and
        tuples as lists, a ``ReferencePath`` as its ``to_dict()``), each of which the env takes
        as the same argument: ``env.spec.to_json()`` works, and ``gym.make`` of
        ``EnvSpec.from_json`` of it makes the same env."""
        return self._spec

    @spec.setter
    def spec(self, spec: EnvSpec | None) -> None:
        # gym.make stores the arguments as given (an ndarray, a path), which json.dumps refuses
        if spec is not None:
            spec = copy.copy(spec)
            spec.kwargs = {str(k): json_form(v) for k, v in spec.kwargs.items()}
        self._spec = spec

    def __getstate__(self) -> dict[str, Any]:
        # The IDs' EzPickle state (their constructor's arguments: a copy is a fresh env) and
        # the spec, which gym.make sets after the constructor and EzPickle would drop
        state: dict[str, Any] = super().__getstate__()  # type: ignore[assignment]
        return {**state, "_spec": self._spec}

    def __setstate__(self, state: dict[str, Any]) -> None:
        state = dict(state)
        spec = state.pop("_spec", None)
        rebuild = getattr(super(), "__setstate__", None)  # EzPickle's: a new env's __dict__
        if rebuild is None:
            self.__dict__.update(state)
        else:
            rebuild(state)
        self._spec = spec

    def __init__(
        self,
        model: mujoco.MjModel,
        robot: Robot,
        task: Task,
        camera: SensorCamera,
        camera_fps: float,
        *,
        features: str = "model",
        noise_px: float = 0.2,
        latency_frames: int = 1,
        reward_type: str = "dense",
        success_px: float = 1.0,
        terminate_on_success: bool = True,
        render_mode: str | None = None,
        render_camera: str = "sensor",
        render_overlay: bool = True,
        render_size: tuple[int, int] = SCENE_VIEW_SIZE,
        calibration_error: float = 0.0,
        dropout_prob: float = 0.0,
    ) -> None:
        features = check_choice("features", features, FEATURE_MODES)
        reward_type = check_choice("reward_type", reward_type, REWARD_TYPES)
        render_mode = check_choice("render_mode", render_mode, (None, *RENDER_MODES))
        terminate_on_success = check_choice(
            "terminate_on_success", terminate_on_success, (True, False)
        )
        render_camera = check_choice("render_camera", render_camera, RENDER_CAMERAS)
        render_overlay = check_choice("render_overlay", render_overlay, (True, False))
        view_size = check_render_size(render_size)
        check_number("noise_px", noise_px, 0.0)
        check_number("latency_frames", latency_frames, 0, integer=True)
        check_number("success_px", success_px, 0.0, strict=True)
        check_number("calibration_error", calibration_error, 0.0)
        check_number("dropout_prob", dropout_prob, 0.0)
        if dropout_prob >= 1.0:
            raise ValueError(f"dropout_prob={dropout_prob!r} must be in [0, 1)")
        self.model = model
        self.data = mujoco.MjData(model)
        self.robot = robot
        self.task = task
        self.camera = camera
        self.frame_skip = steps_per_frame(camera_fps, model.opt.timestep)
        self.features = features
        self.noise_px = float(noise_px)
        self.latency_frames = int(latency_frames)
        self.reward_type = reward_type
        self.success_px = float(success_px)
        self.terminate_on_success = terminate_on_success
        self.render_mode = render_mode
        self.render_camera = render_camera
        self.render_overlay = bool(render_overlay)
        self.render_size = view_size
        self.calibration_error = float(calibration_error)
        self.dropout_prob = float(dropout_prob)
        self.metadata = {**self.metadata, "render_fps": float(camera_fps)}
        self._renderer = CameraRenderer(
            model, camera.name, camera.width, camera.height, psf_px=camera.psf_px, skybox=False
        )
        offscreen = model.vis.global_  # the framebuffer must hold the scene view
        offscreen.offwidth = max(offscreen.offwidth, view_size[0])
        offscreen.offheight = max(offscreen.offheight, view_size[1])
        self._scene_renderer = CameraRenderer(
            model, SCENE_CAMERA, *view_size, groups=(0, 1, 2, VIEW_GROUP), view=True
        )
        self._window = Window(type(self).__name__) if render_mode == "human" else None
        self._frame: NDArray[np.uint8] | None = None  # the image of the current state, if any
        self._kinematics_current = False  # xpos, xmat... match qpos (one pass per frame)
        self._ctx = self._context()
        self._nominal = task.calibration()
        self._calibration = self._nominal
        self._history: deque[tuple[FloatArray, bool]] = deque(maxlen=self.latency_frames + 1)
        self._last_valid = np.zeros(task.n_features)
        self._closed = False

        n, m = robot.n_actuated, task.n_features
        reach = robot.limits * (1.0 + LIMIT_SLACK)
        img = np.tile([camera.width, camera.height], m // 2).astype(float)
        self._sensor_low, self._sensor_high = np.full(m, -0.5), img - 0.5  # pixel-centre units
        feature_box = spaces.Box(-0.5 * img, 1.5 * img, dtype=np.float64)
        self.observation_space = spaces.Dict(
            {
                # joint limits are soft in MuJoCo: readings may pass them by a little
                "observation": spaces.Box(-reach, reach, dtype=np.float64),
                "achieved_goal": feature_box,
                "desired_goal": feature_box,
            }
        )
        speed = robot.max_speed.astype(np.float32)
        self.action_space = spaces.Box(-speed, speed, dtype=np.float32)
        self._low, self._high = self.action_space.low.tolist(), self.action_space.high.tolist()
        self._action_shape = (n,)

    # -- properties of the contract ---------------------------------------------------------
    @property
    def dt(self) -> float:
        """Camera period: frame_skip x model.opt.timestep."""
        return self.frame_skip * self.model.opt.timestep

    @property
    def servoing_profile(self) -> ServoingProfile:
        """The set-up facts agents are configured from (``uvs_gym.ServoingProfile``)."""
        return ServoingProfile(
            platform=self.task.platform,
            task=self.task.kind,
            axes=self.robot.axis_names,
            axis_unit=self.robot.axis_unit,
            camera_period_s=self.dt,
            latency_frames=self.latency_frames,
            zoom=self.task.zoom,
            features=self.task.features,
        )

    @property
    def calibration(self) -> Calibration:
        """The calibration handed to model-based agents (perturbed by ``calibration_error``)."""
        return self._calibration

    def _context(self) -> TaskContext:
        """What the task sees of this env (made again at each reset: an unpickled env is a
        copy of another object's attributes, whose methods are bound to that object)."""
        return TaskContext(
            self.model,
            self.data,
            lambda: self.np_random,
            self._update_kinematics,
            self.camera_image,
            self._read,
        )

    # -- measurement ------------------------------------------------------------------------
    def _moved(self) -> None:
        """The state changed (a physics step, a reset): kinematics and image are stale."""
        self._kinematics_current = False
        self._frame = None

    def _update_kinematics(self) -> None:
        """Recompute the kinematics now (a task moved the robot)."""
        mujoco.mj_kinematics(self.model, self.data)
        self._kinematics_current = True
        self._frame = None

    def _kinematics(self) -> None:
        """Make the kinematics current, once per state."""
        if not self._kinematics_current:
            self._update_kinematics()

    def camera_image(self) -> NDArray[np.uint8]:
        """The sensor camera's image of the current state (rendered once, kept for
        ``render``)."""
        self._kinematics()
        if self._frame is None:
            self._frame = self._renderer.rgb(self.data)
        return self._frame

    def measure(self) -> Reading:
        """(measured, true) features of the current state; measured is what the camera gives
        (model projection plus noise, clipped to the sensor; or the vision pipeline on the
        rendered image)."""
        self._kinematics()
        true = self.task.true_features(self.data)
        if self.features == "pixels":
            return self.task.image_features(self.camera_image()), true
        if true is None:
            return None, None
        if not self.noise_px:
            return true.copy(), true
        measured = true + self.np_random.normal(0.0, self.noise_px, true.shape)
        np.maximum(measured, self._sensor_low, out=measured)  # a camera reports features on
        np.minimum(measured, self._sensor_high, out=measured)  # its sensor, whatever the noise
        return measured, true

    def _read(self, frames: int) -> Reading:
        """The mean of ``frames`` measurements where they differ (noisy model features), one
        measurement otherwise (rendering and noise-free projection are deterministic)."""
        n = frames if self.features == "model" and self.noise_px > 0 else 1
        measured: list[FloatArray] = []
        true = None
        for _ in range(n):
            one, true = self.measure()
            if one is None or true is None:
                return None, true
            measured.append(one)
        return np.mean(measured, axis=0), true

    def _observe(self, measured: FloatArray | None) -> tuple[FloatArray, bool]:
        """Push a measurement through the latency line; return the delayed features and
        whether they were valid (an invalid frame holds the last valid value)."""
        valid = measured is not None
        if measured is not None:
            self._last_valid = measured
        self._history.append((self._last_valid, valid))
        return self._history[0]

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        super().reset(seed=seed)
        self._closed = False
        mujoco.mj_resetData(self.model, self.data)
        self._moved()
        self._ctx = self._context()
        self.task.reset(self._ctx, dict(options or {}))
        mujoco.mj_forward(self.model, self.data)
        self._kinematics_current, self._frame = True, None
        if self.features == "pixels":
            self.task.start_tracking(self._ctx)
        self._calibration = self._nominal.perturbed(self.calibration_error, self.np_random)
        measured, true = self.measure()
        if measured is None or true is None:
            raise RuntimeError("the start pose does not show the features; check the task")
        self._history.clear()
        self._last_valid = measured
        for _ in range(self.latency_frames + 1):
            self._history.append((measured, True))
        obs, info = self._result(measured, true, True, False, False)
        self._show()
        return obs, info

    def step(
        self, action: NDArray[np.floating[Any]]
    ) -> tuple[dict[str, FloatArray], float, bool, bool, dict[str, Any]]:
        if self._closed or not self._history:
            raise RuntimeError("step() called before reset() (or after close()): call reset()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._action_shape:
            raise ValueError(f"action must have shape {self._action_shape}, got {a.shape}")
        values = a.tolist()  # a few Python floats: cheaper than ufuncs on the hot path
        if not all(map(math.isfinite, values)):
            raise ValueError(f"action must be finite, got {a}")
        bounds = zip(values, self._low, self._high, strict=True)
        clipped = [min(max(v, lo), hi) for v, lo, hi in bounds]
        self.robot.command(self.data, clipped)
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        self._moved()
        ratio = self.task.on_frame(self._ctx)
        if ratio is not None and self.features == "pixels":
            self.task.rescale_tracking(self._ctx, ratio)
        measured, true = self.measure()
        lost = true is None or measured is None  # out of view, or the vision pipeline failed
        if not lost and self.dropout_prob and self.np_random.random() < self.dropout_prob:
            measured = None  # a dropped frame: invalid, not lost
        features, valid = self._observe(measured)
        obs, info = self._result(features, true, valid, lost, clipped != values)
        reward = float(self._reward(info["error_px"]))
        terminated = lost or (self.terminate_on_success and info["is_success"])
        truncated = not terminated and self.task.truncated(info["time_s"])
        self._show()
        return obs, reward, bool(terminated), truncated, info

    def _result(
        self, features: FloatArray, true: FloatArray | None, valid: bool, lost: bool, clipped: bool
    ) -> tuple[dict[str, FloatArray], dict[str, Any]]:
        time_s = float(self.data.time)
        desired, true_desired = self.task.desired(time_s)
        error_px = _distance(features, desired)
        true_error = np.inf if true is None else _distance(true, true_desired)
        obs = {
            "observation": self.robot.encoders(self.data),
            "achieved_goal": features.copy(),
            "desired_goal": desired.copy(),
        }
        info = {
            "is_success": bool(true_error < self.success_px),  # below; the sparse reward agrees
            "error_px": error_px,
            "true_error_px": true_error,
            "error_m": true_error * self.task.metres_per_pixel(self.data),
            "features_valid": valid and not lost,
            "features_lost": lost,
            "time_s": time_s,
            "action_clipped": clipped,
            **self.task.info(time_s),
        }
        return obs, info

    def compute_reward(
        self, achieved_goal: FloatArray, desired_goal: FloatArray, info: Any
    ) -> FloatArray | float:
        """Dense: -||s - s*|| in px; sparse: -(||s - s*|| >= success_px), 0 exactly where a
        true error would count as ``is_success`` (below ``success_px``). Works on batches."""
        diff = np.asarray(achieved_goal, dtype=np.float64) - np.asarray(desired_goal)
        distance = np.sqrt((diff * diff).sum(axis=-1))
        return self._reward(distance)

    def _reward(self, distance: Any) -> Any:
        """Reward of a feature distance (scalar or array) in px."""
        if self.reward_type == "sparse":
            return -np.asarray(distance >= self.success_px, dtype=np.float64)
        return -distance

    def render(self) -> NDArray[Any] | None:
        """The view of ``render_camera`` (class docstring): RGB (H, W, 3) uint8 in
        "rgb_array" mode, depth (H, W) float32 in m in "depth_array" mode; None in "human"
        mode (the window shows it) and without a render mode."""
        if self.render_mode == "rgb_array":
            return self.view(self.render_camera, self.render_overlay)
        if self.render_mode == "depth_array":
            self._kinematics()
            renderer = self._renderer if self.render_camera == "sensor" else self._scene_renderer
            return renderer.depth(self.data).copy()
        if self.render_mode == "human":
            self._show()
        return None

    def view(self, camera: str = "sensor", overlay: bool = True) -> NDArray[np.uint8]:
        """An RGB view of the current state from ``camera`` ("sensor" | "scene"), with or
        without its ``overlay``, whatever ``render_mode`` is: a new array each call."""
        check_choice("camera", camera, RENDER_CAMERAS)
        check_choice("overlay", overlay, (True, False))
        marked = overlay and bool(self._history)  # nothing to mark before the first reset
        desired = self.task.desired(float(self.data.time))[0] if marked else None
        if camera == "sensor":
            image = self.camera_image()
            if desired is None:
                return image.copy()
            segments = self.task.segments(self.data)
            return draw_features(image, self._last_valid, desired, segments)
        self._kinematics()
        goal = None if desired is None else self.task.goal_points(self.data, desired)
        return self._scene_renderer.rgb(self.data, goal)

    def _show(self) -> None:
        """Show the view in the window of ``render_mode="human"``."""
        if self._window is not None:
            self._window.show(self.view(self.render_camera, self.render_overlay))

    def true_features(self) -> FloatArray | None:
        """The noise-free features of the current state, projected through the true camera
        (an oracle, like ``info["true_error_px"]``); None when they are out of view."""
        self._kinematics()
        true = self.task.true_features(self.data)
        return None if true is None else true.copy()

    def true_jacobian(self) -> FloatArray:
        """The true composite Jacobian ds/dq at the current state (an oracle, eq. 3.4)."""
        self._kinematics()
        mujoco.mj_comPos(self.model, self.data)
        return self.task.feature_jacobian(self.data)

    def close(self) -> None:
        """Release the renderers. Closing twice is harmless; ``reset`` makes the env usable
        again (renderers are re-created when needed)."""
        self._renderer.close()
        self._scene_renderer.close()
        if self._window is not None:
            self._window.close()
        self._closed = True
