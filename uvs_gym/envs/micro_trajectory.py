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
    - one's own: (N, 2) waypoints in px (finite, at least 2 points), a polyline closed when its
      first and last points coincide (``uvs_gym.trajectories.polyline``), or a
      ``uvs_gym.trajectories.ReferencePath``.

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
    ``Box(-1.5e-3, 1.5e-3, (2,), float32)``: velocity commands of the x and y stages (z is
    held). Each axis is a velocity servo (a lag, saturation at its speed and force limits). An
    action out of bounds is clipped and flagged (``info["action_clipped"]``); a non-finite one,
    or one of the wrong shape, raises ValueError.

    | Num | Action                 | Min     | Max    | Axis | Unit |
    |-----|------------------------|---------|--------|------|------|
    | 0   | velocity of the x axis | -1.5e-3 | 1.5e-3 | X    | m/s  |
    | 1   | velocity of the y axis | -1.5e-3 | 1.5e-3 | Y    | m/s  |

    ## Observation Space
    A ``Dict`` in the goal-conditioned layout: ``observation``, ``achieved_goal`` and
    ``desired_goal`` (``compute_reward`` takes the last two).

    ``observation``: ``Box((2,), float64)``, the encoder readings in 50 nm steps, bounded by the
    +-7.5 mm travel plus 5%.

    | Num | Observation             | Min       | Max      | Axis | Unit |
    |-----|-------------------------|-----------|----------|------|------|
    | 0   | position of the x stage | -7.875e-3 | 7.875e-3 | X    | m    |
    | 1   | position of the y stage | -7.875e-3 | 7.875e-3 | Y    | m    |

    ``achieved_goal``: ``Box((2,), float64)``, the measured tip (noisy in model mode,
    ``latency_frames`` old), bounded by -0.5 to 1.5 times the image size (-320 to 960 in x and
    -240 to 720 in y at 640x480). Pixels are OpenCV's: x right, y down, centres at integers.

    | Num | Observation  | Unit |
    |-----|--------------|------|
    | 0   | x of the tip | px   |
    | 1   | y of the tip | px   |

    ``desired_goal``: ``Box((2,), float64)``, the current midway target, same bounds.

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
    - Success, if ``terminate_on_success`` (default False here): ``info["is_success"]``.

    ### Truncation
    After the 1 s lead-in and one lap of the reference, ceil(length / ``n_p``) frames (to its
    end for an open one such as the sine); there is no registered step limit.

    ## Arguments
    ``gym.make("uvs_gym/MicroTrajectory-v0", **kwargs)`` takes:

    | Parameter              | Type          | Default      | Description                          |
    |------------------------|---------------|--------------|--------------------------------------|
    | `zoom`                 | float         | `1.0`        | initial zoom, 0.75-11.25X            |
    | `trajectory`           | str or array  | `"circle"`   | name, (N, 2) px or ReferencePath     |
    | `n_p`                  | float         | `1.0`        | target advance per frame, px (> 0)   |
    | `reference_size`       | float or None | `None`       | size of a named reference, px        |
    | `zoom_schedule`        | list or None  | `None`       | zoom changes, [(time_s, zoom), ...]  |
    | `image_size`           | (int, int)    | `(640, 480)` | sensor (W, H) in px, each 64-4096    |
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

    - ``zoom``: in the microscope's 0.75-11.25X; the thesis used 1 and 4.
    - ``trajectory``: the references above. ``n_p`` = 1.0 is 33 px/s.
    - ``reference_size`` sizes the named references only (the square's side, the circle's
      radius or the sine's amplitude; None: the defaults above); with waypoints it raises
      ValueError (scale the waypoints instead).
    - ``zoom_schedule``: ``[(time_s, zoom), ...]`` (or a (k, 2) array) with increasing times
      > 0 s and zooms in range; each zoom holds from its time on.
    - ``image_size``: the sensor's (W, H) in px over the same 4 mm wide field at 1X (a pixel is
      6.18 um x 640 / W at 1X); the named references follow. Below 640 px wide at 1X the 50 px
      window sees little of the tip and pixel-mode tracking is coarser: 0.46 px rms at 320x240
      against 0.19 px at 640x480.
    - ``features="model"`` projects the tip through the true camera and adds Gaussian noise of
      std ``noise_px`` (any finite value >= 0), clipped to the sensor (-0.5 to W - 0.5 px,
      likewise in y), so ``achieved_goal`` stays in the observation space. ``"pixels"`` tracks
      the tip on the rendered image with a 50x50 window (searching +-30 px per frame) started on
      it at reset; a zoom change rescales the tracker's template by the zoom ratio. ``noise_px``
      has no effect there.
    - ``latency_frames`` (an integer >= 0): ``achieved_goal`` is the measurement of that many
      frames ago.
    - ``dropout_prob`` in [0, 1): the chance that a frame's measurement is dropped; the last
      valid features are held and ``info["features_valid"]`` is False, but the features are not
      lost and the episode goes on.
    - ``calibration_error`` (>= 0): at each reset, ``env.unwrapped.calibration`` (the coarse
      calibration handed to model-based agents) has fx, fy, the depth, |t|, the pixel size and
      the robot Jacobian's translational rows scaled by 1 +/- the error (random signs).
    - Views are options of ``render`` only (the features never see them).
      ``render_camera="sensor"`` is the microscope image the features come from, at
      ``image_size``; with ``render_overlay`` the measured tip is drawn as a green dot and the
      target as a red cross. ``"scene"`` is a third-person view of the stage, the microscope and
      the gripper and, with ``render_overlay``, the target as a red sphere on the tip's plane, at
      ``render_size``. ``render_mode="human"`` shows the view in a window at every reset and
      step (RuntimeError at construction where no window can open); ``"depth_array"`` gives the
      chosen camera's depth in m (no overlay).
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
    | `error_m`        | float | `true_error_px` x pixel size, m on the object plane              |
    | `features_valid` | bool  | the observed frame was measured: neither dropped nor lost         |
    | `features_lost`  | bool  | the features left the view or could not be measured (terminates) |
    | `time_s`         | float | simulated time, s                                                |
    | `action_clipped` | bool  | the action was outside the action space and was clipped          |
    | `on_trajectory`  | bool  | the target moves along the reference: a frame of the lap         |
    | `zoom`           | float | the microscope's current zoom, X                                 |

    ## Version History
    * v0: initial release: model and pixel features, noise, latency, dropouts, calibration
      error, dense and sparse rewards, the named and own references (``trajectory``, ``n_p``,
      ``reference_size``), ``zoom`` and ``zoom_schedule``, own sensor sizes (``image_size``),
      the reset option ``start_px``, and the sensor and scene views.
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
        self.zoom, self.zoom_schedule = task.zoom0, tuple(task.zooms)  # read-only, as given
        model = task.scene.model
        super().__init__(model, task.stage, task, task.camera, task.scene.camera_fps, **kwargs)
