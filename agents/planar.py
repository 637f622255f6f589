"""The Jacobian of point features on one plane, carried between views by homography fields.

The images of a plane in two views are related by a projective transformation T (thesis
eq. 4.1, 4.5). Moved a little, T = I + dT, a point (x, y) of the plane's image moves by the
derivative of eq. 4.1 at I,

    dx = dt11 x + dt12 y + dt13 - x (dt31 x + dt32 y),
    dy = dt21 x + dt22 y + dt23 - y (dt31 x + dt32 y),

with dt33 = 0 fixing T's scale (4.3.2: "we can arbitrarily fix one of them"): eight motion
fields, the columns of B(s) (2N x 8) at the N points s. Any motion of the plane moves its
points by one of them, so the Jacobian of N >= 4 points is ``J(s) = B(s) M``: M (8 x n) holds
the rate (dH/dt) H^-1 each axis gives the homography H from the taught view to the current one
(a rate acting on the current points). M stays the same while
the axis's screw and the plane do (an upstream joint while the plate turns or shifts in its
plane) even though the points, and so J, move: the image rotates under a 90 deg turn and a J
learnt at the start is wrong at the end. The transport

    J(s1) = B(s1) B(s0)^+ J(s0)

carries an estimate along (and drops its part outside the fields, noise). It needs neither
the camera nor the robot: only the points seen. The fields are taken in coordinates centred
on s0 and scaled to its spread (for conditioning; the transport does not depend on them,
B(s) for another choice is B(s) G with one fixed invertible G).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.pipeline import Frame, ServoState, Stage

FloatArray = NDArray[np.float64]

MIN_POINTS = 4  # eight fields need at least four points
DEGENERATE = 1e-9  # B's singular values below this x its largest: the points are in a line


def _points(name: str, s: ArrayLike) -> FloatArray:
    p = np.asarray(s, dtype=np.float64)
    if p.ndim != 1 or p.size % 2 or p.size < 2 * MIN_POINTS or not np.all(np.isfinite(p)):
        raise ValueError(
            f"{name} must be finite (x, y) pairs of at least {MIN_POINTS} points, "
            f"got shape {p.shape}"
        )
    return p.reshape(-1, 2)


def homography_fields(s: ArrayLike, centre: ArrayLike, scale: float) -> FloatArray:
    """B (2N x 8): the motion of the points ``s`` (x0, y0, x1, y1, ...) under each of dt11,
    dt12, dt13, dt21, dt22, dt23, dt31, dt32 (eq. 4.1 differentiated at T = I), in the
    coordinates ``(p - centre) / scale``, times ``scale`` (so B is in px)."""
    p = (_points("s", s) - np.asarray(centre, dtype=np.float64)) / scale
    x, y = p[:, 0], p[:, 1]
    zero, one = np.zeros_like(x), np.ones_like(x)
    B = np.empty((2 * len(x), 8))
    B[0::2] = np.column_stack([x, y, one, zero, zero, zero, -x * x, -x * y])
    B[1::2] = np.column_stack([zero, zero, zero, x, y, one, -x * y, -y * y])
    return scale * B


def homography_transport(s_from: ArrayLike, s_to: ArrayLike) -> FloatArray | None:
    """T (2N x 2N) with ``J(s_to) = T J(s_from)`` for a point Jacobian ``J = B(s) M`` (module
    docstring): ``B(s_to) B(s_from)^+``; None where ``s_from``'s points are in a line or
    coincide (B of rank < 8: no transport). ValueError unless both are the same number
    (>= 4) of finite points."""
    p0 = _points("s_from", s_from)
    p1 = _points("s_to", s_to)
    if p0.shape != p1.shape:
        raise ValueError(f"s_from and s_to must hold the same points, got {p0.shape}, {p1.shape}")
    centre = p0.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((p0 - centre) ** 2, axis=1))))
    if not scale > 0:
        return None
    U, sv, Vt = np.linalg.svd(homography_fields(p0.ravel(), centre, scale), full_matrices=False)
    if sv[-1] <= DEGENERATE * sv[0]:
        return None
    B0_pinv = Vt.T @ ((1.0 / sv)[:, None] * U.T)  # numpy's pinv, from the one SVD
    return np.asarray(homography_fields(p1.ravel(), centre, scale) @ B0_pinv)


@dataclass
class CarryMemory:
    """The features the estimate refers to (None until the estimate starts)."""

    s: FloatArray | None = None


class PlanarCarry(Stage):
    """Carry the estimate along as the plane's points move (``planar_points``): to the middle
    of each secant before its update, and to the features seen after it, so a turn or shift
    of the plane in view needs no re-learning (module docstring). Needs point features, (x, y)
    pairs of at least ``MIN_POINTS`` points of one plane."""

    name = "planar carry"

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> CarryMemory:
        m = obs["achieved_goal"].size
        if m % 2 or m < 2 * MIN_POINTS:
            raise ValueError(
                f"planar_points needs point features, (x, y) pairs of at least {MIN_POINTS} "
                f"points; this env has {m} feature values"
            )
        return CarryMemory(obs["achieved_goal"].copy() if ep.started else None)

    @staticmethod
    def _carry(ep: ServoState, mine: CarryMemory, s: FloatArray) -> None:
        """Carry the estimate from ``mine.s`` to ``s`` (where the points lie in a line there is
        no transport and the estimate stays)."""
        assert mine.s is not None
        T = homography_transport(mine.s, s)
        if T is not None:
            ep.estimator.transport(T)
        mine.s = s.copy()

    def before_update(self, f: Frame, ep: ServoState, mine: CarryMemory) -> None:
        if mine.s is None:
            mine.s = f.s.copy()  # the estimate has just started: J0 is about these features
        if f.valid:
            self._carry(ep, mine, 0.5 * (mine.s + f.s))  # the secant runs from mine.s to s
        return None

    def after_update(self, f: Frame, ep: ServoState, mine: CarryMemory) -> None:
        if f.valid:
            self._carry(ep, mine, f.s)
        return None
