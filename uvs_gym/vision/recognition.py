"""Recognition of a planar shape among look-alikes by its canonical curve (thesis 4.3.2).

The taught contour is mapped to its canonical frame by T_c, the homography that sends the four
tangent points of its first two bitangents to the unit-square corners (eq. 4.10-4.11, thesis
Fig. 4.6). A candidate is brought into that frame by the least-squares homography of its 2k
tangent points onto the taught ones (eq. 4.8-4.9; tangent points are projective invariants,
4.2.1), for each cyclic relabelling of its concavities; each relabelling that fits about as
well as the best one is then refined on the taught canonical curve. Views of the same plate
then coincide up to noise; a look-alike keeps a distance. Position, size and colour play no
part.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvs_gym.vision.bitangents import _as_contour, bitangents
from uvs_gym.vision.invariants import canonical_homography

FloatArray = NDArray[np.float64]

CURVE_POINTS = 240  # samples of the taught canonical curve, evenly spaced along it
SAMPLES = 120  # samples of a candidate contour
SHIFT_ITERS = 4  # re-registrations on the taught canonical curve of a relabelling ...
REFINE_ITERS = 2  # ... and then more, keeping the better of the two distances
# A relabelling is refined when its misfit (unit-square sides) is at most (1 + RELABEL_REL)
# times the best one plus RELABEL_ABS. Relative: at 0.5 px noise the misfits are noise
# themselves (median 0.02), and the right relabelling of the plate was seen fitting 1.35 times
# worse than the best. Absolute: 4 points are fitted exactly (misfit 1e-7, the solver's
# precision), and 1e-3 (0.03-0.15 px in canonical frames 25-150 px across) is below what
# 0.5 px noise puts on tangent points: misfits that close cannot rank the relabellings.
RELABEL_REL = 1.0
RELABEL_ABS = 1e-3
SMOOTH_PX = 3  # half-width (px) of the moving average along a contour before comparing
MEMO_SIZE = 64
SCORE_SCALE = 0.01  # canonical-frame distance (unit-square sides) at which the score is 1/2


@dataclass(frozen=True)
class ShapeSignature:
    """A shape's description for `match_shape`: its canonical curve (CURVE_POINTS, 2) in the
    frame of its first two bitangents (eq. 4.10-4.11) and its 2k tangent points in that frame
    (traversal order of `bitangents`). It remembers the distances of the last MEMO_SIZE
    contours matched against it: a look-alike fixed in view, whose contour repeats exactly
    frame after frame, is compared once."""

    curve: FloatArray
    points: FloatArray
    _memo: dict[bytes, float] = field(default_factory=dict, compare=False, repr=False)

    @property
    def n_concavities(self) -> int:
        return len(self.points) // 2


def _resample(curve: FloatArray, count: int) -> FloatArray:
    """``count`` points evenly spaced along the closed polyline ``curve``."""
    closed = np.vstack([curve, curve[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    t = np.linspace(0.0, s[-1], count, endpoint=False)
    return np.column_stack([np.interp(t, s, closed[:, 0]), np.interp(t, s, closed[:, 1])])


def _smoothed(contour: FloatArray) -> FloatArray:
    """The contour resampled at about 1 px and averaged over SMOOTH_PX along it (circularly):
    pixel noise averages out, notches and lobes (tens of px) stay."""
    closed = np.vstack([contour, contour[:1]])
    perimeter = float(np.linalg.norm(np.diff(closed, axis=0), axis=1).sum())
    dense = _resample(contour, max(int(perimeter), CURVE_POINTS))
    w = SMOOTH_PX
    padded = np.vstack([dense[-w:], dense, dense[:w]])
    kernel = np.ones(2 * w + 1) / (2 * w + 1)
    return np.column_stack([np.convolve(padded[:, i], kernel, "valid") for i in range(2)])


def _transform(points: FloatArray, H: FloatArray) -> FloatArray:
    return np.asarray(cv2.perspectiveTransform(points.reshape(-1, 1, 2), H)[:, 0], np.float64)


def shape_signature(contour: ArrayLike) -> ShapeSignature:
    """The `ShapeSignature` of a contour ((N, 2) or (N, 1, 2), pixel coordinates): the one seen
    at the taught pose. ValueError if the shape has fewer than two concavities (no frame) or
    its first four bitangent points are degenerate."""
    c = _as_contour(contour)
    segments = bitangents(c)
    if len(segments) < 2:
        raise ValueError("a shape signature needs a contour with at least two concavities")
    T = canonical_homography(segments[:2].reshape(4, 2))  # eq. 4.11
    curve = _resample(_transform(_smoothed(c), T), CURVE_POINTS)
    return ShapeSignature(curve, _transform(segments, T))


def _closest(
    points: FloatArray, curve: FloatArray
) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Distance from each of ``points`` (M, 2) to the closed polyline ``curve`` (P, 2), the
    nearest point on it and the index of its segment (the nearest segment, not vertex: the
    sampling adds no distance)."""
    ab = np.roll(curve, -1, axis=0) - curve
    apx = points[:, :1] - curve[:, 0]  # (M, P), x and y apart: no (M, P, 2) temporaries
    apy = points[:, 1:] - curve[:, 1]
    t = (apx * ab[:, 0] + apy * ab[:, 1]) / np.maximum((ab * ab).sum(axis=1), 1e-18)
    np.clip(t, 0.0, 1.0, out=t)
    dx, dy = apx - t * ab[:, 0], apy - t * ab[:, 1]
    d2 = dx * dx + dy * dy
    j = d2.argmin(axis=1)
    rows = np.arange(len(points))
    return np.sqrt(d2[rows, j]), points - np.column_stack([dx[rows, j], dy[rows, j]]), j


