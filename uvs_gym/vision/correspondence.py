"""Correspondence of bitangent points through the canonical frame (thesis 4.3.1-4.3.2).

Bitangent tangent points are peq-points (projectively equivalent points): a homography maps
the tangent points of a shape's outline to those of its image (thesis 4.2.1). Mapping four of
them to the unit-square corners (the canonical frame, eq. 4.10-4.11) removes the homography,
so the remaining points' canonical coordinates are invariants of the shape that do not depend
on the view: they identify which detected point is which, under any perspective or in-plane
turn, where an order by concavity depth or by image position would not.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvs_gym.vision.invariants import canonical_homography

FloatArray = NDArray[np.float64]


def _as_pairs(points: ArrayLike, name: str) -> FloatArray:
    """``points`` as (2k, 2) float64: k >= 3 bitangents' tangent-point pairs, finite."""
    p = np.asarray(points, dtype=np.float64)
    if p.ndim == 3 and p.shape[1:] == (2, 2):
        p = p.reshape(-1, 2)
    if p.ndim == 1 and p.size % 2 == 0:
        p = p.reshape(-1, 2)
    if p.ndim != 2 or p.shape[1] != 2 or len(p) % 2 or len(p) < 6:
        raise ValueError(
            f"{name} must be the tangent points of k >= 3 bitangents, (2k, 2), (k, 2, 2) or "
            f"(4k,), got shape {np.shape(points)}"
        )
    if not np.all(np.isfinite(p)):
        raise ValueError(f"{name} must be finite")
    return p


def canonical_points(points: FloatArray, base: int) -> FloatArray:
    """All points (2k, 2) in the canonical frame of bitangents ``base`` and ``base + 1``: the
    homography of eq. 4.11 that maps those four tangent points to the unit-square corners,
    applied to every point (eq. 4.10)."""
    n = len(points)
    four = points[[(2 * base + i) % n for i in range(4)]]
    T = canonical_homography(four)
    h = np.column_stack([points, np.ones(n)]) @ T.T
    if np.any(np.abs(h[:, 2]) < 1e-12):
        raise ValueError("a point maps to infinity in the canonical frame")
    return h[:, :2] / h[:, 2:]


def canonical_mismatch(points: ArrayLike, taught: ArrayLike) -> float:
    """How far ``points`` are from ``taught`` (both (2k, 2), in their own order) in shape:
    the mean over the k canonical frames (bitangents j, j + 1 as the base, eq. 4.11) of the
    squared distance between the other points' canonical coordinates. 0 when a homography
    maps one onto the other point for point."""
    p, t = _as_pairs(points, "points"), _as_pairs(taught, "taught")
    if len(p) != len(t):
        raise ValueError(f"points has {len(p)} tangent points and taught {len(t)}")
    k = len(p) // 2
    total = 0.0
    for base in range(k):
        d = canonical_points(p, base) - canonical_points(t, base)
        total += float((d * d).sum())  # the base's four points agree by construction
    return total / k


def order_by_canonical_frame(points: ArrayLike, taught: ArrayLike) -> tuple[FloatArray, float]:
    """``points`` reordered to correspond with ``taught``, and the mismatch of that order.

    ``points`` are the tangent points of k >= 3 bitangents in the traversal order of
    ``uvs_gym.vision.bitangents`` (pairs, in the contour's order, starting anywhere);
    ``taught`` the same shape's points in the order to reproduce. A view of a planar shape
    keeps the cyclic order of its bitangents around the outline, so the candidates are the k
    cyclic shifts by whole bitangents; each is scored by :func:`canonical_mismatch` (the
    canonical-frame coordinates of eq. 4.10-4.11, a projective invariant) and the best kept.
    Returns ``(ordered (2k, 2), mismatch)``; the mismatch of the runner-up order says how
    distinct the shape is (see :func:`cyclic_mismatches`).

    Raises ValueError for shapes other than (2k, 2) / (k, 2, 2) / (4k,) with k >= 3, a
    different k in the two, non-finite values or a degenerate (collinear) configuration.
    """
    p = _as_pairs(points, "points")
    scores = cyclic_mismatches(p, taught)
    best = int(np.argmin(scores))
    return np.roll(p, -2 * best, axis=0), float(scores[best])


def cyclic_mismatches(points: ArrayLike, taught: ArrayLike) -> FloatArray:
    """:func:`canonical_mismatch` of each cyclic shift j = 0..k-1 of ``points`` by j whole
    bitangents (shift j starts at the 0-based bitangent j) against ``taught``, (k,)."""
    p = _as_pairs(points, "points")
    return np.array(
        [canonical_mismatch(np.roll(p, -2 * j, axis=0), taught) for j in range(len(p) // 2)]
    )
