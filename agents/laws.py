"""The model-free control laws of thesis 3.2.2, on the estimate J and what the pipeline's
stages left in the frame (``agents.pipeline.Frame``: e, s*, de/dt).

Both output joint VELOCITIES (the env's action, axis units / s). The thesis's gains are rates
per second: eq. 3.39 is written for ``u = theta_dot`` and eq. 3.42 for ``u_k`` with the camera
period T in the model eq. 3.40, so no division by T is applied (a per-frame reading of
``Kp = 4`` at 1X, thesis Table 5.3, would overshoot by 3x each frame).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from agents.pipeline import Frame

FloatArray = NDArray[np.float64]

RCOND = 1e-6  # pseudo-inverse: singular values below RCOND x the largest count as zero


def weight(name: str, w: ArrayLike, size: int) -> FloatArray:
    """A scalar, diagonal (size,) or full (size, size) weight as a (size, size) matrix."""
    a = np.asarray(w, dtype=np.float64)
    if a.ndim == 0:
        a = a * np.eye(size)
    elif a.ndim == 1 and a.shape == (size,):
        a = np.diag(a)
    if a.shape != (size, size) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite scalar, ({size},) or ({size}, {size})")
    return a


def check_weight(name: str, w: ArrayLike, allow_zero: bool = False) -> ArrayLike:
    """``w`` as given if it is a real, finite scalar, vector (a diagonal) or matrix whose
    scalar or diagonal entries are > 0 (>= 0 with ``allow_zero``); a full matrix is taken as
    given. ValueError naming ``name`` otherwise (a string or a bool is not a weight)."""
    try:
        a = np.asarray(w)
    except ValueError:  # a ragged nesting
        a = np.asarray(None)
    if a.dtype.kind not in "iuf" or a.ndim > 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite scalar, vector or matrix, got {w!r}")
    if a.ndim < 2 and (np.any(a < 0) or (np.any(a == 0) and not allow_zero)):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {w!r}")
    return w


class Law(Protocol):
    """A control law: the joint velocity for the estimate ``J`` and the frame ``f``."""

    def command(self, J: FloatArray, f: Frame) -> FloatArray: ...

    def rate(self, n: int) -> FloatArray:
        """The law's joint-space rate (n x n) for moves that are not the law's own (a joint
        goal, the tilt sweep's hold)."""
        ...


class GaussNewtonLaw:
    """Dynamic Gauss-Newton, thesis eq. 3.39:

        u_{k+1} = theta_dot = -Kp J_k^+ (e_k + (de_k/dt) h_t)

    ``J_k^+`` is numpy.linalg.pinv of the estimate; ``de/dt`` the dynamic term of eq. 3.56.
    ``kp`` is a rate in 1/s (scalar, diagonal or n x n), the thesis's Kp (0.6 on the PA10,
    thesis 5.1.1).

    ``feedforward``: how the dynamic term enters. False is eq. 3.39 literally: the error
    predicted one camera period ahead, scaled by Kp like the error, so with Kp in 1/s only
    ``Kp h_t`` (2 % on the PA10) of the target's velocity is fed forward and a P loop lags a
    moving target by about ``v / Kp`` (30 px/s / 0.6/s = 50 px). True predicts the error over
    the loop's own time constant 1/Kp instead of h_t (eq. 3.38 divided by h_t, the
    continuous-time form of the dynamic Newton step):

        theta_dot = -J_k^+ (Kp e_k + de_k/dt)

    i.e. the full target velocity fed forward; the two agree for a static target.
    """

    def __init__(self, kp: ArrayLike = 0.6, feedforward: bool = False, rcond: float = RCOND):
        self.kp = check_weight("kp", kp)
        if not isinstance(feedforward, bool | np.bool_):
            raise ValueError(f"feedforward must be True or False, got {feedforward!r}")
        self.feedforward = bool(feedforward)
        self.rcond = float(rcond)

    def rate(self, n: int) -> FloatArray:
        return weight("kp", self.kp, n)

    def command(self, J: FloatArray, f: Frame) -> FloatArray:
        Kp = weight("kp", self.kp, J.shape[1])
        J_pinv = np.linalg.pinv(J, rcond=self.rcond)
        if f.de_dt is None:
            return -Kp @ J_pinv @ f.e  # eq. 3.39, static target
        if self.feedforward:
            return -Kp @ J_pinv @ f.e - J_pinv @ f.de_dt  # -J^+ (Kp e_k + de_k/dt)
        return -Kp @ J_pinv @ (f.e + f.de_dt * f.dt)  # eq. 3.39: -Kp J^+ (e_k + de/dt h_t)


class OptimalLaw:
    """Optimal control, thesis eq. 3.42 (minimises eq. 3.41 on the model eq. 3.40):

        u_k = -(T J^T Q T J + L)^-1 T J^T Q (s_k - s*_{k+1})

    with T the camera period and s*_{k+1} = 2 s*_k - s*_{k-1} the linearly predicted next
    target (s*_k for a static one). ``q`` (m x m) weighs the squared pixel error, ``l``
    (n x n) the squared velocity (u^T L u); each a scalar, a diagonal (vector) or a full
    matrix. ``weigh_feedforward``: L weighs ``u - u_ff``, ``u_ff = -J^+ de/dt``, so the
    velocity penalty does not fight the target's motion (with the predictor); False: eq.
    3.41 as printed, L on u itself.
    """

    def __init__(
        self,
        q: ArrayLike = 1.0,
        l: ArrayLike = 1.0,  # noqa: E741  (the thesis's L, eq. 3.41-3.42)
        weigh_feedforward: bool = True,
        rcond: float = RCOND,
    ) -> None:
        self.q = check_weight("q", q)
        self.l = check_weight("l", l, allow_zero=True)
        self.weigh_feedforward = bool(weigh_feedforward)
        self.rcond = float(rcond)

    def rate(self, n: int) -> FloatArray:
        return np.eye(n)  # 1/s: the law has no rate of its own

    def command(self, J: FloatArray, f: Frame) -> FloatArray:
        T = f.dt
        m, n = J.shape
        Q, L = weight("q", self.q, m), weight("l", self.l, n)
        de_dt = f.de_dt
        sd_next = f.sd if de_dt is None else f.sd - de_dt * T  # s*_{k+1} = 2 s*_k - s*_{k-1}
        s = f.e + f.sd
        A = T * J.T @ Q @ (T * J) + L  # T J^T Q T J + L (eq. 3.42)
        b = T * J.T @ Q @ (sd_next - s)  # -T J^T Q (s_k - s*_{k+1})
        if self.weigh_feedforward and de_dt is not None:
            b = b + L @ np.linalg.pinv(J, rcond=self.rcond) @ -de_dt
        u = np.linalg.lstsq(A, b, rcond=self.rcond)[0]
        return np.asarray(u, dtype=np.float64)  # eq. 3.42
