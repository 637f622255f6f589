"""Escape from the mirrored tilt of a plate (6-DOF alignment by point features).

A plate tilted by +theta or -theta about an axis in its plane shows the same affine image
(the foreshortening is even in theta); only perspective, a projective and not an affine
deformation, tells them apart, by a few px. A law (eq. 3.26, 3.39) whose tilt takes the wrong
sign on the way heads for the mirrored tilt: a local minimum of ||e|| a few px above zero,
where J^T e = 0 (eq. 3.34 without S) and it stalls. On PA10ShapeAlign6D that is where most
failures of every agent ended (the plate's normal about twice the taught tilt off), IBVS's
too, and some with the true Jacobian at every frame.

The sign shows early in the image: the non-affine part of the error (what no affine map of
the points explains: the perspective mismatch) stays at a few px while the rest converges.
Once its mean over ``AVERAGE_FRAMES`` is above ``flip_px`` and above ``PERSPECTIVE_SHARE`` of
the error, the agent sweeps the tilt once, from the image and its Jacobian alone:

- direction: among the joint directions that move no similarity of the points (translation,
  scale, in-plane turn; the null space of ``P_sim J``: the two tilts), the one along which
  ``J`` reduces the non-affine error fastest (its gradient, which at the mirror the affine
  part balances); kept in the current tilts' span along the sweep;
- meanwhile the similarity part of the error (``P_sim e``) is servoed with the other joints,
  so the plate stays put in the image;
- sign check: after ``CHECK_RAD`` the robot holds still and the non-affine error is averaged;
  if it grew, the sweep turns round;
- end: where the non-similarity error, having risen over the frontal view, falls back below
  its start, or after ``MAX_SWEEP_RAD``; the law takes over from there. Where the tilt does
  not respond (a joint at its bound, features that do not move: alpha stalls), the sweep
  ends after :func:`frame_limit` frames, ``SWEEP_MARGIN`` times the longest planned sweep.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.pipeline import Frame, ServoState, Stage, check_points

FloatArray = NDArray[np.float64]

AVERAGE_FRAMES = 15  # the trigger looks at means over this many frames
PERSPECTIVE_SHARE = 0.5  # ... of a non-affine error at least this part of the error
SWEEP_RATE = 0.4  # joint-space speed of the sweep, rad/s
CHECK_RAD = 0.15  # the sweep's sign is checked after this much of it, held still for
CHECK_FRAMES = 12  # this many frames (the second half averaged)
MAX_SWEEP_RAD = 1.2  # the sweep ends after this much on either side
# The longest planned sweep: out to CHECK_RAD, turned round, back through the start and on
# to MAX_SWEEP_RAD on the other side, at SWEEP_RATE (3.75 s), plus the check's hold.
PLANNED_SWEEP_RAD = 2 * CHECK_RAD + MAX_SWEEP_RAD
SWEEP_MARGIN = 2.0  # the sweep ends after this many times its planned duration


def frame_limit(dt: float) -> int:
    """The most frames a sweep takes at camera period ``dt`` s: ``SWEEP_MARGIN`` times the
    longest planned sweep (``PLANNED_SWEEP_RAD`` at ``SWEEP_RATE``) plus ``CHECK_FRAMES``;
    ValueError unless ``dt`` is a finite number > 0."""
    if (
        isinstance(dt, bool)
        or not isinstance(dt, int | float | np.number)
        or not (np.isfinite(dt) and dt > 0)
    ):
        raise ValueError(f"dt must be a finite camera period > 0 in s, got {dt!r}")
    return math.ceil(SWEEP_MARGIN * PLANNED_SWEEP_RAD / SWEEP_RATE / dt) + CHECK_FRAMES


def displacement_basis(s: FloatArray, affine: bool) -> FloatArray:
    """Orthonormal columns spanning the point displacements of a similarity (4) or an affine
    map (6) of the points ``s`` (x0, y0, x1, y1, ...) about their centroid."""
    p = s.reshape(-1, 2) - s.reshape(-1, 2).mean(axis=0)
    x, y = p[:, 0], p[:, 1]
    zero, one = np.zeros_like(x), np.ones_like(x)
    fields = [(one, zero), (zero, one), (x, y), (-y, x)]
    if affine:
        fields += [(x, -y), (y, x)]  # the two shears / stretches a similarity lacks
    B = np.column_stack([np.column_stack(f).ravel() for f in fields])
    return np.asarray(np.linalg.qr(B)[0])


def outside(B: FloatArray, v: FloatArray) -> FloatArray:
    """The part of ``v`` (or of each column of it) outside the column space of ``B``."""
    return np.asarray(v - B @ (B.T @ v))


def tilts(sim: FloatArray, J: FloatArray) -> FloatArray:
    """The joint directions that move no similarity of the points (orthonormal columns, the
    null space of ``sim^T J``; ``sim`` from :func:`displacement_basis`): the two tilts."""
    _, sv, Vt = np.linalg.svd(sim.T @ J)
    return np.asarray(Vt[sv.size :].T)


def tilt_direction(sim: FloatArray, aff: FloatArray, J: FloatArray, e: FloatArray) -> FloatArray:
    """The unit tilt (in :func:`tilts`) that most reduces the non-affine part of the error
    ``e`` (the perspective mismatch of the mirrored tilt) by ``J``'s linear model; the
    gradient of ``||(I - P_aff) e||^2``, which at the mirror the affine part balances in
    ``J^T e = 0``."""
    T = tilts(sim, J)
    c = -(outside(aff, J @ T)).T @ outside(aff, e)
    return np.asarray(T @ (c / max(float(np.linalg.norm(c)), 1e-300)))


def check_flip_px(flip_px: float | None) -> float | None:
    """``flip_px`` as a float (None stays None); ValueError unless finite and > 0."""
    if flip_px is not None and not (np.isfinite(flip_px) and flip_px > 0):
        raise ValueError(f"flip_px must be a finite number > 0 or None, got {flip_px!r}")
    return None if flip_px is None else float(flip_px)


@dataclass
class TiltFlip:
    """The watch and the sweep of one episode (module docstring) at camera period ``dt`` s."""

    flip_px: float
    dt: float
    errors: list[float] = field(default_factory=list)  # ||e|| per frame
    na: list[float] = field(default_factory=list)  # its non-affine part per frame
    check: list[float] = field(default_factory=list)  # the non-affine part at CHECK_RAD
    phase: str = "watch"  # "watch", "sweep" or "done"
    last_q: FloatArray | None = None  # q at the last frame of the sweep
    alpha: float = 0.0  # how far the sweep has gone (joint-space arc length, signed)
    v: FloatArray | None = None  # the sweep's joint direction (unit)
    sign: float = 1.0
    turned: bool = False  # the sign check has been made
    start_na: float = 0.0  # non-affine error at the start
    start_ns: float = 0.0  # non-similarity error at the start
    peak_ns: float = 0.0
    frames: int = 0  # frames of the sweep so far
    ended: str | None = None  # why it ended: "fallen", "far side" or "frame limit"
    limit: int = field(init=False)  # frame_limit(dt)

    def __post_init__(self) -> None:
        self.limit = frame_limit(self.dt)

    def mirrored(self, s: FloatArray, e: FloatArray) -> bool:
        """Record the error ``e`` at features ``s``; True (while watching) once the mean of
        its non-affine part is above ``flip_px`` and ``PERSPECTIVE_SHARE`` of its norm's."""
        error = float(np.linalg.norm(e))
        self.errors.append(error)
        self.na.append(float(np.linalg.norm(outside(displacement_basis(s, True), e))))
        if self.phase != "watch" or len(self.errors) < AVERAGE_FRAMES:
            return False
        now = float(np.mean(self.errors[-AVERAGE_FRAMES:]))  # the means: noise averages out
        na = float(np.mean(self.na[-AVERAGE_FRAMES:]))
        return na > self.flip_px and na > PERSPECTIVE_SHARE * now

    def begin(self, q: FloatArray, s: FloatArray, e: FloatArray, J: FloatArray) -> None:
        """Start the sweep at encoders ``q``, features ``s``, error ``e``, estimate ``J``."""
        sim, aff = displacement_basis(s, False), displacement_basis(s, True)
        self.v = tilt_direction(sim, aff, J, e)
        self.last_q, self.phase = q.copy(), "sweep"
        self.start_na = float(np.mean(self.na[-AVERAGE_FRAMES:]))
        self.start_ns = self.peak_ns = float(np.linalg.norm(outside(sim, e)))

    def command(
        self, q: FloatArray, s: FloatArray, e: FloatArray, J: FloatArray, kp: FloatArray
    ) -> FloatArray | None:
        """The sweep's joint velocity (``kp``: the law's n x n gain); None once it is over."""
        assert self.v is not None and self.last_q is not None
        self.frames += 1
        if self.frames > self.limit:  # alpha stalled: the tilt does not respond
            self._end("frame limit")
            return None
        sim, aff = displacement_basis(s, False), displacement_basis(s, True)
        self.alpha += self.sign * float(self.v @ (q - self.last_q))  # how far along the sweep
        self.last_q = q.copy()
        alpha = self.alpha
        T = tilts(sim, J)
        v = T @ (T.T @ self.v)  # followed along the sweep, in the tilts of the current pose
        self.v = v / max(float(np.linalg.norm(v)), 1e-300)
        ns = float(np.linalg.norm(outside(sim, e)))
        na = float(np.linalg.norm(outside(aff, e)))
        if alpha > 0:  # the peak on the side being swept
            self.peak_ns = max(self.peak_ns, ns)
        if not self.turned and alpha > CHECK_RAD:
            self.check.append(na)  # hold still and average: na moves by about 0.5 px here
            if len(self.check) < CHECK_FRAMES:
                return np.zeros(len(q))
            self.turned = True
            if float(np.mean(self.check[CHECK_FRAMES // 2 :])) > self.start_na:
                self.sign = -self.sign  # the wrong side: the perspective mismatch grew
                self.alpha, self.peak_ns = -alpha, 0.0
        fallen = self.turned and self.peak_ns > 2 * self.start_ns and ns < self.start_ns
        if fallen or alpha > MAX_SWEEP_RAD:
            self._end("fallen" if fallen else "far side")
            return None
        others = np.eye(len(q)) - np.outer(self.v, self.v)
        hold = -kp @ np.linalg.pinv(sim @ (sim.T @ J) @ others, rcond=1e-6) @ (sim @ (sim.T @ e))
        return np.asarray(self.sign * SWEEP_RATE * self.v + hold)

    def _end(self, reason: str) -> None:
        """End the sweep for ``reason`` (:attr:`ended`); the agent's law takes over."""
        self.phase, self.ended = "done", reason

    def step(
        self, q: FloatArray, s: FloatArray, e: FloatArray, J: FloatArray, kp: FloatArray
    ) -> FloatArray | None:
        """One frame at a static target: the sweep's command, or None for the agent's law."""
        if self.mirrored(s, e):
            self.begin(q, s, e, J)
        return self.command(q, s, e, J, kp) if self.phase == "sweep" else None


class TiltSweep(Stage):
    """The mirrored tilt's escape (module docstring) for point features and a static target:
    watches the error each frame and, once triggered, sweeps the tilt once (``flip_px``)."""

    name = "tilt sweep"

    def __init__(self, flip_px: float) -> None:
        checked = check_flip_px(flip_px)
        if checked is None:
            raise ValueError("flip_px must be a finite number > 0, got None")
        self.flip_px = checked

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> TiltFlip:
        check_points("the tilt sweep", obs["achieved_goal"].size)
        return TiltFlip(self.flip_px, ep.dt)

    def after_update(self, f: Frame, ep: ServoState, mine: TiltFlip) -> FloatArray | None:
        if f.goal_ended:  # the watch starts afresh where a joint-goal move ended
            mine.errors.clear()
            mine.na.clear()
        if f.de_dt is not None:  # the target moves this frame: no mirror to watch for
            return None
        return mine.step(f.q, f.e + f.sd, f.e, ep.estimator.J, ep.rate)
