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

    The arm, camera and joints are those of ``PA10ShapeAlign-v0``; the tool carries a white
    plate with a dark 12 mm marker at its centre, the one feature (tracked with a 50x50 window
    in pixel mode). A linear interpolator moves the desired feature (the midway target)
    ``n_p`` px per frame along the reference (v_mid = n_p * fps, eq. 5.1); the tracking error of
    a frame is the distance from the feature to the current midway target.

    **Action space**: ``Box(-v_max, v_max, (3,), float32)``, joint 2, 4, 6 velocities in rad/s
    (v_max = 1, 2, 2 pi): a redundant 2x3 image Jacobian.

    **Observation space**: ``Dict`` of ``observation`` (3,) joint 2, 4, 6 angles in rad;
    ``achieved_goal`` (2,) the marker in px; ``desired_goal`` (2,) the current midway target in
    px (consecutive ones give the target's motion, eq. 3.56).

    **Reward**: dense ``-||s - s*||`` (px); sparse ``-(||s - s*|| > success_px)``.

    **Start state**: the tool upright at the reference's start point (within 3 px per axis,
    drawn from the env's random generator), at rest. Reset option ``start_q`` (joint 2, 4, 6
    angles in rad) starts the arm at rest there instead; it must be within the joint limits and
    keep the marker 25 px inside the image (ValueError otherwise).

    **Episode**: a 1 s lead-in at the start point, then one lap of the reference (to its end
    for the sine); then truncated. ``info["on_trajectory"]`` marks the frames of the lap (the
    frames Table 5.1's accuracy and precision are computed over). Terminated early only if the
    marker comes within 25 px of the border (``features_lost``), or on success when
    ``terminate_on_success`` (default False here).

    **References** (``uvs_gym.trajectories``, 320x240 defaults): square of side 90 px, circle of
    radius 45 px, one period of a sine 160 px long with a 30 px amplitude, centred in the image;
    or one's own: (N, 2) waypoints in px, a polyline closed when its first and last points
    coincide (``uvs_gym.trajectories.polyline``). Any reference must stay 25 px (half the
    tracking window) inside the image. ``error_m`` is the error in metres on the marker plane
    (about 1.9 mm per px at 1.88 m).

    Arguments: ``trajectory`` ("square" | "circle" | "sine", (N, 2) waypoints in px, or a
    ``ReferencePath``; default "circle"), ``n_p`` (px per frame, default 1.0: 30 px/s),
    ``reference_size`` (px, named references only: the square's side, the circle's radius or
    the sine's amplitude; default as above),
    ``image_size`` ((320, 240): the sensor's (W, H) in px) and ``K`` (3x3 intrinsics; default
    the thesis's K scaled to ``image_size``, ``diag(W / 320, H / 240, 1) K``: the same field of
    view), and the common ones: ``features``, ``noise_px``
    (0.2), ``latency_frames`` (1), ``reward_type``, ``success_px`` (1.0),
    ``terminate_on_success`` (False), ``render_mode``, ``calibration_error``, ``dropout_prob``.
    Reset option: ``start_q`` (above).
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
