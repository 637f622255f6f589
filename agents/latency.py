"""The loop delay measured from the probe's moves (``agents.probing``).

The encoders are read at the frame they are sent; the features show the robot as it was d
frames earlier (d: the camera's latency). The servo's own lag is in both (a command sent at
frame k moves the encoders and, with no latency, the features from frame k + 1 on: measured
on every ID), so the delay is the shift that lines the features up with the encoders,
whatever the servo does:

    s_k = c + G (theta_{k-d} - theta_0) + noise,

fitted by least squares for every candidate d = 0 .. MAX_DELAY (c and G free: a feature
offset and the probe's Jacobian; the columns are the axes the probe drove) over the valid
frames of the whole probe, from LEAD_FRAMES still frames before its first move to its last
read: every axis's moves start and stop there, and each start and stop dates the response
(or up to the frame before the desired features first change: a zoom change moves the
features with no motion of the robot, and the goal changes with it).
The best fit gives the delay when it explains the motion (R^2 >= MIN_FIT) and, where a delay
was told, beats the told one by a log-likelihood ratio ``N log(RSS_told / RSS_best) >
DELAY_LR`` (N fitted values, Gaussian noise of unknown variance); otherwise the told delay
stands (and with nothing told and nothing explained, none is measured).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MAX_DELAY = 10  # the longest delay fitted, frames (a third of a second at 30 Hz)
LEAD_FRAMES = 2  # still frames before the first move the fit reads (where the features rest)
MIN_FIT = 0.8  # the best delay must explain this share of the features' variance
DELAY_LR = 20.0  # ... and beat the told delay by this log-likelihood ratio
RSS_FLOOR_PX = 1e-3  # px per value added to every RSS: noise-free fits are not compared at 0


class LatencyWarning(UserWarning):
    """The loop delay the probe measured is not the one the agent was told."""


@dataclass
class DelayFit:
    """One fit: the delay it gives (None: inconclusive) and the figures behind it."""

    delay: int | None
    best: int  # the candidate with the least residual
    rss: FloatArray  # residual sum of squares per candidate delay 0, 1, ..., px^2
    r2: float  # the share of the features' variance the best candidate explains
    lr: float  # N log(RSS_told / RSS_best) (0 without a told delay)


def _design(q: FloatArray, frames: NDArray[np.int_], delay: int) -> tuple[FloatArray, FloatArray]:
    """The fit's design for ``delay``: a column of ones and the encoder change of each axis
    that moved, ``delay`` frames before ``frames``, scaled to at most 1 (the fit's
    conditioning); and each axis's scale (0: did not move, no column)."""
    x = q[np.maximum(frames - delay, 0)] - q[0]
    moved = np.abs(x).max(axis=0)
    return np.hstack([np.ones((len(frames), 1)), x[:, moved > 0] / moved[moved > 0]]), moved


def _lstsq(
    q: FloatArray, s: FloatArray, frames: NDArray[np.int_], delay: int
) -> tuple[FloatArray, FloatArray, float]:
    """The fit at ``delay``: its coefficients (offset row first, then one row per axis that
    moved, in scaled units), each axis's scale, and the residual sum of squares, px^2."""
    design, moved = _design(q, frames, delay)
    coef = np.asarray(np.linalg.lstsq(design, s, rcond=None)[0], dtype=np.float64)
    return coef, moved, float(np.sum((s - design @ coef) ** 2))


def _checked(q: FloatArray, s: FloatArray, frames: NDArray[np.int_]) -> None:
    if len(s) != len(frames) or len(frames) == 0 or q.ndim != 2 or len(q) <= frames.max():
        raise ValueError(
            "the delay fit needs one feature row per frame and the encoders up to the last: "
            f"q {q.shape}, s {s.shape}, frames {frames}"
        )


def fit_delay(q: FloatArray, s: FloatArray, frames: NDArray[np.int_], told: int | None) -> DelayFit:
    """The delay that lines the features ``s`` (one row per valid frame, at the frame numbers
    ``frames``) up with the encoders ``q`` (one row per frame from frame 0, one column per
    axis the probe drove; earlier frames show frame 0), judged against the ``told`` delay
    (module docstring)."""
    _checked(q, s, frames)
    floor = s.size * RSS_FLOOR_PX**2
    rss = np.empty(max(MAX_DELAY, told or 0) + 1)
    for d in range(len(rss)):
        rss[d] = _lstsq(q, s, frames, d)[2] + floor
    best = int(np.argmin(rss))
    r2 = 1.0 - rss[best] / (float(np.sum((s - s.mean(axis=0)) ** 2)) + floor)
    lr = 0.0 if told is None else s.size * float(np.log(rss[told] / rss[best]))
    if r2 < MIN_FIT:
        return DelayFit(None, best, rss, r2, lr)
    if told is not None and lr <= DELAY_LR:
        return DelayFit(told, best, rss, r2, lr)
    return DelayFit(best, best, rss, r2, lr)


