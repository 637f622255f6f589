"""A bumped camera: the PA10's eye-to-hand camera knocked out of place mid-episode.

The thesis argues for model-free servoing because "recalibration is not feasible each time the
system moves"; ``camera_bump=(time_s, rotation_deg, translation_m)`` makes the camera move: at
``time_s`` it turns about its optical axis by ``rotation_deg`` and shifts along its x axis by
``translation_m``. The ``Calibration`` handed to agents keeps the old pose, as after a real bump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from uvs_gym.envs.checks import check_number
from uvs_gym.envs.task import TaskContext
from uvs_gym.sim.camera import PinholeCamera

BUMP_MAX_DEG = 90.0  # the largest turn and shift camera_bump accepts
BUMP_MAX_M = 0.2


@dataclass(frozen=True)
class CameraBump:
    """When and how far the camera moves (module docstring)."""

    time_s: float
    rotation_deg: float
    translation_m: float


def check_camera_bump(value: object) -> CameraBump | None:
    """``camera_bump`` as a :class:`CameraBump` (None stays None): TypeError unless three
    numbers, ValueError unless time_s > 0, |rotation_deg| <= 90 and |translation_m| <= 0.2."""
    if value is None:
        return None
    parts = tuple(value) if isinstance(value, (tuple, list, np.ndarray)) else ()
    if len(parts) != 3:
        raise TypeError(
            f"camera_bump={value!r} must be (time_s, rotation_deg, translation_m), three numbers"
        )
    time_s, rotation, shift = parts
    check_number("camera_bump time_s", time_s, 0.0, strict=True)
    check_number("camera_bump rotation_deg", rotation, -math.inf)
    check_number("camera_bump translation_m", shift, -math.inf)
    if abs(rotation) > BUMP_MAX_DEG or abs(shift) > BUMP_MAX_M:
        raise ValueError(
            f"camera_bump={value!r}: the turn must be within +-{BUMP_MAX_DEG:g} deg and the "
            f"shift within +-{BUMP_MAX_M:g} m"
        )
    return CameraBump(float(time_s), float(rotation), float(shift))


class BumpsCamera:
    """What a PA10 task mixes in to have its camera bumped: ``camera`` is the true camera the
    features are projected through (and rendered from), ``home`` its pose at every reset."""

    camera: PinholeCamera

    def init_bump(self, home: PinholeCamera, bump: CameraBump | None) -> None:
        self.home, self.bump = home, bump
        self.camera = home

    def set_camera(self, ctx: TaskContext, camera: PinholeCamera) -> None:
        """Make ``camera`` the true camera, in the model too (a subclass also hands it to its
        tracked points)."""
        self.camera = camera
        camera.apply(ctx.model)

    def unbump(self, ctx: TaskContext) -> None:
        """Put the camera back at its home pose (each reset)."""
        if self.bump is not None:
            self.set_camera(ctx, self.home)

    def on_frame(self, ctx: TaskContext) -> float | None:
        """At the bump's time, move the camera; 1.0 then (the view changed, not its scale)."""
        bump = self.bump
        if bump is None or self.camera is not self.home or ctx.data.time < bump.time_s - 1e-9:
            return None
        self.set_camera(ctx, self.home.bumped(bump.rotation_deg, bump.translation_m))
        return 1.0