def _homography(src: FloatArray, dst: FloatArray) -> FloatArray | None:
    """Least-squares homography src -> dst (eq. 4.8-4.9, by OpenCV's normalised DLT), or None."""
    H, _ = cv2.findHomography(src, dst, 0)
    return None if H is None else np.asarray(H, np.float64)


def _distance(samples: FloatArray, H: FloatArray, taught: ShapeSignature) -> float:
    """Symmetric mean point-to-curve distance between ``samples`` mapped by ``H`` and the
    taught canonical curve."""
    mapped = _transform(samples, H)
    there, back = _closest(mapped, taught.curve)[0], _closest(taught.curve, mapped)[0]
    return 0.5 * float(there.mean() + back.mean())


def _relabelling_fits(
    segments: FloatArray, taught: ShapeSignature
) -> list[tuple[float, FloatArray]]:
    """(misfit, H) for each cyclic relabelling of the concavities ``segments`` (k, 2, 2) that
    OpenCV registers: H the least-squares homography of its 2k tangent points onto the taught
    ones (eq. 4.8-4.9), the misfit the root of the summed squared distances of the mapped
    points to the taught ones (the fit's own criterion)."""
    fits = []
    for shift in range(len(segments)):
        P = np.roll(segments, -shift, axis=0).reshape(-1, 2)
        H = _homography(P, taught.points)
        if H is not None:
            fits.append((float(np.linalg.norm(_transform(P, H) - taught.points)), H))
    return fits


def _registered_distance(samples: FloatArray, H: FloatArray, taught: ShapeSignature) -> float:
    """The distance of ``samples`` registered from ``H`` on the taught curve: SHIFT_ITERS
    Gauss-Newton steps, then REFINE_ITERS more, the smaller of the two distances."""
    first = _refine(samples, H, taught, SHIFT_ITERS)
    return min(first[0], _refine(samples, first[1], taught, REFINE_ITERS)[0])


def signature_distance(contour: ArrayLike, taught: ShapeSignature) -> float:
    """Distance (unit-square sides) between a contour and the taught canonical curve; inf when
    the contour has another number of concavities (thesis 4.3.2).

    The deepest concavity of one view need not be that of another, so each cyclic relabelling
    of the contour's concavities is registered on the taught canonical frame by the
    least-squares homography of its 2k tangent points onto the taught ones (eq. 4.8-4.9).
    Every relabelling whose misfit is within the tolerance of the best one (at most
    (1 + RELABEL_REL) times it plus RELABEL_ABS) is re-registered on its closest points of the
    curve (`_registered_distance`), and the distance is the smallest of theirs: a symmetric
    mean point-to-curve distance. With 2k = 4 points every fit is exact, so every relabelling
    is refined: rounding never chooses between exact fits.
    """
    c = _as_contour(contour)
    segments = bitangents(c)
    if len(segments) != taught.n_concavities:
        return float("inf")
    fits = _relabelling_fits(segments, taught)
    if not fits:
        return float("inf")
    bound = (1.0 + RELABEL_REL) * min(misfit for misfit, _ in fits) + RELABEL_ABS
    samples = _resample(_smoothed(c), SAMPLES)
    return min(_registered_distance(samples, H, taught) for misfit, H in fits if misfit <= bound)


