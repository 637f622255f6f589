"""A point feature on a moving body: projected in model mode, window-tracked in pixel mode."""

from __future__ import annotations

from typing import Protocol

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvs_gym.sim.axes import ServoAxes
from uvs_gym.vision import WindowTracker

FloatArray = NDArray[np.float64]
WINDOW_PX = 50  # the thesis's tracking window (5.1.2, 5.2)


class Projector(Protocol):
    """What a point feature needs of a camera (pinhole or microscope)."""

    def project(self, points_world: FloatArray) -> FloatArray: ...

    def projection_jacobian(self, point_world: FloatArray) -> FloatArray: ...

    def in_image(self, pixels: FloatArray, margin: float = 0.0) -> bool: ...

    def backproject(self, pixels: FloatArray, through: FloatArray) -> FloatArray: ...


class TrackedPoint:
    """One image point: the projection of ``local`` (a point of ``body``) through the true
    camera, and its measurement by a 50x50 window tracker (thesis 5.1.2, 5.2).

    The feature is lost once it comes within half a window of the image border (the window
    would leave the image), in both feature modes.
    """

    def __init__(self, camera: Projector, body: int, local: ArrayLike, search: int = 20) -> None:
        self.camera = camera
        self.body = body
        self.local = np.asarray(local, dtype=float).reshape(1, 3)
        self.tracker = WindowTracker(window=WINDOW_PX, search=search)
        self._views: tuple[mujoco.MjData, FloatArray, FloatArray] | None = None

    def _pose(self, data: mujoco.MjData) -> tuple[FloatArray, FloatArray]:
        """Views of the body's position and of its rotation's transpose in ``data`` (made once
        per ``data``: the hot path reads them every frame)."""
        if self._views is None or self._views[0] is not data:
            self._views = (data, data.xpos[self.body], data.xmat[self.body].reshape(3, 3).T)
        return self._views[1], self._views[2]

    def _world(self, data: mujoco.MjData) -> FloatArray:
        """The point in the world frame, (1, 3)."""
        position, rotation_t = self._pose(data)
        return position + self.local @ rotation_t

    def world(self, data: mujoco.MjData) -> FloatArray:
        """The point in the world frame, (3,)."""
        return self._world(data)[0]

    def on_plane(self, data: mujoco.MjData, pixels: FloatArray) -> FloatArray:
        """The world points (N, 3) imaged at ``pixels`` (flat or (N, 2)) at the point's
        depth."""
        return self.camera.backproject(np.reshape(pixels, (-1, 2)), self.world(data))

    def true(self, data: mujoco.MjData) -> FloatArray | None:
        pixel = self.camera.project(self._world(data))
        return pixel[0] if self.camera.in_image(pixel, WINDOW_PX / 2) else None

    def start_tracking(self, image: NDArray[np.uint8], data: mujoco.MjData) -> None:
        """Take the tracker's template from ``image`` around the true point (as an operator
        selecting the feature would); ``data``'s kinematics must be those of the image."""
        centre = self.true(data)
        if centre is None:
            raise RuntimeError("the tracked point is not in view at the start")
        self.tracker.init(image, centre)

    def rescale_tracking(self, image: NDArray[np.uint8], at: FloatArray, ratio: float) -> None:
        """After a zoom change by ``ratio``: find the point near ``at`` in ``image`` with the
        template scaled by the ratio and track it from there (``WindowTracker.rescale``; if it
        is not found the next measurement reports it lost)."""
        self.tracker.rescale(image, at, ratio)

    def measure(self, image: NDArray[np.uint8]) -> FloatArray | None:
        return self.tracker.update(image)

    def jacobian(self, data: mujoco.MjData, axes: ServoAxes) -> FloatArray:
        """True d(pixel)/d(actuated q), (2, n)."""
        p = self.world(data)
        return self.camera.projection_jacobian(p) @ axes.point_jacobian(data, p, self.body)
