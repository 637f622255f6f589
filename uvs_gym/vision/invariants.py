"""Projective invariants of peq-points: canonical frame, cross-ratio (eq. 4.11-4.12)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

UNIT_SQUARE = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])


def _cross2(a: FloatArray, b: FloatArray) -> FloatArray:
    return np.asarray(a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0], dtype=np.float64)


def canonical_homography(points4: ArrayLike, tol: float = 1e-9) -> FloatArray:
    """Homography T_c (3, 3), t33 = 1, mapping four peq-points to the unit-square corners
    (0, 0), (0, 1), (1, 1), (1, 0) in that order (eq. 4.8, 4.11: solve D R = S).

    Raises ValueError for a wrong shape, non-finite points or three (nearly) collinear points
    (|(b - a) x (c - a)|, twice their triangle's area, at most `tol` times the largest squared
    distance of a point from the four's centroid).
    """
    p = np.asarray(points4, dtype=np.float64)
    if p.shape != (4, 2):
        raise ValueError(f"points4 must have shape (4, 2), got {p.shape}")
    if not np.all(np.isfinite(p)):
        raise ValueError("points4 must be finite")
    scale2 = float(np.max(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))
    for i in range(4):
        a, b, c = np.delete(p, i, axis=0)
        if abs(float(_cross2(b - a, c - a))) <= tol * max(scale2, 1e-300):
            raise ValueError("points4 is degenerate: three of the points are collinear")
    x, y = p[:, 0], p[:, 1]
    X, Y = UNIT_SQUARE[:, 0], UNIT_SQUARE[:, 1]
    one, zero = np.ones(4), np.zeros(4)
    D = np.block(  # eq. 4.8 with the unit-square corners as targets (eq. 4.11)
        [
            [np.column_stack([x, y, one, zero, zero, zero, -X * x, -X * y])],
            [np.column_stack([zero, zero, zero, x, y, one, -Y * x, -Y * y])],
        ]
    )
    S = np.concatenate([X, Y])
    R = np.linalg.solve(D, S)
    return np.append(R, 1.0).reshape(3, 3)


def cross_ratio(a: ArrayLike, b: ArrayLike, c: ArrayLike, d: ArrayLike, tol: float = 1e-6) -> float:
    """Cross-ratio I = |C-A| |D-B| / (|C-B| |D-A|) of four collinear points (eq. 4.12).

    Points are 2-vectors. Raises ValueError if they are not collinear (a point farther than
    `tol` times the spread from the line through the two most distant ones) or two coincide.
    """
    pts = []
    for name, v in zip("abcd", (a, b, c, d), strict=True):
        q = np.asarray(v, dtype=np.float64)
        if q.shape != (2,) or not np.all(np.isfinite(q)):
            raise ValueError(f"{name} must be a finite 2-vector, got {q!r}")
        pts.append(q)
    P = np.array(pts)
    dist = np.linalg.norm(P[:, None] - P[None], axis=-1)
    spread = float(dist.max())
    if np.any(dist[np.triu_indices(4, 1)] <= tol * spread) or spread == 0.0:
        raise ValueError("cross_ratio needs four distinct points")
    i, j = np.unravel_index(int(np.argmax(dist)), dist.shape)
    u = (P[j] - P[i]) / spread
    if np.max(np.abs(_cross2(P - P[i], np.broadcast_to(u, P.shape)))) > tol * spread:
        raise ValueError("cross_ratio needs four collinear points")
    A, B, C, Dp = P
    n = np.linalg.norm
    return float(n(C - A) * n(Dp - B) / (n(C - B) * n(Dp - A)))
