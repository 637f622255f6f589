"""MicroPosition-v0: 50 px steps of the microgripper under the microscope (thesis 5.2.2)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.micro import MicroTask
from uvs_gym.envs.point import WINDOW_PX
from uvs_gym.envs.task import TaskContext
from uvs_gym.sim.scene import MICRO_IMAGE_SIZE

FloatArray = NDArray[np.float64]

START_MARGIN_PX = WINDOW_PX  # start and goal stay this far inside the image


class MicroPositionTask(MicroTask):
    """Step the tip by ``step_px`` in the image from a random start (thesis 5.2.2).

    The goal is a fixed point of the workspace: the point imaged ``step_px`` away from the
    start at the initial zoom. Its image ``desired_goal`` follows the optics, so a zoom change
    moves (and scales) it about the image centre just as it moves the tip.
    """

    kind = "position"

    def __init__(
        self,
        zoom: float,
        zoom_schedule: object,
        step_px: FloatArray,
        image_size: object = MICRO_IMAGE_SIZE,
    ) -> None:
        super().__init__(zoom, zoom_schedule, image_size)
        self.step_px = step_px
        self._goal = np.zeros(3)
        self._target: tuple[tuple[float, float], FloatArray] | None = None  # (optics, s*)

    def start_region(self) -> tuple[FloatArray, FloatArray]:
        """Pixels where the tip may start: it and the goal stay 50 px inside the image, also
        after the schedule's largest zoom-in (which scales offsets from the centre)."""
        centre = self.camera.principal
        ratio = max([1.0] + [z / self.zoom0 for _, z in self.zooms])
        reach = (centre - START_MARGIN_PX) / ratio  # |offset from the centre| allowed
        low = centre - reach + np.maximum(-self.step_px, 0.0)
        high = centre + reach - np.maximum(self.step_px, 0.0)
        if np.any(high < low):
            raise ValueError(
                f"step_px={self.step_px.tolist()} does not fit the view (at most "
                f"{(2 * reach).round(1).tolist()} px with this zoom schedule)"
            )
        return low, high

    reset_options = ("start_px", "goal_px")

    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        self.start(ctx, options)
        if options:
            start, goal = self._start_and_goal(options)
        else:
            start = ctx.rng.uniform(*self.start_region())
            goal = start + self.step_px
        self.place_tip(ctx, start)
        self._goal = self.pixel_to_plane(goal)
        self._target = None

    def _start_and_goal(self, options: dict[str, Any]) -> tuple[FloatArray, FloatArray]:
        """The ``start_px`` and ``goal_px`` options, the missing one ``step_px`` from the
        other; the start in view at the initial zoom, the goal at every zoom of the episode."""
        start, goal = options.get("start_px"), options.get("goal_px")
        if goal is None:
            start = self.pixel_option("start_px", start)
            return start, self.pixel_option(
                "goal_px (start_px + step_px)", start + self.step_px, True
            )
        goal = self.pixel_option("goal_px", goal, every_zoom=True)
        if start is None:
            return self.pixel_option("start_px (goal_px - step_px)", goal - self.step_px), goal
        return self.pixel_option("start_px", start), goal

    def desired(self, time_s: float) -> tuple[FloatArray, FloatArray]:
        optics = (self.camera.zoom, self.camera.angle)  # s* moves only when the optics change
        if self._target is None or self._target[0] != optics:
            self._target = (optics, self.camera.project(self._goal[None])[0])
        target = self._target[1]
        return target, target


