"""PA10Trajectory-v0: the PA10's tool point follows a named or own reference (thesis 5.1.2)."""

from __future__ import annotations

from typing import Any, ClassVar

import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import ArrayLike, NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.bump import BumpsCamera, CameraBump, check_camera_bump
from uvs_gym.envs.checks import check_joints, check_options, check_pinhole_camera
from uvs_gym.envs.docs import documented
from uvs_gym.envs.point import WINDOW_PX, TrackedPoint
from uvs_gym.envs.schedule import (
    START_OFFSET_PX,
    TRAJECTORY_DEFAULTS,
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
    platform, kind, features = "pa10", "trajectory", "marker"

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


@documented(
    error_m="in m on the marker plane (about 1.9 mm per px)",
    info_keys=("on_trajectory",),
    defaults=TRAJECTORY_DEFAULTS,
)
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
    $own_reference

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
    $pa10_xz_actions

    ## Observation Space
    $goal_layout

    $pa10_xz_encoders

    ``achieved_goal``: ``Box((2,), float64)``, the measured marker (noisy in model mode,
    ``latency_frames`` old).
    $pa10_pixels

    | Num | Observation            | Unit |
    |-----|------------------------|------|
    | 0   | x of the marker centre | px   |
    | 1   | y of the marker centre | px   |

    ``desired_goal``: ``Box((2,), float64)``, the current midway target, same bounds;
    consecutive ones give the target's motion (eq. 3.56).

    $midway_target_table

    ## Rewards
    $rewards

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
    $success_ends

    ### Truncation
    $lap_truncation

    ## Arguments
    ``gym.make("uvs_gym/PA10Trajectory-v0", **kwargs)`` takes:

    $arguments

    - ``trajectory``: the references above. ``n_p`` = 1.0 is 30 px/s.
    $reference_size_note
    $pa10_camera_note
    $camera_bump_note
    - ``features="model"`` projects the marker's centre through the true camera and adds
      Gaussian noise of std ``noise_px`` (any finite value >= 0), clipped to the sensor (-0.5 to
      W - 0.5 px, likewise in y), so ``achieved_goal`` stays in the observation space.
      ``"pixels"`` tracks the marker on the rendered image with a 50x50 window tracker started
      on it at reset (thesis 5.1.2); ``noise_px`` has no effect there.
    $pa10_calibration_note
    $common_notes

    ## Info Keys
    $info_keys

    ## Version History
    * v0: initial release: model and pixel features, noise, latency, dropouts, calibration
      error, dense and sparse rewards, the named and own references (``trajectory``, ``n_p``,
      ``reference_size``), own cameras (``image_size``, ``K``), the reset option ``start_q``,
      and the sensor and scene views.
    """

    # the common arguments whose default differs here (read by uvs_gym.env_defaults)
    common_defaults: ClassVar[dict[str, Any]] = TRAJECTORY_DEFAULTS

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
        kwargs = {**self.common_defaults, **kwargs}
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
