"""MicroTrajectory-v0: the microgripper follows a named or own reference (thesis 5.2.3)."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import NDArray

from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.checks import check_image_size
from uvs_gym.envs.docs import documented
from uvs_gym.envs.micro import MicroTask
from uvs_gym.envs.schedule import (
    START_OFFSET_PX,
    TRAJECTORY_DEFAULTS,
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


@documented(
    error_m="x pixel size, m on the object plane",
    info_keys=("on_trajectory", "zoom"),
    defaults=TRAJECTORY_DEFAULTS,
)
class MicroTrajectoryEnv(ServoEnv, EzPickle):
    """Trajectory following with the microgripper (thesis 5.2.3, Tables 5.5 and 5.6).

    ## Description
    The workstation, feature and stage angle of ``MicroPosition-v0``: a Zyvex-style
    two-finger microgripper on PI M-111.1 x-y-z stages under a Nikon SMZ1500 microscope, a
    640x480 camera at 33 Hz, orthographic (weak perspective) with 6.18 um/px at 1X; the feature
    is the tip of the gripper's left finger, and the stage axes are turned against the image
    axes by an angle drawn per episode in +-20 deg, which the nominal ``calibration`` does not
    know. The desired feature is the midway target of a linear interpolator moving ``n_p`` px
    per frame along a reference in the image (v_mid = n_p x 33 Hz, eq. 5.1); Tables 5.5-5.6
    are computed over the frames of one lap (``info["on_trajectory"]``). One step is one camera
    frame (``dt`` = 1/33 s).

    References (``trajectory``; ``uvs_gym.trajectories``), centred in the image, with sizes that
    scale with it (at 640x480):

    - ``"square"``: side 180 px, from its top-left corner counter-clockwise as displayed;
    - ``"circle"`` (default): radius 90 px (556 um at 1X, 139 um at 4X), from its rightmost
      point counter-clockwise as displayed;
    - ``"sine"``: one period 320 px long with a 60 px amplitude, an open path from its left end,
      rising first;
    $own_reference

    Any reference must stay 25 px inside the image (ValueError otherwise). The reference lives
    in the image, so zoom changes (``zoom_schedule``) do not move it, while they scale the tip's
    image about the image centre: keep the reference small enough to stay in view.
    ``calibration`` stays that of the initial zoom.

    ```python
    import gymnasium as gym
    import uvs_gym

    env = gym.make("uvs_gym/MicroTrajectory-v0", trajectory="square", zoom=4.0)
    obs, info = env.reset(seed=0)
    ```

    ## Action Space
    $stage_actions

    ## Observation Space
    $goal_layout

    $stage_encoders

    ``achieved_goal``: ``Box((2,), float64)``, the measured tip (noisy in model mode,
    ``latency_frames`` old).
    $micro_pixels

    | Num | Observation  | Unit |
    |-----|--------------|------|
    | 0   | x of the tip | px   |
    | 1   | y of the tip | px   |

    ``desired_goal``: ``Box((2,), float64)``, the current midway target, same bounds.

    $midway_target_table

    ## Rewards
    $rewards

    ## Starting State
    Each reset draws the stage angle and sets the initial ``zoom``. The tip starts at rest
    within 3 px per axis of the reference's start point (uniform, from the env's random
    generator: ``reset(seed=...)``). The midway target waits 1 s (33 frames) at the start
    point, then moves along the reference.

    ## Reset Options
    ``env.reset(options={...})`` takes:

    | Option     | Type   | Default      | Description                                   |
    |------------|--------|--------------|-----------------------------------------------|
    | `start_px` | (x, y) | at the start | start the tip at rest at this pixel           |

    ``start_px`` must be 25 px inside the image at the initial zoom; otherwise, or for an
    unknown option, ValueError.

    ## Episode End
    ### Termination
    - The features are lost (``info["features_lost"]``): the tip comes within 25 px of the
      image border or, in pixel mode, the tracker loses it.
    $success_ends

    ### Truncation
    $lap_truncation

    ## Arguments
    ``gym.make("uvs_gym/MicroTrajectory-v0", **kwargs)`` takes:

    $arguments

    - ``zoom``: in the microscope's 0.75-11.25X; the thesis used 1 and 4.
    - ``trajectory``: the references above. ``n_p`` = 1.0 is 33 px/s.
    $reference_size_note
    $zoom_schedule_note
    $micro_image_size_note
    $micro_features_note
    $micro_calibration_note
    $common_notes

    ## Info Keys
    $info_keys

    ## Version History
    * v0: initial release: model and pixel features, noise, latency, dropouts, calibration
      error, dense and sparse rewards, the named and own references (``trajectory``, ``n_p``,
      ``reference_size``), ``zoom`` and ``zoom_schedule``, own sensor sizes (``image_size``),
      the reset option ``start_px``, and the sensor and scene views.
    """

    # the common arguments whose default differs here (read by uvs_gym.env_defaults)
    common_defaults: ClassVar[dict[str, Any]] = TRAJECTORY_DEFAULTS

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
        kwargs = {**self.common_defaults, **kwargs}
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
        self.zoom, self.zoom_schedule = task.zoom0, tuple(task.zooms)  # read-only, as given
        model = task.scene.model
        super().__init__(model, task.stage, task, task.camera, task.scene.camera_fps, **kwargs)