class MicroPositionEnv(ServoEnv, EzPickle):
    """Micropositioning: step the microgripper 50 px in x and in y (70.8 px) in the image.

    The workstation of thesis 5.2: a Zyvex-style two-finger microgripper on PI M-111.1 x-y-z
    stages under a Nikon SMZ1500 microscope, 640x480 camera at 33 Hz, orthographic (weak
    perspective) with 6.18 um/px at 1X and 1.55 um/px at 4X (pixel size 6.18 um / zoom over
    0.75-11.25X). The feature is the tip of the gripper's left finger (window-tracked in pixel
    mode). The stage axes are turned against the image axes by an angle drawn per episode in
    +-20 deg, which the nominal ``calibration`` does not know.

    **Action space**: ``Box(-1.5e-3, 1.5e-3, (2,), float32)``: x and y stage velocities in m/s
    (z is held).

    **Observation space**: ``Dict`` of ``observation`` (2,) x, y encoder readings in m (50 nm
    steps); ``achieved_goal`` (2,) the tip in px; ``desired_goal`` (2,) the goal in px.

    **Reward**: dense ``-||s - s*||`` (px); sparse ``-(||s - s*|| > success_px)``.

    **Start and goal**: the tip starts at rest at a uniformly drawn pixel such that both it and
    the goal (start + ``step_px``) lie at least 50 px inside the image, also after the zoom
    schedule's largest zoom-in (zooming in scales offsets from the image centre, so the start
    region shrinks towards the centre); the goal is a fixed point of the workspace. Reset
    options ``start_px=(x, y)`` and ``goal_px=(x, y)`` set them (one given: the other is
    ``step_px`` away); the start must be 25 px inside the image at the initial zoom and the goal
    at every zoom of the schedule (ValueError otherwise).

    **Episode end**: success (true error within ``success_px``, 1 px) when
    ``terminate_on_success``; the tip coming within 25 px of the border (``features_lost``);
    truncated after 200 steps (6 s). ``info["error_m"]`` is the true error in metres on the
    object plane (px x pixel size; the thesis tables report um); ``info["zoom"]`` the zoom.

    Arguments: ``zoom`` (1.0; the thesis used 1 and 4), ``step_px`` ((50, 50); a number means
    the same step in x and y), ``zoom_schedule`` (``[(time_s, zoom), ...]``, increasing times,
    zoom changes during the episode),
    ``image_size`` ((640, 480): the sensor's (W, H) in px over the same 4 mm field at 1X; below
    640 px wide at 1X the 50 px window sees little of the tip and pixel-mode tracking is coarser:
    0.46 px rms at 320x240 against 0.19 px at 640x480), and the common ones: ``features``,
    ``noise_px`` (0.2),
    ``latency_frames`` (1), ``reward_type``, ``success_px`` (1.0), ``terminate_on_success``
    (True), ``render_mode``, ``calibration_error``, ``dropout_prob``. Reset options:
    ``start_px``, ``goal_px`` (above).
    """

    def __init__(
        self,
        zoom: float = 1.0,
        step_px: float | tuple[float, float] = (50.0, 50.0),
        zoom_schedule: list[tuple[float, float]] | None = None,
        image_size: tuple[int, int] = MICRO_IMAGE_SIZE,
        **kwargs: Any,
    ) -> None:
        extra = ("zoom", "step_px", "zoom_schedule", "image_size")
        check_kwargs(type(self).__name__, kwargs, extra=extra)
        EzPickle.__init__(
            self,
            zoom=zoom,
            step_px=step_px,
            zoom_schedule=zoom_schedule,
            image_size=image_size,
            **kwargs,
        )
        task = MicroPositionTask(zoom, zoom_schedule, _check_step(step_px), image_size)
        task.start_region()  # the step must fit the view (ValueError otherwise)
        model = task.scene.model
        super().__init__(model, task.stage, task, task.camera, task.scene.camera_fps, **kwargs)


def _check_step(step_px: object) -> FloatArray:
    """One or two finite steps in px (a number: the same in x and y); TypeError unless numbers,
    ValueError unless one or two finite ones."""
    message = f"step_px={step_px!r} must be a number or an (x, y) pair of numbers"
    try:
        raw = np.asarray(step_px)
        if raw.dtype.kind not in "iuf":
            raise TypeError(message)
        step = np.broadcast_to(raw.astype(float), (2,)).copy()
    except ValueError:  # ragged, or not one or two values
        raise ValueError(message) from None
    if not np.isfinite(step).all():
        raise ValueError(f"step_px={step_px!r} must be finite")
    return step
