"""PA10Trajectory-v0: the PA10's tool point follows a named or own reference (thesis 5.1.2)."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import ArrayLike, NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.bump import BumpsCamera, CameraBump, check_camera_bump
from uvs_gym.envs.checks import check_joints, check_options, check_pinhole_camera
from uvs_gym.envs.point import WINDOW_PX, TrackedPoint
from uvs_gym.envs.schedule import (
    START_OFFSET_PX,
    FollowsSchedule,
    Trajectory,
    TrajectorySchedule,
    trajectory_schedule,
)
from uvs_gym.envs.task import Task, TaskContext
from uvs_gym.sim.camera import PinholeCamera
from uvs_gym.sim.pa10 import PA10, XZ_JOINTS, XZ_START_Q
from uvs_gym.sim.scene import (
    DARK,
    PA10_IMAGE_SIZE,
    WHITE,
    PA10Scene,
    Plate,
    build_pa10_scene,
)
from uvs_gym.sim.shapes import disc_shape, square_shape

FloatArray = NDArray[np.float64]

MARKER = Plate(disc_shape(0.012, name="marker"), DARK, lift=0.003)  # 12 mm: ~6.4 px radius
BACKING = Plate(square_shape(0.13, 0.01, name="backing"), WHITE)  # fills the 50x50 window


class PointTrajectoryTask(BumpsCamera, FollowsSchedule, Task):
    """One tracked point (a marker at the tool centre) and midway targets along a reference.

    Model features project the marker's centre through the true camera; pixel features come
    from a 50x50 window tracker started on the marker at reset (thesis 5.1.2). The marker stays
    fronto-parallel (joints 2, 4, 6 turn it about its own normal), so its image is a disc
    centred on the projected centre.
    """

    n_features = 2
    platform, kind = "pa10", "trajectory"

    def __init__(
        self,
        scene: PA10Scene,
        robot: PA10,
        schedule: TrajectorySchedule,
        bump: CameraBump | None = None,
    ) -> None:
        self.scene = scene
        self.robot = robot
        self.schedule = schedule
        self.point = TrackedPoint(scene.camera, scene.plate_body, [0.0, 0.0, MARKER.front])
        self.init_bump(scene.camera, bump)

    def set_camera(self, ctx: TaskContext, camera: PinholeCamera) -> None:
        super().set_camera(ctx, camera)
        self.point.camera = camera

    def rescale_tracking(self, ctx: TaskContext, ratio: float) -> None:
        """After the camera bump: find the marker again near its last image (twice the usual
        search range; ``WindowTracker.rescale``)."""
        self.point.rescale_tracking(ctx.image(), self.point.tracker.center, ratio)

    def true_features(self, data: mujoco.MjData) -> FloatArray | None:
        return self.point.true(data)

    def image_features(self, image: NDArray[np.uint8]) -> FloatArray | None:
        return self.point.measure(image)

    def feature_jacobian(self, data: mujoco.MjData) -> FloatArray:
        return self.point.jacobian(data, self.robot)

    def metres_per_pixel(self, data: mujoco.MjData) -> float:
        depth = self.camera.R[2] @ self.point.world(data) + self.camera.t[2]
        return float(depth / self.camera.K[0, 0])

    def calibration(self) -> Calibration:
        return self.scene.calibration(self.robot)

    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        check_options(options, ("start_q",))
        self.unbump(ctx)
        if "start_q" in options:
            self._start_at(ctx, options["start_q"])
            return
        start_q = XZ_START_Q[list(XZ_JOINTS)]
        self.robot.reset(ctx.data, start_q)
        ctx.kinematics()
        offset = ctx.rng.uniform(-START_OFFSET_PX, START_OFFSET_PX, 2)
        goal = self._point_at_pixel(ctx.data, self.schedule.target(0.0) + offset)
        body = self.scene.plate_body
        pose = self.robot.planar_pose(start_q, body)
        pose[:2] += goal[[0, 2]] - self.point.world(ctx.data)[[0, 2]]
        self.robot.reset(ctx.data, self.robot.planar_ik(pose, body, start_q))

    def _start_at(self, ctx: TaskContext, value: object) -> None:
        """Start at rest at the actuated joint angles ``value`` (the ``start_q`` option)."""
        q = check_joints("start_q", value, self.robot.limits, self.robot.axis_names)
        self.robot.reset(ctx.data, q)
        ctx.kinematics()
        if self.true_features(ctx.data) is None:
            raise ValueError(
                f"start_q={q.tolist()} puts the marker out of view (it must be at least "
                f"{WINDOW_PX // 2} px inside the image)"
            )

    def start_tracking(self, ctx: TaskContext) -> None:
        self.point.start_tracking(ctx.image(), ctx.data)

    def _point_at_pixel(self, data: mujoco.MjData, pixel: FloatArray) -> FloatArray:
        """The world point at the marker's depth that projects onto ``pixel``."""
        return self.point.on_plane(data, pixel)[0]

    def goal_points(self, data: mujoco.MjData, desired: FloatArray) -> FloatArray:
        return self.point.on_plane(data, desired)


