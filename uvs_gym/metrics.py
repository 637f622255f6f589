"""Performance metrics of the thesis's experiments (5.1.2, 5.2.2-5.2.3, Tables 5.1, 5.3-5.6)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

# A lap is tracked when its accuracy is below this: the thesis's trajectory tasks "were
# achieved with 10 pixels accuracy" on average (5.1.2 A; Table 5.1: 7.65-11.23 px on the
# PA10; Tables 5.5-5.6: 0.6-4.0 px at the microscope). A feature held still is off by about
# the reference's size (4r/pi = 57 px on the PA10's r = 45 px circle).
TRACKING_SUCCESS_PX = 10.0


def _norms(a: ArrayLike, name: str) -> FloatArray:
    """Per-sample norms of (T,) scalars (absolute values) or (T, d) vectors (row norms)."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim not in (1, 2):
        raise ValueError(f"{name} must have shape (T,) or (T, d), got {arr.shape}")
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return np.abs(arr) if arr.ndim == 1 else np.linalg.norm(arr, axis=1)


def accuracy_precision(errors: ArrayLike) -> tuple[float, float]:
    """(accuracy, precision) = (mean, standard deviation) of the error norms (thesis 5.1.2).

    ``errors``: (T,) error norms (absolute values are taken) or (T, d) error vectors, whose
    row norms are used. The standard deviation is the population one (ddof = 0).
    """
    n = _norms(errors, "errors")
    return float(n.mean()), float(n.std())


def settling_time(
    t: ArrayLike, y: ArrayLike, band: float = 0.03, final: ArrayLike | None = None
) -> float | None:
    """Time after which the response stays within ``band`` of its final value (thesis 5.2.2).

    The band is relative to the step size |final - y[0]| (Euclidean norms for (T, d) vector
    responses); ``final`` defaults to ``y[-1]``. Returns the absolute time t[k] of the first
    sample from which every later sample satisfies |y - final| <= band * |final - y[0]|, or
    None if the last sample is outside the band (not settled by the end of the record; only
    possible with an explicit ``final``). ``t`` must be strictly increasing.
    """
    ta = np.asarray(t, dtype=np.float64)
    ya = np.asarray(y, dtype=np.float64)
    if ta.ndim != 1 or len(ta) == 0 or not np.isfinite(ta).all():
        raise ValueError(f"t must be a finite, non-empty (T,) array, got shape {ta.shape}")
    if (np.diff(ta) <= 0.0).any():
        raise ValueError("t must be strictly increasing")
    if ya.ndim not in (1, 2) or len(ya) != len(ta) or not np.isfinite(ya).all():
        raise ValueError(
            f"y must be finite with shape ({len(ta)},) or ({len(ta)}, d), got {ya.shape}"
        )
    if not 0.0 < band < 1.0:
        raise ValueError(f"band must be in (0, 1), got {band}")
    f = ya[-1] if final is None else np.asarray(final, dtype=np.float64)
    if f.shape != ya.shape[1:] or not np.isfinite(f).all():
        raise ValueError(f"final must be finite with shape {ya.shape[1:]}, got {f.shape}")
    dev = _norms(ya - f, "y - final")
    step = float(np.linalg.norm(f - ya[0]))
    if step == 0.0:
        raise ValueError("the step |final - y[0]| is zero: settling time is undefined")
    outside = np.flatnonzero(dev > band * step)  # never empty: y[0] is a whole step away
    k = int(outside[-1]) + 1
    return float(ta[k]) if k < len(ta) else None


def tracking_success(
    errors_px: ArrayLike,
    on_path: ArrayLike | None,
    completed: bool,
    bound_px: float = TRACKING_SUCCESS_PX,
) -> bool:
    """Whether a trajectory episode succeeded: its lap ``completed`` with the feature in
    view, and its accuracy (the mean tracking error norm over the lap's frames, thesis
    5.1.2) below ``bound_px``. The one definition of trajectory success in the project.

    ``errors_px``: (T,) tracking errors, px; ``on_path``: (T,) True on the frames of the lap
    (None: all frames). A non-finite error on the lap (the feature lost) is no success.
    """
    e = np.asarray(errors_px, dtype=np.float64)
    if e.ndim != 1 or e.size == 0:
        raise ValueError(f"errors_px must be a non-empty (T,) array, got shape {e.shape}")
    frames = np.ones(len(e), bool) if on_path is None else np.asarray(on_path, dtype=bool)
    if frames.shape != e.shape:
        raise ValueError(f"on_path must have the shape of errors_px {e.shape}, got {frames.shape}")
    if not (np.isfinite(bound_px) and bound_px > 0):
        raise ValueError(f"bound_px must be a positive number, got {bound_px}")
    lap = e[frames]
    if not completed or lap.size == 0 or not np.isfinite(lap).all():
        return False
    return bool(accuracy_precision(lap)[0] < bound_px)