def _refine(
    samples: FloatArray, H: FloatArray | None, taught: ShapeSignature, iters: int
) -> tuple[float, FloatArray | None]:
    """Re-register ``samples`` mapped by ``H`` on the taught curve: ``iters`` Gauss-Newton
    steps on the 8 entries of H (t33 = 1, as in eq. 4.8) minimising the distances of the
    mapped samples to the lines of their closest segments; (distance, homography), (inf, None)
    if ``H`` is None."""
    if H is None:
        return float("inf"), None
    # samples normalised to zero mean and unit spread: a well-conditioned step
    centre, spread = samples.mean(axis=0), float(samples.std()) or 1.0
    S = np.array(
        [[1 / spread, 0, -centre[0] / spread], [0, 1 / spread, -centre[1] / spread], [0, 0, 1]]
    )
    G = H @ np.linalg.inv(S)
    G /= G[2, 2]
    x, y = ((samples - centre) / spread).T
    one, zero = np.ones_like(x), np.zeros_like(x)
    seg = np.roll(taught.curve, -1, axis=0) - taught.curve
    normals = np.column_stack([-seg[:, 1], seg[:, 0]]) / np.maximum(
        np.linalg.norm(seg, axis=1, keepdims=True), 1e-18
    )
    for _ in range(iters):
        w = G[2, 0] * x + G[2, 1] * y + 1.0
        u = (G[0, 0] * x + G[0, 1] * y + G[0, 2]) / w
        v = (G[1, 0] * x + G[1, 1] * y + G[1, 2]) / w
        mapped = np.column_stack([u, v])
        _, foot, j = _closest(mapped, taught.curve)
        n = normals[j]
        r = ((mapped - foot) * n).sum(axis=1)  # signed distance to the segment's line
        du = np.column_stack([x, y, one, zero, zero, zero, -u * x, -u * y]) / w[:, None]
        dv = np.column_stack([zero, zero, zero, x, y, one, -v * x, -v * y]) / w[:, None]
        J = n[:, :1] * du + n[:, 1:] * dv
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        G = G + np.append(step, 0.0).reshape(3, 3)
    return _distance(samples, G @ S, taught), G @ S


def _remembered_distance(contour: ArrayLike, taught: ShapeSignature) -> float:
    """`signature_distance`, looked up when ``taught`` has seen this very contour."""
    c = _as_contour(contour)
    key = c.tobytes()
    if key not in taught._memo:
        if len(taught._memo) >= MEMO_SIZE:
            taught._memo.pop(next(iter(taught._memo)))  # the oldest
        taught._memo[key] = signature_distance(c, taught)
    return taught._memo[key]


def match_shape(contours: Sequence[ArrayLike], taught: ShapeSignature) -> tuple[int, float]:
    """(index, score) of the contour that shows the taught shape (thesis 4.3.2).

    Every candidate is compared with the taught canonical curve (`signature_distance` d); the
    closest wins, scored 1 / (1 + d / SCORE_SCALE), 1 for identical curves. Only projective
    invariants decide: never position, size or colour. (-1, 0.0) when no candidate has the
    taught number of concavities (or none is given).
    """
    if not isinstance(taught, ShapeSignature):
        raise TypeError(f"taught must be a ShapeSignature, got {type(taught).__name__}")
    distances = [_remembered_distance(c, taught) for c in contours]
    if not distances or not np.isfinite(min(distances)):
        return -1, 0.0
    best = int(np.argmin(distances))
    return best, 1.0 / (1.0 + distances[best] / SCORE_SCALE)
