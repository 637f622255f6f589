"""Escape from the mirrored tilt of a plate (6-DOF alignment by point features).

A plate tilted by +theta or -theta about an axis in its plane shows the same affine image
(the foreshortening is even in theta); only perspective, a projective and not an affine
deformation, tells them apart, by a few px. A Gauss-Newton law (eq. 3.39) whose tilt takes
the wrong sign on the way ends at the mirrored tilt: a local minimum of ||e|| a few px above
zero, where J^T e = 0 (eq. 3.34 without S) and it stalls. On PA10ShapeAlign6D about half the
model-free agents' failures end there (plate normal about twice the taught tilt off), and
some with the true Jacobian at every frame.

Once the error has stalled (its mean fell by less than ``STALL_RATIO`` over ``STALL_FRAMES``)
between ``flip_px`` and ``MIRROR_RATIO x flip_px``, and at least ``PERSPECTIVE_SHARE`` of it
is non-affine (what no affine map of the points explains: the mirror's perspective mismatch;
a slow but right convergence leaves mostly affine error), the agent sweeps the tilt once, from
the image and its estimate alone:

- direction: among the joint directions that move no similarity of the points (translation,
  scale, in-plane turn; the null space of ``P_sim J``, i.e. the two tilts), the one whose
  image motion the estimate sees most, recomputed every frame along the sweep;
- meanwhile the similarity part of the error (``P_sim e``) is servoed with the other joints,
  so the plate stays put in the image;
- sign: after ``CHECK_RAD`` the robot holds still and the non-affine error is averaged; if it
  grew, the sweep turns round (from the mirror, the right side undoes the perspective
  mismatch);
- end: where the non-similarity error, having risen over the frontal view, falls back below
  its start, or after ``MAX_SWEEP_RAD``; the law takes over from there.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

STALL_FRAMES = 45  # the error has stalled: its mean over the last AVERAGE_FRAMES fell by
STALL_RATIO = 0.05  # less than STALL_RATIO from its mean STALL_FRAMES earlier
AVERAGE_FRAMES = 15
PERSPECTIVE_SHARE = 0.5  # ... and at least this part of it is non-affine
SWEEP_RATE = 0.4  # joint-space speed of the sweep, rad/s
CHECK_RAD = 0.15  # the sweep's sign is checked after this much of it, held still for
CHECK_FRAMES = 12  # this many frames (the second half averaged)
MAX_SWEEP_RAD = 1.2  # the sweep ends after this much on either side
MIRROR_RATIO = 4.0  # a stall above this many flip_px is not a mirrored tilt's few px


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


def tilt_direction(sim: FloatArray, J: FloatArray) -> FloatArray:
    """Among the joint directions that move no similarity of the points (the null space of
    ``sim^T J``, ``sim`` from :func:`displacement_basis`), the unit one whose image motion
    ``J`` makes largest: the tilt whose foreshortening the estimate sees."""
    _, sv, Vt = np.linalg.svd(sim.T @ J)
    tilts = Vt[sv.size :].T  # (n, n - 4)
    return np.asarray(tilts @ np.linalg.svd(outside(sim, J @ tilts))[2][0])


@dataclass
class TiltFlip:
    """The stall watch and the sweep of one episode (module docstring)."""

    flip_px: float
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

    def stalled(self, s: FloatArray, e: FloatArray) -> bool:
        """Record the error ``e`` at features ``s``; True once its norm (the mean of the last
        ``AVERAGE_FRAMES``) is above ``flip_px``, fell by less than ``STALL_RATIO`` over the
        last ``STALL_FRAMES`` frames, and is mostly (``PERSPECTIVE_SHARE``) non-affine, as at
        the mirrored tilt."""
        error = float(np.linalg.norm(e))
        self.errors.append(error)
        self.na.append(float(np.linalg.norm(outside(displacement_basis(s, True), e))))
        if self.phase != "watch" or len(self.errors) < STALL_FRAMES + AVERAGE_FRAMES:
            return False
        now = float(np.mean(self.errors[-AVERAGE_FRAMES:]))  # the means: noise averages out
        then = float(np.mean(self.errors[-STALL_FRAMES - AVERAGE_FRAMES : -STALL_FRAMES]))
        if not self.flip_px < now < MIRROR_RATIO * self.flip_px:
            return False
        if now <= (1.0 - STALL_RATIO) * then:
            return False
        return float(np.mean(self.na[-AVERAGE_FRAMES:])) > PERSPECTIVE_SHARE * now

    def begin(self, q: FloatArray, s: FloatArray, e: FloatArray, J: FloatArray) -> None:
        """Start the sweep at encoders ``q``, features ``s``, error ``e``, estimate ``J``."""
        sim = displacement_basis(s, False)
        self.v = tilt_direction(sim, J)
        self.last_q, self.phase = q.copy(), "sweep"
        self.start_na = float(np.mean(self.na[-AVERAGE_FRAMES:]))
        self.start_ns = self.peak_ns = float(np.linalg.norm(outside(sim, e)))

    def command(
        self, q: FloatArray, s: FloatArray, e: FloatArray, J: FloatArray, kp: FloatArray
    ) -> FloatArray | None:
        """The sweep's joint velocity (``kp``: the law's n x n gain); None once it is over."""
        assert self.v is not None and self.last_q is not None
        sim, aff = displacement_basis(s, False), displacement_basis(s, True)
        self.alpha += self.sign * float(self.v @ (q - self.last_q))  # how far along the sweep
        self.last_q = q.copy()
        alpha = self.alpha
        v = tilt_direction(sim, J)
        self.v = v if float(v @ self.v) >= 0 else -v  # followed along the sweep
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
            self.phase = "done"
            return None
        others = np.eye(len(q)) - np.outer(self.v, self.v)
        hold = -kp @ np.linalg.pinv(sim @ (sim.T @ J) @ others, rcond=1e-6) @ (sim @ (sim.T @ e))
        return np.asarray(self.sign * SWEEP_RATE * self.v + hold)
