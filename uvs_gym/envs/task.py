"""What a task is, and the narrow context it sees of its env.

Like dm_control's tasks (which see ``physics``, never the environment) and panda-gym's (robot
and task share a ``sim``), a task never gets the env: its hooks receive a :class:`TaskContext`
with the model and data, the episode's random generator, and the sensor (the current image,
and a reading of the features through the env's feature route). The env owns the feature
mode, the noise and "the kinematics are current"; it calls a task's tracking hooks only in
pixel mode.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.calibration import Calibration

FloatArray = NDArray[np.float64]
Reading = tuple[FloatArray | None, FloatArray | None]  # (measured, true) features


@dataclass(frozen=True)
class TaskContext:
    """The env as a task sees it.

    Attributes:
        model, data: the MuJoCo model and data (a task may move the robot in ``reset``).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    _rng: Callable[[], np.random.Generator]
    _kinematics: Callable[[], None]
    _image: Callable[[], NDArray[np.uint8]]
    _read: Callable[[int], Reading]

    @property
    def rng(self) -> np.random.Generator:
        """The episode's random generator (the env's ``np_random``)."""
        return self._rng()

    def kinematics(self) -> None:
        """Make the kinematics current after the task moved the robot."""
        self._kinematics()

    def image(self) -> NDArray[np.uint8]:
        """The sensor camera's image of the current state."""
        return self._image()

    def read(self, frames: int = 1) -> Reading:
        """(measured, true) features of the current state through the env's feature route;
        ``frames`` > 1 averages that many measurements where they differ (noisy model
        features; rendering is deterministic). Measured is None where they are not seen."""
        return self._read(frames)


class Task(ABC):
    """What a task defines: features, goal, reset, and the conversions its info needs.

    ``platform``, ``kind`` and ``features`` are the task's part of the env's
    ``ServoingProfile``; ``zoom`` the microscope's initial zoom (None without one).
    """

    n_features: int
    platform: str
    kind: str
    features: str  # uvs_gym.profile.FEATURE_KINDS
    zoom: float | None = None

    @abstractmethod
    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        """Put the robot at its start state and choose the goal."""

    @abstractmethod
    def true_features(self, data: mujoco.MjData) -> FloatArray | None:
        """Noise-free features through the true camera, or None if they left the image."""

    @abstractmethod
    def image_features(self, image: NDArray[np.uint8]) -> FloatArray | None:
        """Features measured on a rendered image, or None if they cannot be extracted."""

    @abstractmethod
    def desired(self, time_s: float) -> tuple[FloatArray, FloatArray]:
        """(observed, true) desired features at ``time_s``."""

    @abstractmethod
    def metres_per_pixel(self, data: mujoco.MjData) -> float:
        """Scale that turns a pixel error into metres on the object."""

    @abstractmethod
    def calibration(self) -> Calibration:
        """The nominal (coarse) calibration of this set-up."""

    @abstractmethod
    def feature_jacobian(self, data: mujoco.MjData) -> FloatArray:
        """True composite Jacobian ds/dq of the actuated axes (m x n), eq. 3.4-3.5."""

    def on_frame(self, ctx: TaskContext) -> float | None:
        """Called after each physics step, before measuring (e.g. to change the zoom or bump
        the camera); returns the ratio by which the optics scaled the view (1.0 when the view
        moved without scaling), None when they did not change."""
        return None

    def start_tracking(self, ctx: TaskContext) -> None:  # noqa: B027 (an optional hook)
        """Pixel mode, after ``reset``: start a feature tracker on ``ctx.image()``."""

    def rescale_tracking(self, ctx: TaskContext, ratio: float) -> None:  # noqa: B027
        """Pixel mode, after the optics scaled the view by ``ratio``: follow the feature."""

    def goal_points(self, data: mujoco.MjData, desired: FloatArray) -> FloatArray | None:
        """World points (N, 3) imaged at the goal ``desired`` (px), on the features' plane
        (the scene view marks them); None when there is nothing to mark."""
        return None

    def segments(self, data: mujoco.MjData) -> FloatArray | None:
        """Line segments (K, 2, 2) in px that the sensor view draws with the features (a
        shape's bitangents); None when the features have none."""
        return None

    def truncated(self, time_s: float) -> bool:
        """True once the task's time is up (a trajectory's lap); the registered step limit
        truncates the others."""
        return False

    def info(self, time_s: float) -> dict[str, Any]:
        """Task-specific ``info`` entries added to the common ones."""
        return {}
