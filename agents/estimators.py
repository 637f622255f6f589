"""Online estimators of the composite image-joint Jacobian J = de/dtheta (thesis 3.2.3).

All three share one API: ``reset(J0, P0=None)``, ``update(dq, de, de_dt=None, dt=None) -> J``
with ``dq = h_theta = theta_k - theta_{k-1}``, ``de = Delta e = e_k - e_{k-1}``, ``de_dt`` the
dynamic term of eq. 3.56 (``-(s*_k - s*_{k-1}) / h_t`` for a moving target, None for a static
one) and ``dt = h_t``; property ``J`` (m x n). Each update removes the target's motion first,
``y = Delta e - (de/dt) h_t``, then corrects J with the innovation ``y - J h_theta``.

Guards a real robot needs (the same in all three, thresholds are constructor arguments):

- *no excitation*: no update when ``||h_theta|| < min_step`` (the joints barely moved: the
  feature change is then pixel noise, and RLS's covariance would wind up; default 1e-6 in the
  axes' units, the factory sets a per-robot value). Such a step is not thrown away but
  accumulated: the next update uses ``h_theta`` and ``Delta e - (de/dt) h_t`` summed since the
  last update, which telescope to ``theta_k - theta_j`` and ``e_k - e_j + (s*_k - s*_j)``: the
  secant over the longer baseline, whose pixel noise does not grow with its length;
- *bad data*: an update that would give a NaN/inf Jacobian or covariance is rejected;
- *conditioning*: an updated J whose condition number exceeds ``max_cond`` (default 1e6) is
  rejected and the last good estimate (and covariance) kept;
- *covariance* (RLS, Kalman): symmetrised after every update, eigenvalues clipped into
  ``[p_max * 1e-12, p_max]`` (``p_max`` default ``1e3 x`` the largest eigenvalue of P0), so it
  stays symmetric, bounded and positive definite; a non-finite one is reset to P0.

``guards=False`` turns the excitation, conditioning and covariance guards off: every update is
the equation as printed (the thesis-literal agents, ``agents.factory.THESIS_KEEPS``); only an
update that would make J non-finite is still rejected (a NaN would end the episode).
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

MIN_STEP = 1e-6  # ||h_theta|| below this: no update (axis units, e.g. rad)
MAX_COND = 1e6  # condition number of J above this: keep the last good estimate
P_MAX_RATIO = 1e3  # covariance eigenvalues are kept <= P_MAX_RATIO * max eig(P0)
P_MIN_RATIO = 1e-12  # ... and >= P_MIN_RATIO * p_max
BROYDEN_NOISE = 20.0  # Broyden's step is halved where ||J h||^2 = BROYDEN_NOISE x noise^2
KALMAN_R = 0.08  # Kalman's measurement variance (px^2) until matched: 0.2 px noise
KALMAN_DRIFT = 0.01  # Kalman's matched random walk: 1 % of rms(J0) per frame


def _finite(name: str, a: ArrayLike, shape: tuple[int, ...] | None = None) -> FloatArray:
    arr = np.array(a, dtype=np.float64)
    if shape is not None and arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _positive(name: str, value: float) -> float:
    if isinstance(value, bool) or not np.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def condition_number(J: FloatArray) -> float:
    """2-norm condition number of J (inf for a rank-deficient or zero J)."""
    sv = np.linalg.svd(J, compute_uv=False)
    return float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")


def probe_jacobian(dq: ArrayLike, ds: ArrayLike) -> FloatArray:
    """Initial Jacobian from probing moves (thesis 5.2.1): ``J0 = DS DQ^+``.

    ``dq`` (k, n) are the encoder changes of k >= n probe moves (each axis moved in turn),
    ``ds`` (k, m) the feature changes they caused; J0 (m, n) is their least-squares fit
    ``ds_i ~ J0 dq_i`` (numpy.linalg.lstsq), exact ``ds_i / dq_i`` column by column when each
    probe moved one axis only.
    """
    q = _finite("dq", dq)
    s = _finite("ds", ds)
    if q.ndim != 2 or s.ndim != 2 or q.shape[0] != s.shape[0]:
        raise ValueError(f"dq (k, n) and ds (k, m) must have the same k, got {q.shape}, {s.shape}")
    sol, *_ = np.linalg.lstsq(q, s, rcond=None)  # DQ J0^T = DS
    return np.asarray(sol.T)


def probe_covariance(dq: ArrayLike, floor: float = 1e-12) -> FloatArray:
    """RLS covariance after the probe data: ``P0 = (DQ^T DQ)^-1`` (eq. 3.55 with lambda = 1),
    regularised by ``floor`` x trace so it is always positive definite."""
    q = _finite("dq", dq)
    G = q.T @ q
    G = G + floor * max(float(np.trace(G)), 1e-300) * np.eye(G.shape[0])
    P = np.linalg.inv(G)
    return 0.5 * (P + P.T)


class JacobianEstimator(ABC):
    """Shared state and guards of the Jacobian estimators (see the module docstring)."""

    def __init__(
        self,
        min_step: float = MIN_STEP,
        max_cond: float = MAX_COND,
        p_max: float | None = None,
        guards: bool = True,
    ) -> None:
        if not isinstance(guards, bool | np.bool_):
            raise ValueError(f"guards must be True or False, got {guards!r}")
        self.guards = bool(guards)
        self.min_step = _positive("min_step", min_step)
        self.max_cond = _positive("max_cond", max_cond)
        self.p_max = None if p_max is None else _positive("p_max", p_max)
        self._J: FloatArray | None = None
        self._P: FloatArray | None = None
        self._P0: FloatArray | None = None
        self._pending: tuple[FloatArray, FloatArray] | None = None  # accumulated (h, y)
        self.n_updates = 0  # accepted updates since reset
        self.n_rejected = 0  # updates refused by a guard (other than "no excitation")

    @property
    def J(self) -> FloatArray:
        """The current estimate (m x n), a copy."""
        if self._J is None:
            raise RuntimeError("call reset(J0) before using the estimate")
        return self._J.copy()

    @property
    def P(self) -> FloatArray | None:
        """The covariance (n x n) for RLS and Kalman, None for Broyden; a copy."""
        return None if self._P is None else self._P.copy()

    def _default_P0(self, n: int) -> FloatArray | None:
        return None

    def reset(self, J0: ArrayLike, P0: ArrayLike | None = None) -> None:
        """Start from the estimate J0 (m x n) and, for RLS / Kalman, covariance P0 (n x n)."""
        J = _finite("J0", J0)
        if J.ndim != 2 or J.size == 0:
            raise ValueError(f"J0 must be a non-empty m x n matrix, got shape {J.shape}")
        n = J.shape[1]
        P = self._default_P0(n) if P0 is None else _finite("P0", P0, (n, n))
        if P is not None:
            P = 0.5 * (P + P.T)
            if np.linalg.eigvalsh(P)[0] <= 0:
                raise ValueError("P0 must be symmetric positive definite")
        self._J, self._P0 = J, P
        self._P = None if P is None else self._bounded(P.copy())
        self._pending = None
        self.n_updates = self.n_rejected = 0

    def match_noise(self, sigma_px: float) -> None:  # noqa: B027 (an optional hook)
        """Adapt to the measured pixel noise per feature coordinate (the agents call it after
        probing); RLS needs nothing (its guard is ``min_step``)."""

    def start(self, J0: ArrayLike, probe_cov: ArrayLike | None) -> None:
        """Start from a probe's J0 and the covariance of its moves, ``(DQ^T DQ)^-1`` (None when
        the probe did not move): RLS takes it as P0 (eq. 3.55 with lambda = 1), so its gain is
        right on any scale; Broyden needs none."""
        self.reset(J0, None)

    def restart(self) -> None:
        """A discontinuity of the sensor (e.g. a zoom change): re-adapt from the current J.

        The step accumulated since the last update is dropped (its ``Delta e`` spans the jump)
        and the covariance is reset to P0, so RLS and Kalman weigh the next updates as at the
        episode start and forget the old optics within a few moves (Broyden has no memory
        beyond J and needs nothing else). J itself is kept: it is the best guess until then.
        """
        if self._J is None:
            raise RuntimeError("call reset(J0) before restart()")
        self._pending = None
        if self._P0 is not None:
            self._P = self._bounded(self._P0.copy())

    def transport(self, T: ArrayLike) -> None:
        """Carry the estimate to other features: ``J <- T J`` (T m x m, finite; e.g.
        ``agents.planar.homography_transport`` when the points move). The covariance lives
        in the axes' space and is kept, as is a pending step (its ``Delta e`` is measured)."""
        if self._J is None:
            raise RuntimeError("call reset(J0) before transport()")
        m = self._J.shape[0]
        self._J = _finite("T", T, (m, m)) @ self._J

    def _bounded(self, P: FloatArray) -> FloatArray:
        """Symmetric, eigenvalues clipped into [p_min, p_max] (positive definite, bounded);
        ``P`` itself without the guards."""
        assert self._P0 is not None
        if not self.guards:
            return P
        p_max = self.p_max or P_MAX_RATIO * float(np.linalg.eigvalsh(self._P0)[-1])
        w, V = np.linalg.eigh(0.5 * (P + P.T))
        w = np.clip(w, P_MIN_RATIO * p_max, p_max)
        B = (V * w) @ V.T
        return np.asarray(0.5 * (B + B.T))

    def update(
        self,
        dq: ArrayLike,
        de: ArrayLike,
        de_dt: ArrayLike | None = None,
        dt: float | None = None,
    ) -> FloatArray:
        """One estimation step (the subclass's equation); returns the current J.

        ``dq`` (n,), ``de`` (m,) and ``de_dt`` (m,) must be finite (ValueError otherwise);
        ``de_dt`` needs ``dt`` (h_t, s).
        """
        h, y = self._secant(dq, de, de_dt, dt)
        assert self._J is not None  # _secant raised otherwise
        if self._pending is not None:  # steps too small to use on their own, accumulated
            h, y = h + self._pending[0], y + self._pending[1]
            self._pending = None
        if self.guards and float(np.linalg.norm(h)) < self.min_step:
            self._pending = (h, y)  # the joints barely moved: hold, keep the secant
            return self.J
        with np.errstate(all="ignore"):  # overflow is caught below: the update is rejected
            J, P = self._step(self._J, self._P, h, y)
        if P is not None:
            if not np.all(np.isfinite(P)):
                P = self._P0.copy() if self._P0 is not None else None
            if P is not None:
                P = self._bounded(P)
        ill = self.guards and condition_number(J) > self.max_cond
        if not np.all(np.isfinite(J)) or ill:
            self.n_rejected += 1  # keep the last good estimate and its covariance
            return self.J
        self._J, self._P = J, P
        self.n_updates += 1
        return self.J

    def _secant(
        self, dq: ArrayLike, de: ArrayLike, de_dt: ArrayLike | None, dt: float | None
    ) -> tuple[FloatArray, FloatArray]:
        """``(h, y)``: ``h = dq`` and ``y = Delta e - (de/dt) h_t``, checked (``update``)."""
        if self._J is None:
            raise RuntimeError("call reset(J0) before update()")
        m, n = self._J.shape
        h = _finite("dq", dq, (n,))
        y = _finite("de", de, (m,))
        if de_dt is not None:
            if dt is None:
                raise ValueError("de_dt needs dt (h_t)")
            y = y - _finite("de_dt", de_dt, (m,)) * _positive("dt", dt)  # Delta e - de/dt h_t
        return h, y

    @abstractmethod
    def _step(
        self, J: FloatArray, P: FloatArray | None, h: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray | None]:
        """(J_k, P_k) from (J_{k-1}, P_{k-1}), h = h_theta and y = Delta e - (de/dt) h_t."""