class PA10TrajectoryEnv(ServoEnv, EzPickle):
    """The PA10's tool point follows a reference in the image (thesis 5.1.2, Table 5.1).

    ## Description
    The arm, camera and joints are those of ``PA10ShapeAlign-v0`` (a Mitsubishi PA10-7C with
    joints 2, 4 and 6 actuated, seen by a fixed 320x240 camera at 30 Hz); the tool carries a
    white plate with a dark 12 mm marker at its centre, the one feature (the marker stays
    fronto-parallel: its image is a disc centred on its projected centre); with one point and
    three joints the image Jacobian is a redundant 2x3. A linear interpolator moves the
    desired feature (the midway target) ``n_p`` px per frame along the reference
    (v_mid = n_p * fps, eq. 5.1); the tracking error of a frame is the distance from the feature
    to the current midway target, and Table 5.1's accuracy and precision are computed over the
    frames of one lap (``info["on_trajectory"]``). One step is one camera frame
    (``dt`` = 1/30 s); 1 px is about 1.9 mm on the marker plane, 1.88 m from the camera.

    References (``trajectory``; ``uvs_gym.trajectories``), centred in the image, with sizes that
    scale with it (at 320x240):

    - ``"square"``: side 90 px (0.375 H), from its top-left corner counter-clockwise as
      displayed;
    - ``"circle"`` (default): radius 45 px (0.1875 H), from its rightmost point
      counter-clockwise as displayed;
    - ``"sine"``: one period 160 px long (0.5 W) with a 30 px amplitude (0.125 H), an open path
      from its left end, rising first;
    - one's own: (N, 2) waypoints in px (finite, at least 2 points), a polyline closed when its
      first and last points coincide (``uvs_gym.trajectories.polyline``), or a
      ``uvs_gym.trajectories.ReferencePath``.

    Any reference must stay 25 px (half the tracking window) inside the image (ValueError
    otherwise).

    ```python
    import gymnasium as gym
    import uvs_gym

    box = [(100, 80), (100, 160), (220, 160), (220, 80), (100, 80)]  # closed: first = last
    env = gym.make("uvs_gym/PA10Trajectory-v0", trajectory=box, n_p=2.0)
    obs, info = env.reset(seed=0)
    ```

    ## Action Space
    ``Box(-v_max, v_max, (3,), float32)``: velocity commands of the actuated joints, bounded by
    the PA10-7C's speed limits. Each joint is a velocity servo (a first-order lag, saturation at
    the joint's speed and torque limits). An action out of bounds is clipped and flagged
    (``info["action_clipped"]``); a non-finite one, or one of the wrong shape, raises
    ValueError.

    | Num | Action                                  | Min   | Max  | Joint | Unit  |
    |-----|-----------------------------------------|-------|------|-------|-------|
    | 0   | angular velocity of joint 2 (shoulder)  | -1    | 1    | S2    | rad/s |
    | 1   | angular velocity of joint 4 (elbow)     | -2    | 2    | E1    | rad/s |
    | 2   | angular velocity of joint 6 (wrist)     | -2 pi | 2 pi | W1    | rad/s |

    ## Observation Space
    A ``Dict`` in the goal-conditioned layout: ``observation``, ``achieved_goal`` and
    ``desired_goal`` (``compute_reward`` takes the last two).

    ``observation``: ``Box((3,), float64)``, the joint encoders, bounded by the joint limits
    (+-94, +-137 and +-165 deg) plus 5%, as MuJoCo's joint limits are soft.

    | Num | Observation      | Min   | Max  | Joint | Unit |
    |-----|------------------|-------|------|-------|------|
    | 0   | angle of joint 2 | -1.72 | 1.72 | S2    | rad  |
    | 1   | angle of joint 4 | -2.51 | 2.51 | E1    | rad  |
    | 2   | angle of joint 6 | -3.02 | 3.02 | W1    | rad  |

    ``achieved_goal``: ``Box((2,), float64)``, the measured marker (noisy in model mode,
    ``latency_frames`` old), bounded by -0.5 to 1.5 times the image size (-160 to 480 in x and
    -120 to 360 in y at 320x240). Pixels are OpenCV's: x right, y down, centres at integers.

    | Num | Observation            | Unit |
    |-----|------------------------|------|
    | 0   | x of the marker centre | px   |
    | 1   | y of the marker centre | px   |

    ``desired_goal``: ``Box((2,), float64)``, the current midway target, same bounds;
    consecutive ones give the target's motion (eq. 3.56).

    | Num | Observation                    | Unit |
    |-----|--------------------------------|------|
    | 0   | x of the current midway target | px   |
    | 1   | y of the current midway target | px   |

    ## Rewards
    With e = norm(achieved_goal - desired_goal) in px, the observed tracking error
    (``info["error_px"]``):

    - ``reward_type="dense"`` (default): -e;
    - ``reward_type="sparse"``: -1 until e is below ``success_px``, 0 once it is.

    ``env.unwrapped.compute_reward(achieved_goal, desired_goal, info)`` gives the same, also on
    batches (for hindsight relabelling).

    ## Starting State
    The arm starts at rest with the tool upright and the marker within 3 px per axis of the
    reference's start point (uniform, from the env's random generator: ``reset(seed=...)``).
    The midway target waits 1 s (30 frames) at the start point, then moves along the reference.

    ## Reset Options
    ``env.reset(options={...})`` takes:

    | Option    | Type     | Default      | Description                                      |
    |-----------|----------|--------------|--------------------------------------------------|
    | `start_q` | (3,) rad | at the start | start at rest at these joint 2, 4, 6 angles      |

    ``start_q`` must be within the joint limits and keep the marker 25 px inside the image;
    otherwise, or for an unknown option, ValueError.

    ## Episode End
    ### Termination
    - The features are lost (``info["features_lost"]``): the marker comes within 25 px of the
      image border or, in pixel mode, the tracker loses it.
    - Success, if ``terminate_on_success`` (default False here): ``info["is_success"]``.

    ### Truncation
    After the 1 s lead-in and one lap of the reference, ceil(length / ``n_p``) frames (to its
    end for an open one such as the sine); there is no registered step limit.

    ## Arguments
    ``gym.make("uvs_gym/PA10Trajectory-v0", **kwargs)`` takes:

    | Parameter              | Type          | Default      | Description                          |
    |------------------------|---------------|--------------|--------------------------------------|
    | `trajectory`           | str or array  | `"circle"`   | name, (N, 2) px or ReferencePath     |
    | `n_p`                  | float         | `1.0`        | target advance per frame, px (> 0)   |
    | `reference_size`       | float or None | `None`       | size of a named reference, px        |
    | `image_size`           | (int, int)    | `(320, 240)` | sensor (W, H) in px, each 64-4096    |
    | `K`                    | 3x3 or None   | `None`       | intrinsics; None: the thesis's K     |
    | `camera_bump`          | 3 numbers     | `None`       | mid-episode camera move (notes)      |
    | `features`             | str           | `"model"`    | "model" or "pixels" (notes)          |
    | `noise_px`             | float         | `0.2`        | std of model features' noise, px     |
    | `latency_frames`       | int           | `1`          | frames the features arrive late      |
    | `reward_type`          | str           | `"dense"`    | "dense" or "sparse" (Rewards)        |
    | `success_px`           | float         | `1.0`        | success bound on the true error, px  |
    | `terminate_on_success` | bool          | `False`      | end the episode on success           |
    | `render_mode`          | str or None   | `None`       | "human", "rgb_array", "depth_array"  |
    | `render_camera`        | str           | `"sensor"`   | view: "sensor" or "scene" (notes)    |
    | `render_overlay`       | bool          | `True`       | draw s, s* and the goal on the view  |
    | `render_size`          | (int, int)    | `(480, 360)` | (W, H) of the scene view, px         |
    | `calibration_error`    | float         | `0.0`        | relative error of `calibration`      |
    | `dropout_prob`         | float         | `0.0`        | chance a frame's measurement drops   |

    - ``trajectory``: the references above. ``n_p`` = 1.0 is 30 px/s.
    - ``reference_size`` sizes the named references only (the square's side, the circle's
      radius or the sine's amplitude; None: the defaults above); with waypoints it raises
      ValueError (scale the waypoints instead).
    - ``image_size`` and ``K`` set the sensor; the default K is the thesis's scaled to the size,
      ``diag(W / 320, H / 240, 1) K``: the same field of view. K must have zero skew and its
      principal point in the image. Features, spaces, calibration, the named references and
      rendering all follow.
    - ``camera_bump=(time_s, rotation_deg, translation_m)``: at ``time_s`` (> 0) the camera
      turns about its optical axis by ``rotation_deg`` (within +-90, from its x axis towards its
      y axis) and shifts along its x axis by ``translation_m`` (within +-0.2 m); model features
      and rendering follow it, ``calibration`` keeps the old pose (nobody recalibrates). Each
      reset puts the camera back.
    - ``features="model"`` projects the marker's centre through the true camera and adds
      Gaussian noise of std ``noise_px`` (any finite value >= 0), clipped to the sensor (-0.5 to
      W - 0.5 px, likewise in y), so ``achieved_goal`` stays in the observation space.
      ``"pixels"`` tracks the marker on the rendered image with a 50x50 window tracker started
      on it at reset (thesis 5.1.2); ``noise_px`` has no effect there.
    - ``latency_frames`` (an integer >= 0): ``achieved_goal`` is the measurement of that many
      frames ago.
    - ``dropout_prob`` in [0, 1): the chance that a frame's measurement is dropped; the last
      valid features are held and ``info["features_valid"]`` is False, but the features are not
      lost and the episode goes on.
    - ``calibration_error`` (>= 0): at each reset, ``env.unwrapped.calibration`` (the coarse
      calibration handed to model-based agents) has fx, fy, the depth, |t| and the robot
      Jacobian's translational rows each scaled by 1 +/- the error (random signs).
    - Views are options of ``render`` only (the features never see them).
      ``render_camera="sensor"`` is the camera the features come from, at ``image_size``; with
      ``render_overlay`` the measured marker is drawn as a green dot and the target as a red
      cross. ``"scene"`` is a third-person view of the arm, the camera and the plate and, with
      ``render_overlay``, the target as a red sphere on the marker's plane, at ``render_size``.
      ``render_mode="human"`` shows the view in a window at every reset and step (RuntimeError
      at construction where no window can open); ``"depth_array"`` gives the chosen camera's
      depth in m (no overlay).
    - An argument of the wrong type raises TypeError, one out of range ValueError, both naming
      it; numpy scalars count as the Python numbers they hold. An unknown argument raises
      ValueError listing the valid ones.

    ## Info Keys
    ``reset`` and ``step`` return:

    | Key              | Type  | Meaning                                                          |
    |------------------|-------|------------------------------------------------------------------|
    | `is_success`     | bool  | the true error `true_error_px` is below `success_px`             |
    | `error_px`       | float | the observed error, norm(achieved_goal - desired_goal), px       |
    | `true_error_px`  | float | the noise-free error of the current state, px (inf once lost)    |
    | `error_m`        | float | `true_error_px` in m on the marker plane (about 1.9 mm per px)   |
    | `features_valid` | bool  | the observed frame was measured: neither dropped nor lost         |
    | `features_lost`  | bool  | the features left the view or could not be measured (terminates) |
    | `time_s`         | float | simulated time, s                                                |
    | `action_clipped` | bool  | the action was outside the action space and was clipped          |
    | `on_trajectory`  | bool  | the target moves along the reference: a frame of the lap         |

    ## Version History
    * v0: initial release: model and pixel features, noise, latency, dropouts, calibration
      error, dense and sparse rewards, the named and own references (``trajectory``, ``n_p``,
      ``reference_size``), own cameras (``image_size``, ``K``), the reset option ``start_q``,
      and the sensor and scene views.
    """

    def __init__(
        self,
        trajectory: Trajectory = "circle",
        n_p: float = 1.0,
        reference_size: float | None = None,
        image_size: tuple[int, int] = PA10_IMAGE_SIZE,
        K: ArrayLike | None = None,
        camera_bump: tuple[float, float, float] | None = None,
        **kwargs: Any,
    ) -> None:
        extra = ("trajectory", "n_p", "reference_size", "image_size", "K", "camera_bump")
        check_kwargs(type(self).__name__, kwargs, extra=extra)
        kwargs.setdefault("terminate_on_success", False)
        EzPickle.__init__(
            self,
            trajectory=trajectory,
            n_p=n_p,
            reference_size=reference_size,
            image_size=image_size,
            K=K,
            camera_bump=camera_bump,
            **kwargs,
        )
        camera = check_pinhole_camera(image_size, K)
        scene = build_pa10_scene((BACKING, MARKER), XZ_JOINTS, XZ_START_Q, camera)
        robot = PA10(scene.model, XZ_JOINTS, XZ_START_Q)
        cam, fps = scene.camera, scene.camera_fps
        schedule = trajectory_schedule(trajectory, n_p, reference_size, cam.width, cam.height, fps)
        self.trajectory = trajectory
        self.n_p = float(n_p)
        task = PointTrajectoryTask(scene, robot, schedule, check_camera_bump(camera_bump))
        super().__init__(scene.model, robot, task, scene.camera, scene.camera_fps, **kwargs)
