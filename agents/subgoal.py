"""A turn-limited sub-goal for point features (large in-plane turns of a plate, 6-DOF).

The laws of eq. 3.26 and 3.39 drive each image point along a straight line to its goal. For
a plate turned in the image plane by phi the straight chords pass inside its outline, the
midway image is the plate shrunk by cos(phi / 2), and the step that makes it shrink is a tilt
out of the image plane or a retreat: on PA10ShapeAlign6D (turns up to 90 deg) the plate
tilted by up to 84 deg on the way, with the true Jacobian at every frame, and ended at the
mirrored tilt or lost the shape (measured on seeds 0-19; Chaumette 1998 describes the
retreat). The sub-goal keeps every chord short: the goal points turned about their centroid
so that at most ``max_turn`` of the turn is left to the law,

    phi = angle of the least-squares rotation taking s* - c* onto s - c   (2-D Procrustes),
    s_sub = c* + R(phi - clip(phi, -max_turn, max_turn)) (s* - c*),

with c and c* the centroids. It uses the image only (no calibration) and equals s* once the
turn left is within ``max_turn``, so the law's fixed point is unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from numpy.typing import NDArray

from agents.pipeline import Frame, ServoState, Stage, check_points

FloatArray = NDArray[np.float64]


def in_plane_turn(s: FloatArray, s_star: FloatArray) -> float:
    """The angle (rad, from image x towards image y) of the least-squares rotation about the
    centroids that takes the points ``s_star`` onto ``s`` (both x0, y0, x1, y1, ...)."""
    a = s.reshape(-1, 2) - s.reshape(-1, 2).mean(axis=0)
    b = s_star.reshape(-1, 2) - s_star.reshape(-1, 2).mean(axis=0)
    cross = float(np.sum(b[:, 0] * a[:, 1] - b[:, 1] * a[:, 0]))
    return float(np.arctan2(cross, float(np.sum(a * b))))


def turn_limited_goal(s: FloatArray, s_star: FloatArray, max_turn: float) -> FloatArray:
    """``s_star`` turned about its centroid so that at most ``max_turn`` rad of the turn from
    ``s`` is left (module docstring); ``s_star`` itself when the turn is within it."""
    phi = in_plane_turn(s, s_star)
    if abs(phi) <= max_turn:
        return s_star
    psi = phi - float(np.clip(phi, -max_turn, max_turn))
    points = s_star.reshape(-1, 2)
    centre = points.mean(axis=0)
    c, si = np.cos(psi), np.sin(psi)
    turned = (points - centre) @ np.array([[c, si], [-si, c]]) + centre
    return np.asarray(turned.ravel())


class TurnLimitedGoal(Stage):
    """Servo on the goal turned so that at most ``max_turn_deg`` of the in-plane turn is left
    (:func:`turn_limited_goal`), for point features and a static target."""

    name = "turn-limited goal"

    def __init__(self, max_turn_deg: float) -> None:
        if not (np.isfinite(max_turn_deg) and max_turn_deg > 0):
            raise ValueError(f"max_turn_deg must be a finite angle > 0, got {max_turn_deg!r}")
        self.max_turn = float(np.deg2rad(max_turn_deg))

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> None:
        check_points("the turn-limited goal", obs["achieved_goal"].size)

    def after_update(self, f: Frame, ep: ServoState, mine: None) -> None:
        if f.de_dt is not None:  # the target moves this frame: the law follows s* itself
            return None
        goal = turn_limited_goal(f.e + f.sd, f.sd, self.max_turn)
        f.e, f.sd = f.e + f.sd - goal, goal
        return None