class RLSEstimator(JacobianEstimator):
    """Exponentially weighted recursive least squares (thesis eq. 3.51-3.55, Piepmeier).

    ``J_k`` minimises ``sum_i lambda^(k-i) ||y_i - J h_i||^2`` (plus the prior P0^-1 term),
    i.e. the affine-model change of eq. 3.51-3.53.

    Args:
        forgetting: lambda in (0, 1]; 0.96 on the PA10 (thesis 5.1.1), closer to 1 = longer
            memory.
        p0: P0 = p0 I when ``reset`` gets no P0 (units: 1 / axis unit^2, so p0 ~ 1 / step^2).
        min_step, max_cond, p_max: guards (module docstring).
        guards: False = eq. 3.54-3.55 as printed, every update taken (module docstring).
    """

    def __init__(
        self,
        forgetting: float = 0.96,
        p0: float = 1e4,
        min_step: float = MIN_STEP,
        max_cond: float = MAX_COND,
        p_max: float | None = None,
        guards: bool = True,
    ) -> None:
        super().__init__(min_step, max_cond, p_max, guards)
        if not (0.0 < forgetting <= 1.0):
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting!r}")
        self.forgetting = float(forgetting)
        self.p0 = _positive("p0", p0)

    def _default_P0(self, n: int) -> FloatArray:
        return self.p0 * np.eye(n)

    def start(self, J0: ArrayLike, probe_cov: ArrayLike | None) -> None:
        self.reset(J0, probe_cov)

    def _step(
        self, J: FloatArray, P: FloatArray | None, h: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        assert P is not None
        lam = self.forgetting
        Ph = P @ h
        denom = lam + h @ Ph  # lambda + h^T P h (eq. 3.54-3.55)
        innovation = y - J @ h  # Delta e - J h_theta - de/dt h_t (eq. 3.54)
        J_new = J + np.outer(innovation, Ph) / denom  # eq. 3.54
        P_new = (P - np.outer(Ph, Ph) / denom) / lam  # eq. 3.55
        return J_new, P_new


class BroydenEstimator(JacobianEstimator):
    """Dynamic Broyden update (thesis eq. 3.50, Jagersand / Piepmeier).

    ``J_k = J_{k-1} + alpha (Delta e - J_{k-1} h_theta - de/dt h_t) h_theta^T / h_theta^T h_theta``;
    with ``alpha = 1`` (the thesis) the secant equation eq. 3.47 holds after each update.
    ``alpha`` in (0, 1] relaxes the step against pixel noise. Once the noise of a feature
    difference n is known (:meth:`match_noise`), each step is relaxed by its signal-to-noise
    ratio, ``alpha_k = alpha ||J h||^2 / (||J h||^2 + BROYDEN_NOISE n^2)``: a secant as large
    as its noise is taken at a fraction, a large one in full (eq. 3.50 as the noise vanishes).

    Args:
        alpha: step size in (0, 1]; 1 = eq. 3.50 exactly.
        min_step, max_cond: guards (module docstring). Broyden divides by ``||h_theta||^2``,
            so ``min_step`` should be above the noise level of the motion.
    """

    def __init__(
        self,
        alpha: float = 1.0,
        min_step: float = MIN_STEP,
        max_cond: float = MAX_COND,
    ) -> None:
        super().__init__(min_step, max_cond, None)
        if not (0.0 < alpha <= 1.0):
            raise ValueError(f"alpha must be in (0, 1], got {alpha!r}")
        self.alpha = float(alpha)
        self.sigma_px = 0.0  # the pixel noise per coordinate (match_noise)

    def match_noise(self, sigma_px: float) -> None:
        self.sigma_px = float(sigma_px)

    def _step(
        self, J: FloatArray, P: FloatArray | None, h: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, None]:
        innovation = y - J @ h  # Delta e - J_{k-1} h_theta - de/dt h_t (eq. 3.50)
        motion = float(np.sum((J @ h) ** 2))  # ||J h||^2
        noise = 2 * len(y) * self.sigma_px**2  # ||noise of a feature difference||^2
        alpha = self.alpha * motion / (motion + BROYDEN_NOISE * noise + 1e-300)
        return J + alpha * np.outer(innovation, h) / (h @ h), None  # eq. 3.50


class KalmanEstimator(JacobianEstimator):
    """Kalman filter on the Jacobian's elements (Qian & Su; thesis 1.2).

    State x = vec(J) (row-major, m n elements), random walk ``x_k = x_{k-1} + w``,
    ``w ~ N(0, q I)``; measurement ``y = Delta e - de/dt h_t = C_k x + v`` with
    ``C_k = I_m (x) h_theta^T`` and ``v ~ N(0, r I_m)``. With these isotropic noises the state
    covariance stays ``I_m (x) P`` (every row of J has the same n x n covariance P), so the
    filter is carried exactly by P:

        P^- = P + q I                                  (predict)
        K = P^- h / (h^T P^- h + r)                    (gain)
        J <- J + (y - J h) K^T,  P <- P^- - K h^T P^-  (correct)

    Matched to the probe (:meth:`start`, :meth:`match_noise`, the defaults): r = 2 sigma^2
    from the measured pixel noise sigma; P0 = r (DQ^T DQ)^-1, the covariance of the probe's
    least-squares J0 under that noise; q = (KALMAN_DRIFT x rms(J0))^2, a random walk of 1 %
    of the Jacobian's size per frame. So the filter has the same units and gains on the arm
    (J ~ 1e2 px/rad) as on the stage (J ~ 1e5 px/m).

    Args:
        q: process-noise variance per Jacobian element per step ((px / axis unit)^2); None:
            matched to J0 (1.0 until then).
        r: measurement-noise variance per feature difference (px^2); 2 x 0.2^2 for
            0.2 px noise on both frames; None: matched to the measured noise (0.08 until then).
        p0: P0 = p0 I when ``reset`` gets no P0.
        min_step, max_cond, p_max: guards (module docstring).
    """

    def __init__(
        self,
        q: float | None = None,
        r: float | None = None,
        p0: float = 1e4,
        min_step: float = MIN_STEP,
        max_cond: float = MAX_COND,
        p_max: float | None = None,
    ) -> None:
        super().__init__(min_step, max_cond, p_max)
        self.match_q, self.match_r = q is None, r is None
        self.q = 1.0 if q is None else _positive("q", q)
        self.r = KALMAN_R if r is None else _positive("r", r)
        self.p0 = _positive("p0", p0)

    def match_noise(self, sigma_px: float) -> None:
        if self.match_r and sigma_px > 0:
            self.r = 2.0 * float(sigma_px) ** 2  # the variance of a difference of two frames

    def start(self, J0: ArrayLike, probe_cov: ArrayLike | None) -> None:
        J = _finite("J0", J0)
        if self.match_q:
            self.q = max(float(KALMAN_DRIFT * np.sqrt(np.mean(J**2))) ** 2, 1e-300)
        self.reset(J, None if probe_cov is None else self.r * np.asarray(probe_cov))

    def _default_P0(self, n: int) -> FloatArray:
        return self.p0 * np.eye(n)

    def _step(
        self, J: FloatArray, P: FloatArray | None, h: FloatArray, y: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        assert P is not None
        P_pred = P + self.q * np.eye(len(h))  # P^- = P + Q
        Ph = P_pred @ h
        K = Ph / (h @ Ph + self.r)  # Kalman gain (same for every row of J)
        J_new = J + np.outer(y - J @ h, K)  # x <- x + K (y - C x)
        P_new = P_pred - np.outer(K, Ph)  # P <- (I - K C) P^-
        return J_new, P_new
