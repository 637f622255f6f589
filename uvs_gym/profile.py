"""The servoing profile: what an env says about its set-up to the agents that servo it.

A visual-servoing controller needs a few facts of the set-up that are not in the spaces: which
platform it drives (the thesis tuned its gains per platform), whether the target moves, the
actuated axes and their unit, the camera period and latency, and the microscope's zoom. Every
uvs_gym env carries them as ``env.unwrapped.servoing_profile``, so they survive any wrapper,
``pickle`` and construction without ``gym.make`` (``env.spec`` does not). Through a Gymnasium
wrapper ``env.get_wrapper_attr("servoing_profile")`` reads it too, and a vector env's
``get_attr("servoing_profile")`` gives one per sub-env. :func:`servoing_profile` reads it from
any of them and raises, naming the env, where there is none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

PLATFORMS = ("pa10", "micro-stage")  # the thesis's two set-ups (chapter 5)
TASK_KINDS = ("align", "position", "trajectory")  # static goal (shape, point) or moving target
AXIS_UNITS = ("rad", "m")
FEATURE_KINDS = ("plane-points", "pair-midpoints", "marker")


@dataclass(frozen=True)
class ServoingProfile:
    """The set-up facts an agent may be configured from.

    Attributes:
        platform: ``"pa10"`` (the arm, thesis 5.1) or ``"micro-stage"`` (the microscope and
            x-y stages, thesis 5.2).
        task: ``"align"`` (a shape to a taught pose), ``"position"`` (a point to a fixed goal)
            or ``"trajectory"`` (a point following a moving target).
        axes: names of the actuated axes, in action order.
        axis_unit: unit of the encoder readings (``"rad"`` or ``"m"``); actions are that unit
            per second.
        camera_period_s: the time between two observations, T = h_t (s).
        latency_frames: frames by which the features lag the encoders.
        zoom: the microscope's zoom at the episode start (None on the PA10).
        features: what the features are: ``"plane-points"`` (x, y of points of one plane, a
            shape's tangent points: a homography relates their views), ``"pair-midpoints"``
            (x, y of the image midpoints of pairs of such points) or ``"marker"`` (the x, y of
            one point); None where the env does not say.
    """

    platform: str
    task: str
    axes: tuple[str, ...]
    axis_unit: str
    camera_period_s: float
    latency_frames: int
    zoom: float | None = None
    features: str | None = None

    def __post_init__(self) -> None:
        for name, value, valid in (
            ("platform", self.platform, PLATFORMS),
            ("task", self.task, TASK_KINDS),
            ("axis_unit", self.axis_unit, AXIS_UNITS),
            ("features", self.features, (*FEATURE_KINDS, None)),
        ):
            if value not in valid:
                raise ValueError(f"ServoingProfile {name}={value!r} is not one of {valid}")
        if not self.axes or not all(isinstance(a, str) for a in self.axes):
            raise ValueError(
                f"ServoingProfile axes must be a non-empty tuple of names: {self.axes}"
            )
        period = self.camera_period_s
        if isinstance(period, bool) or not (math.isfinite(period) and period > 0):
            raise ValueError(f"ServoingProfile camera_period_s must be > 0, got {period!r}")
        latency = self.latency_frames
        if isinstance(latency, bool) or not isinstance(latency, int) or latency < 0:
            raise ValueError(f"ServoingProfile latency_frames must be an int >= 0: {latency!r}")
        zoom = self.zoom
        if (self.platform == "micro-stage") != (zoom is not None):
            raise ValueError("ServoingProfile zoom is given on the micro stage, and only there")
        if zoom is not None and not (math.isfinite(zoom) and zoom > 0):
            raise ValueError(f"ServoingProfile zoom must be > 0, got {zoom!r}")

    @property
    def moving_target(self) -> bool:
        """True when the desired features move during the episode (a trajectory)."""
        return self.task == "trajectory"


def servoing_profile(env: Any) -> ServoingProfile:
    """The :class:`ServoingProfile` of ``env`` (an env, any wrapper of one, or an object with a
    ``servoing_profile`` attribute); ValueError naming the env when it has none."""
    for holder in (env, getattr(env, "unwrapped", None)):
        profile = getattr(holder, "servoing_profile", None)
        if isinstance(profile, ServoingProfile):
            return profile
    raise ValueError(
        f"{type(env).__name__} has no servoing profile (env.unwrapped.servoing_profile, a "
        "uvs_gym.ServoingProfile): agents are configured from it; give an env that has one"
    )
