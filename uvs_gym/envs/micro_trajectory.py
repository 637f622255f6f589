"""MicroTrajectory-v0: the microgripper follows a named or own reference (thesis 5.2.3)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.checks import check_image_size
from uvs_gym.envs.micro import MicroTask
from uvs_gym.envs.schedule import (
    START_OFFSET_PX,
    FollowsSchedule,
    Trajectory,
    TrajectorySchedule,
    trajectory_schedule,
)
from uvs_gym.envs.task import TaskContext
from uvs_gym.sim.scene import MICRO_CAMERA_FPS, MICRO_IMAGE_SIZE

FloatArray = NDArray[np.float64]


class MicroTrajectoryTask(FollowsSchedule, MicroTask):
    """Midway targets along an image reference (pixels: the reference lives in the image,
    so a zoom change does not move it; the tip's image does)."""

    kind = "trajectory"

    def __init__(
        self,
        zoom: float,
        zoom_schedule: object,
        schedule: TrajectorySchedule,
        image_size: tuple[int, int] = MICRO_IMAGE_SIZE,
    ) -> None:
        super().__init__(zoom, zoom_schedule, image_size)
        self.schedule = schedule

    reset_options = ("start_px",)

    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        self.start(ctx, options)
        if "start_px" in options:
            start = self.pixel_option("start_px", options["start_px"])
        else:
            start = self.schedule.target(0.0) + ctx.rng.uniform(
                -START_OFFSET_PX, START_OFFSET_PX, 2
            )
        self.place_tip(ctx, start)

    def info(self, time_s: float) -> dict[str, Any]:
        return {**FollowsSchedule.info(self, time_s), **MicroTask.info(self, time_s)}


class MicroTrajectoryEnv(ServoEnv, EzPickle):
    """Trajectory following with the microgripper (thesis 5.2.3, Tables 5.5 and 5.6).

    The workstation, feature, spaces and stage angle of ``MicroPosition-v0``; the desired
    feature is the midway target of a linear interpolator moving ``n_p`` px per frame along
    a reference in the 640x480 image (v_mid = n_p x 33 Hz, eq. 5.1). The episode is a 1 s
    lead-in at the start point and one lap of the reference (to its end for the sine), then
    truncated; ``info["on_trajectory"]`` marks the lap's frames (those Tables 5.5-5.6 use).

    **Action space**: ``Box(-1.5e-3, 1.5e-3, (2,), float32)``: x and y stage velocities in m/s.

    **Observation space**: ``Dict`` of ``observation`` (2,) x, y encoder readings in m;
    ``achieved_goal`` (2,) the tip in px; ``desired_goal`` (2,) the current midway target in px.

    **Zoom changes** (``zoom_schedule``) scale the tip's image about the image centre while the
    reference stays in the image: keep the reference small enough to stay in view.

    **References** (``uvs_gym.trajectories`` at 640x480): square of side 180 px, circle of
    radius 90 px, one 320 px period of a sine of amplitude 60 px, centred in the image (at 1X
    a 90 px radius is 556 um; at 4X 139 um); or one's own (N, 2) waypoints in px, a polyline
    closed when its first and last points coincide. Any reference must stay 25 px inside the
    image.

    **Start state**: the tip at rest within 3 px per axis of the reference's start (drawn from
    the env's random generator); reset option ``start_px=(x, y)`` starts it at that pixel
    instead, which must be 25 px inside the image at the initial zoom (ValueError otherwise).

    Arguments: ``zoom`` (1.0), ``trajectory`` ("square" | "circle" | "sine", (N, 2) waypoints
    in px, or a ``ReferencePath``; default "circle"), ``n_p`` (px per frame, default 1.0:
    33 px/s), ``reference_size`` (px, named references only), ``zoom_schedule``
    (``[(time_s, zoom), ...]``),
    ``image_size`` ((640, 480): the sensor's (W, H) in px over the same 4 mm field at 1X; below
    640 px wide at 1X the 50 px window sees little of the tip and pixel-mode tracking is coarser:
    0.46 px rms at 320x240 against 0.19 px at 640x480), and the common ones: ``features``,
    ``noise_px`` (0.2), ``latency_frames`` (1), ``reward_type``, ``success_px`` (1.0),
    ``terminate_on_success`` (False), ``render_mode``, ``calibration_error``,
    ``dropout_prob``. Reset option: ``start_px`` (above).
    """

    def __init__(
        self,
        zoom: float = 1.0,
        trajectory: Trajectory = "circle",
        n_p: float = 1.0,
        reference_size: float | None = None,
        zoom_schedule: list[tuple[float, float]] | None = None,
        image_size: tuple[int, int] = MICRO_IMAGE_SIZE,
        **kwargs: Any,
    ) -> None:
        extra = ("zoom", "trajectory", "n_p", "reference_size", "zoom_schedule", "image_size")
        check_kwargs(type(self).__name__, kwargs, extra=extra)
        kwargs.setdefault("terminate_on_success", False)
        EzPickle.__init__(
            self,
            zoom=zoom,
            trajectory=trajectory,
            n_p=n_p,
            reference_size=reference_size,
            zoom_schedule=zoom_schedule,
            image_size=image_size,
            **kwargs,
        )
        size = check_image_size(image_size)
        schedule = trajectory_schedule(trajectory, n_p, reference_size, *size, MICRO_CAMERA_FPS)
        task = MicroTrajectoryTask(zoom, zoom_schedule, schedule, size)
        self.trajectory, self.n_p = trajectory, float(n_p)
        model = task.scene.model
        super().__init__(model, task.stage, task, task.camera, task.scene.camera_fps, **kwargs)