def fit_jacobian(q: FloatArray, s: FloatArray, frames: NDArray[np.int_], delay: int) -> FloatArray:
    """G of the fit at ``delay`` (arguments as :func:`fit_delay`): the least-squares Jacobian
    of every frame, (m, columns of ``q``), zero for an axis that never moved."""
    _checked(q, s, frames)
    coef, moved, _ = _lstsq(q, s, frames, delay)
    G = np.zeros((s.shape[1], q.shape[1]))
    G[:, moved > 0] = (coef[1:] / moved[moved > 0, None]).T
    return G


def fit_noise(q: FloatArray, s: FloatArray, frames: NDArray[np.int_], delay: int) -> float:
    """The pixel noise per coordinate the fit at ``delay`` leaves (arguments as
    :func:`fit_delay`): sqrt(RSS / (m (N - 1 - k))), N frames, m features, k axes that moved
    (0 without residual degrees of freedom)."""
    _checked(q, s, frames)
    _, moved, rss = _lstsq(q, s, frames, delay)
    dof = s.shape[1] * (len(frames) - 1 - int(np.count_nonzero(moved)))
    return float(np.sqrt(rss / dof)) if dof > 0 else 0.0


@dataclass
class DelayMeter:
    """The probe's frames, kept for the fit: call :meth:`observe` every frame, :meth:`moving`
    on each frame the probe drives an axis, and :meth:`decide` once, after its last read."""

    told: int | None = None  # the delay the agent was told (None: nothing)
    q: list[FloatArray] = field(default_factory=list)  # encoders of every frame
    s: list[FloatArray] = field(default_factory=list)  # features of every frame (held)
    shows: list[int] = field(default_factory=list)  # the valid frame each frame's features are
    axes: list[int] = field(default_factory=list)  # the axes driven, in order
    first_move: int | None = None  # the frame of the probe's first command
    goal: FloatArray | None = None  # the desired features at the first frame
    goal_changed: int | None = None  # the first frame they differ from those
    fit: DelayFit | None = None  # the fit, once decided

    @property
    def frame(self) -> int:
        """The current frame (0 at the episode's start)."""
        return len(self.q) - 1

    def observe(
        self, q: FloatArray, s: FloatArray, valid: bool, sd: FloatArray | None = None
    ) -> None:
        """This frame's encoders, features (an invalid frame holds the last valid ones) and
        desired features (None: not known)."""
        self.q.append(q.copy())
        self.s.append(s.copy())
        self.shows.append(self.frame if valid or not self.shows else self.shows[-1])
        if sd is None or self.goal_changed is not None:
            return
        if self.goal is None:
            self.goal = sd.copy()
        elif np.any(sd != self.goal):
            self.goal_changed = self.frame

    def moving(self, axis: int) -> None:
        """The probe drives ``axis`` this frame."""
        if self.first_move is None:
            self.first_move = self.frame
        if axis not in self.axes:
            self.axes.append(axis)

    def _frames(self) -> NDArray[np.int_]:
        """The valid frames the fits read (module docstring)."""
        assert self.first_move is not None
        lead = self.first_move - LEAD_FRAMES
        end = len(self.shows) if self.goal_changed is None else self.goal_changed
        return np.array([k for k, shown in enumerate(self.shows[:end]) if k == shown >= lead])

    def decide(self) -> int | None:
        """The delay fitted on the frames so far (module docstring); None: inconclusive."""
        if self.first_move is None or len(self._frames()) < 2:
            return None
        frames = self._frames()
        q = np.array(self.q)[:, self.axes]  # coupled motion of the other joints: no regressor
        self.fit = fit_delay(q, np.array(self.s)[frames], frames, self.told)
        return self.fit.delay

    def jacobian(self, delay: int) -> FloatArray:
        """(m, n) the least-squares Jacobian of the frames so far at ``delay``, on the axes
        driven (zero columns for the others)."""
        frames = self._frames()
        q = np.array(self.q)
        J = np.zeros((q.shape[1], len(self.s[0]))).T
        J[:, self.axes] = fit_jacobian(q[:, self.axes], np.array(self.s)[frames], frames, delay)
        return J

    def noise(self, delay: int) -> float:
        """The pixel noise per coordinate the fit of the frames so far leaves at ``delay``
        (:func:`fit_noise`, on the axes driven)."""
        frames = self._frames()
        q = np.array(self.q)[:, self.axes]
        return fit_noise(q, np.array(self.s)[frames], frames, delay)

    def pair(self, start: int, end: int, delay: int) -> tuple[FloatArray, FloatArray]:
        """(encoder change, feature change) between the features seen at frames ``start`` and
        ``end``, the encoders taken ``delay`` frames before the frames those features show."""
        before, after = (max(self.shows[k] - delay, 0) for k in (start, end))
        return self.q[after] - self.q[before], self.s[end] - self.s[start]
