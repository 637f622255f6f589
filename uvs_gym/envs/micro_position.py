"""MicroPosition-v0: 50 px steps of the microgripper under the microscope (thesis 5.2.2)."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.docs import documented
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

    def start_region(self, step_px: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """Pixels where the tip may start for a step of ``step_px`` (default: the env's): it
        and the goal stay 50 px inside the image, also after the schedule's largest zoom-in
        (which scales offsets from the centre)."""
        step = self.step_px if step_px is None else step_px
        centre = self.camera.principal
        ratio = max([1.0] + [z / self.zoom0 for _, z in self.zooms])
        reach = (centre - START_MARGIN_PX) / ratio  # |offset from the centre| allowed
        low = centre - reach + np.maximum(-step, 0.0)
        high = centre + reach - np.maximum(step, 0.0)
        if np.any(high < low):
            raise ValueError(
                f"step_px={step.tolist()} does not fit the view (at most "
                f"{(2 * reach).round(1).tolist()} px with this zoom schedule)"
            )
        return low, high

    reset_options = ("start_px", "goal_px", "step_px")

    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        self.start(ctx, options)
        step = self.step_px if "step_px" not in options else _check_step(options["step_px"])
        if "start_px" in options or "goal_px" in options:
            start, goal = self._start_and_goal(options, step)
        else:
            start = ctx.rng.uniform(*self.start_region(step))
            goal = start + step
        self.place_tip(ctx, start)
        self._goal = self.pixel_to_plane(goal)
        self._target = None

    def _start_and_goal(
        self, options: dict[str, Any], step: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        """The ``start_px`` and ``goal_px`` options, the missing one ``step`` from the other;
        the start in view at the initial zoom, the goal at every zoom of the episode."""
        start, goal = options.get("start_px"), options.get("goal_px")
        if goal is None:
            start = self.pixel_option("start_px", start)
            return start, self.pixel_option("goal_px (start_px + step_px)", start + step, True)
        goal = self.pixel_option("goal_px", goal, every_zoom=True)
        if start is None:
            return self.pixel_option("start_px (goal_px - step_px)", goal - step), goal
        return self.pixel_option("start_px", start), goal

    def desired(self, time_s: float) -> tuple[FloatArray, FloatArray]:
        optics = (self.camera.zoom, self.camera.angle)  # s* moves only when the optics change
        if self._target is None or self._target[0] != optics:
            self._target = (optics, self.camera.project(self._goal[None])[0])
        target = self._target[1]
        return target, target


@documented(
    error_m="x pixel size, m on the object plane",
    info_keys=("zoom",),
)
class MicroPositionEnv(ServoEnv, EzPickle):
    """Micropositioning: step the microgripper 50 px in x and in y (70.7 px) in the image.

    ## Description
    The microassembly workstation of thesis 5.2: a Zyvex-style two-finger microgripper on
    PI M-111.1 x-y-z stages (15 mm travel, 1.5 mm/s, 50 nm encoders) under a Nikon SMZ1500
    microscope. The camera is 640x480 at 33 Hz, orthographic (weak perspective), with 6.18 um/px
    at 1X and 1.55 um/px at 4X (pixel size 6.18 um / zoom over 0.75-11.25X). The feature is the
    tip of the gripper's left finger; the task (thesis 5.2.2) is to move it by ``step_px`` in
    the image to a fixed point of the workspace. The stage axes are turned against the image
    axes by an angle drawn per episode in +-20 deg, which the nominal ``calibration`` does not
    know. One step is one camera frame (``dt`` = 1/33 s).

    ``zoom_schedule`` changes the zoom during the episode, while ``calibration`` stays that of
    the initial zoom, as a calibrated system's would. The goal is a point of the workspace, so
    a zoom change moves (and scales) its image ``desired_goal`` about the image centre just as
    it moves the tip.

    ```python
    import gymnasium as gym
    import uvs_gym

    env = gym.make("uvs_gym/MicroPosition-v0", zoom=4.0, features="pixels")
    obs, info = env.reset(seed=0, options={"start_px": (300, 200)})
    ```

    ## Action Space
    $stage_actions

    ## Observation Space
    $goal_layout

    $stage_encoders

    ``achieved_goal``: ``Box((2,), float64)``, the measured tip (noisy in model mode,
    ``latency_frames`` old).
    $micro_pixels

    | Num | Observation       | Unit |
    |-----|-------------------|------|
    | 0   | x of the tip      | px   |
    | 1   | y of the tip      | px   |

    ``desired_goal``: ``Box((2,), float64)``, the goal's image, same bounds; it moves only when
    the zoom changes.

    | Num | Observation       | Unit |
    |-----|-------------------|------|
    | 0   | x of the goal     | px   |
    | 1   | y of the goal     | px   |

    ## Rewards
    $rewards

    ## Starting State
    Each reset draws the stage angle and sets the initial ``zoom``. The tip starts at rest at a
    uniformly drawn pixel such that both it and the goal (start + ``step_px``) lie at least
    50 px inside the image, also after the zoom schedule's largest zoom-in (zooming in scales
    offsets from the image centre, so the start region shrinks towards the centre). The goal is
    the point of the workspace imaged there at the initial zoom. The draws use the env's random
    generator (``reset(seed=...)``).

    ## Reset Options
    ``env.reset(options={...})`` takes:

    | Option     | Type        | Default   | Description                                      |
    |------------|-------------|-----------|--------------------------------------------------|
    | `start_px` | (x, y)      | random    | start the tip at rest at this pixel              |
    | `goal_px`  | (x, y)      | random    | put the goal at this pixel (at the initial zoom) |
    | `step_px`  | float, pair | the env's | this episode's step, px (as the argument)        |

    Given one of the pixels, the other is the step away. The start must be 25 px inside the
    image at the initial zoom and the goal at every zoom of the schedule, and the step must
    fit the view; otherwise, or for an unknown option, ValueError.

    ## Episode End
    ### Termination
    - The features are lost (``info["features_lost"]``): the tip comes within 25 px of the
      image border or, in pixel mode, the tracker loses it.
    $success_ends

    ### Truncation
    After 400 steps (about 12 s), by the registered time limit.

    ## Arguments
    ``gym.make("uvs_gym/MicroPosition-v0", **kwargs)`` takes:

    $arguments

    - ``zoom``: the thesis used 1 and 4.
    - ``step_px``: a number means the same step in x and y; the step must fit the view with the
      zoom schedule (ValueError otherwise).
    $zoom_schedule_note
    $micro_image_size_note
    $micro_features_note
    $micro_calibration_note
    $common_notes

    ## Info Keys
    $info_keys

    The thesis's tables report ``error_m`` in um.

    ## Version History
    * v0: initial release: model and pixel features, noise, latency, dropouts, calibration
      error, dense and sparse rewards, ``zoom``, ``zoom_schedule`` and ``step_px``, own sensor
      sizes (``image_size``), the reset options ``start_px`` and ``goal_px``, and the sensor
      and scene views.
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
        self.zoom, self.zoom_schedule = task.zoom0, tuple(task.zooms)  # read-only, as given
        self.step_px = task.step_px.copy()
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
