"""What a coarse calibration of a visual-servoing set-up gives a model-based agent."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Calibration:
    """Camera and robot model handed to model-based agents (IBVS, eq. 3.14-3.26).

    Attributes:
        K: 3x3 intrinsics (fx, fy, cx, cy in pixels).
        R, t: robot (or stage) frame -> camera frame, ``p_cam = R p + t`` (thesis 5.1.1), metres.
        depth_m: nominal depth Z of the features (eq. 3.14), metres.
        pixel_size_m: metres per pixel on the object for an orthographic (microscope) camera,
            ``None`` for a perspective camera.
        robot_jacobian: ``q -> (6, n)`` nominal robot Jacobian of the actuated axes (eq. 3.3):
            the screw (V, Omega) of the end effector in the robot frame, V being the velocity of
            the body point at the robot-frame origin, so that eq. 3.22 maps it to the camera.
        point_depths: ``(q, pixels (N, 2)) -> (N,)`` nominal depth Z of each image point at
            actuated joint angles ``q`` (eq. 3.14 per point), ``None`` where the calibration
            knows only ``depth_m`` (:meth:`depths` then gives it for every point).
        error: the relative calibration error this calibration was perturbed by (0 = exact).
    """

    K: FloatArray
    R: FloatArray
    t: FloatArray
    depth_m: float
    pixel_size_m: float | None = None
    robot_jacobian: Callable[[FloatArray], FloatArray] | None = field(repr=False, default=None)
    point_depths: Callable[[FloatArray, FloatArray], FloatArray] | None = field(
        repr=False, default=None
    )
    error: float = 0.0

    def depths(self, q: FloatArray, pixels: FloatArray) -> FloatArray:
        """Nominal depth Z (N,) of the image points ``pixels`` (N, 2) at actuated angles ``q``:
        ``point_depths`` where the calibration has it, else ``depth_m`` for each point."""
        p = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.point_depths is None:
            return np.full(len(p), self.depth_m)
        q = np.asarray(q, dtype=float)
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint angles must be finite, got {q}")
        return self.point_depths(q, p)

    def jacobian(self, q: FloatArray) -> FloatArray:
        """Nominal 6 x n robot Jacobian at actuated joint angles ``q`` (eq. 3.3)."""
        if self.robot_jacobian is None:
            raise ValueError("this calibration carries no robot Jacobian")
        q = np.asarray(q, dtype=float)
        if not np.all(np.isfinite(q)):
            raise ValueError(f"joint angles must be finite, got {q}")
        return self.robot_jacobian(q)

    def perturbed(self, error: float, rng: np.random.Generator) -> Calibration:
        """A copy with fx, fy, depth (``depth_m`` and ``point_depths``), |t| and the Jacobian's
        translational rows each scaled by ``1 +/- error`` (sign drawn from ``rng``): a coarse
        calibration's typical mistakes."""
        if error < 0.0 or not np.isfinite(error):
            raise ValueError(f"calibration_error must be a finite value >= 0, got {error}")
        if error == 0.0:
            return self
        s = 1.0 + error * rng.choice([-1.0, 1.0], size=5)
        K = self.K.copy()
        K[0, 0] *= s[0]
        K[1, 1] *= s[1]
        base = self.robot_jacobian
        scale = np.array([s[4]] * 3 + [1.0] * 3)[:, None]

        def jacobian(q: FloatArray) -> FloatArray:
            assert base is not None
            return scale * base(q)

        point_depths = self.point_depths

        def depths(q: FloatArray, pixels: FloatArray) -> FloatArray:
            assert point_depths is not None
            return s[2] * point_depths(q, pixels)

        return Calibration(
            K=K,
            R=self.R.copy(),
            t=self.t * s[3],
            depth_m=self.depth_m * s[2],
            pixel_size_m=None if self.pixel_size_m is None else self.pixel_size_m * s[2],
            robot_jacobian=jacobian if base is not None else None,
            point_depths=depths if point_depths is not None else None,
            error=error,
        )
