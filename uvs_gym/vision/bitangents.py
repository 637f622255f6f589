"""Bitangents of planar shapes and the shape-feature pipeline (thesis 4.2.3, 4.4, 5.1.1).

Pixel convention: OpenCV's (pixel (i, j) has its centre at x = i, y = j; x right, y down).
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

_REFINE_ITERS = 4  # supporting-line iterations (converge in 2-3)
_PARABOLA_HALF_WIDTH = 12.0  # px: contour points this close along the line are passed to the fit
_VERTEX_OFFSET = 2.0  # px: the offset from the line at which the vertex fit's weight is zero
_VERTEX_SIGMA_FRACTION = 0.5  # its Gaussian along the line: this x the dip's half-width ...
_VERTEX_SIGMA_MIN, _VERTEX_SIGMA_MAX = 1.5, 6.0  # px: ... within these bounds
_VERTEX_ITERS = 3  # fixed-point iterations of line and parabola (more move them < 0.015 px)
_VERTEX_TOL = 1e-2  # px: ... stopped once no point moves further
_HALF_WIDTH_ITERS = 2  # ... the dip's half-width measured on the first lines only
_PROFILE_HALF_LENGTH = 3.0  # px sampled either side of an edge pixel along the gradient
_PROFILE_STEP = 0.5  # px
_EDGE_HALF_WIDTH = 1.5  # px of the profile about the mid-level crossing that locate the edge
_MIN_GRADIENT = 8.0  # Sobel (3x3) magnitude at or below which an edge pixel is left unchanged
_MIN_CONTOUR_POINTS = 8
_MIN_CONTOUR_AREA = 16.0  # px^2
_MEMO_SIZE = 16  # refined blobs `shape_contours` remembers (the look-alikes, a few frames)


def _as_contour(contour: ArrayLike) -> FloatArray:
    """(N, 2) float64 copy of an (N, 2) or OpenCV (N, 1, 2) contour, validated."""
    a = np.asarray(contour)
    if a.ndim == 3 and a.shape[1:] == (1, 2):
        a = a[:, 0, :]
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"contour must have shape (N, 2) or (N, 1, 2), got {np.shape(contour)}")
    if not (np.issubdtype(a.dtype, np.integer) or np.issubdtype(a.dtype, np.floating)):
        raise ValueError(f"contour must be integer or float, got dtype {a.dtype}")
    c = a.astype(np.float64)
    if not np.all(np.isfinite(c)):
        raise ValueError("contour must be finite")
    if len(c) < 3:
        raise ValueError(f"contour needs at least 3 points, got {len(c)}")
    return c


def _signed_area2(c: FloatArray) -> float:
    """Twice the shoelace signed area sum(x_i y_{i+1} - x_{i+1} y_i) (pixel coordinates)."""
    x, y = c[:, 0], c[:, 1]
    return float(np.dot(x[:-1], y[1:]) - np.dot(x[1:], y[:-1]) + x[-1] * y[0] - x[0] * y[-1])


Concavities = tuple[NDArray[np.intp], NDArray[np.intp], FloatArray]


def _concavities(c: FloatArray, min_depth: float) -> Concavities:
    """Start index, end index and depth of the concavities of `c` (oriented, negative area).

    The concavity runs forward along `c` from its start to its end; both are hull vertices
    of the contour rounded to integers (cv2.convexHull + cv2.convexityDefects).
    """
    n = len(c)
    ci = np.rint(c).astype(np.int32)
    keep = np.flatnonzero(np.any(ci != np.concatenate([ci[-1:], ci[:-1]]), axis=1))
    empty = np.zeros(0, dtype=np.intp)
    nothing: Concavities = (empty, empty, np.zeros(0))
    if len(keep) < 3:
        return nothing
    ci = np.ascontiguousarray(ci[keep]).reshape(-1, 1, 2)
    hull = cv2.convexHull(ci, returnPoints=False)
    if hull is None or len(hull) < 3:
        return nothing
    hull = np.sort(hull.ravel()).astype(np.int32).reshape(-1, 1)  # monotonous, as required
    try:
        defects = cv2.convexityDefects(ci, hull)
    except cv2.error:  # degenerate (self-intersecting) contour
        return nothing
    if defects is None:
        return nothing
    d = np.asarray(defects, dtype=np.intp).reshape(-1, 4)  # (start, end, farthest, depth*256)
    depth = np.asarray(d[:, 3], dtype=np.float64) / 256.0
    sel = (depth >= min_depth) & (depth > 0.0)
    start, end = keep[d[sel, 0]], keep[d[sel, 1]]
    order = np.argsort(start)
    return start[order] % n, end[order] % n, depth[sel][order]


def _dip_half_width(u: FloatArray, off: FloatArray, mask: NDArray[np.bool_]) -> FloatArray:
    """Half-width of the contour's dip below the line: the smaller |u| at which the polyline
    through the points first reaches `_VERTEX_OFFSET` before and after the point nearest the
    line (interpolated, so it moves continuously; inf where it never does)."""
    rows, n = np.arange(len(u)), u.shape[1]
    j0 = np.argmin(np.where(mask, np.abs(off) + 1e-3 * np.abs(u), np.inf), axis=1)[:, None]
    idx = np.arange(n)
    high = mask & (off >= _VERTEX_OFFSET)
    after, before = high & (idx > j0), high & (idx < j0)
    j = np.stack([np.argmax(after, axis=1), n - 1 - np.argmax(before[:, ::-1], axis=1)])
    i = np.minimum(np.maximum(j + [[-1], [1]], 0), n - 1)  # the point before the crossing
    o1, o2 = off[rows, i], off[rows, j]
    f = np.minimum(np.maximum((_VERTEX_OFFSET - o1) / np.where(o2 > o1, o2 - o1, 1.0), 0), 1)
    r = np.abs(u[rows, i] + f * (u[rows, j] - u[rows, i]))
    has = np.stack([after.any(axis=1), before.any(axis=1)])
    return np.asarray(np.where(has, r, np.inf).min(axis=0))


def _parabola_refine(pts: FloatArray, mask: NDArray[np.bool_], p: FloatArray) -> FloatArray:
    """Sub-sample tangent points, iterated to a fixed point: the line through the current pair
    gives each contour point a position u along it and an offset below it; a weighted
    least-squares parabola off(u) = a u^2 + b u + c0 moves each point to its vertex; repeat.

    The weights fall smoothly to zero (a Gaussian in u about the current point, of half the
    dip's half-width: the steeper side sets it; a biweight in the offset), so no contour point
    enters or leaves the fit with a jump: the result moves smoothly with the shape, where a
    hard window made it jump by tenths of a pixel whenever the discrete contact point or a
    window edge moved by a contour point. The dip's half-width is measured on the first
    ``_HALF_WIDTH_ITERS`` lines (later ones move by hundredths of a pixel). A point whose fit
    is ill-posed (fewer than 3 points carry weight, or no upward curvature) stays put."""
    k = len(p) // 2
    X, Y = pts[..., 0], pts[..., 1]
    valid = mask.astype(np.float64)
    sums = np.empty((8, *X.shape))  # w u^0..4, w off u^0..2
    sigma = np.zeros(len(p))
    for it in range(_VERTEX_ITERS):
        px, py = p[:, :1], p[:, 1:]
        dx, dy = px[k:] - px[:k], py[k:] - py[:k]
        length = np.maximum(np.hypot(dx, dy), 1e-12)
        tx, ty = np.vstack([dx / length] * 2), np.vstack([dy / length] * 2)
        rx, ry = X - px, Y - py
        u = rx * tx + ry * ty
        off = rx * ty - ry * tx  # below the line (the outward normal is (-ty, tx))
        if it < _HALF_WIDTH_ITERS:
            half = _dip_half_width(u, off, mask)
            sigma = np.minimum(
                np.maximum(_VERTEX_SIGMA_FRACTION * half, _VERTEX_SIGMA_MIN), _VERTEX_SIGMA_MAX
            )
        z = np.minimum(np.abs(off) * (1.0 / _VERTEX_OFFSET), 1.0)
        w = 1.0 - z * z
        w *= w
        w *= valid
        w *= np.exp(-0.5 * (u / sigma[:, None]) ** 2)
        sums[0] = w
        for j in range(1, 5):
            np.multiply(sums[j - 1], u, out=sums[j])
        np.multiply(sums[:3], off, out=sums[5:])
        S0, S1, S2, S3, S4, T0, T1, T2 = sums.sum(axis=2)
        # normal equations [[S4, S3, S2], [S3, S2, S1], [S2, S1, S0]] (a, b, c0) = (T2, T1,
        # T0), by Cramer's rule (batched, tiny systems)
        m00, m01, m02 = S2 * S0 - S1 * S1, S3 * S0 - S1 * S2, S3 * S1 - S2 * S2
        det = S4 * m00 - S3 * m01 + S2 * m02
        t10, t21 = T1 * S0 - S1 * T0, S3 * T0 - T1 * S2
        a = T2 * m00 - S3 * t10 + S2 * (T1 * S1 - S2 * T0)
        b = S4 * t10 - T2 * m01 + S2 * t21
        c0 = S4 * (S2 * T0 - T1 * S1) - S3 * t21 + T2 * m02
        ok = ((w > 1e-3).sum(axis=1) >= 3) & (np.abs(det) > 1e-9) & (a > 1e-3 * det)
        safe = np.where(ok, det, 1.0)
        a, b, c0 = a / safe, b / safe, c0 / safe
        u0 = np.minimum(np.maximum(-b / (2 * np.where(ok, a, 1.0)), -sigma), sigma)
        dmin = np.where(ok, c0 + b * u0 + a * u0 * u0, 0.0)
        u0 = np.where(ok, u0, 0.0)
        step = np.hstack(
            [u0[:, None] * tx + dmin[:, None] * ty, u0[:, None] * ty - dmin[:, None] * tx]
        )
        p = p + step
        if np.abs(step).max() < _VERTEX_TOL:
            break
    return p


def bitangents(contour: ArrayLike, min_depth: float | None = None) -> FloatArray:
    """Bitangent segments (k, 2, 2) of a closed contour: k x (tangent point 1, point 2) as (x, y).

    A bitangent is a convex-hull edge that bridges a concavity (thesis 4.2.3, Fig. 4.4).
    Concavities come from cv2.convexHull / cv2.convexityDefects on the contour rounded to
    integers; those shallower than `min_depth` px are ignored (default: 4 % of sqrt(|contour
    area|), at least 1 px). Each tangent-point pair is then refined on the float contour as the
    common supporting line of the contour points around the two approximate tangent points
    (iterating: n = outward normal of the line through the current points, each point = argmax
    of n . p over its neighbourhood), then to sub-sample precision: line and parabola fits of
    the contour's offset from it, iterated to a fixed point with weights that fall smoothly to
    zero, so the points move smoothly with the shape (`_parabola_refine`).

    `contour`: (N, 2) or (N, 1, 2), int or float, pixel coordinates, either orientation.

    Ordering (public contract): the contour is traversed counter-clockwise as the image is
    displayed (x right, y down), i.e. in the direction whose shoelace signed area
    sum(x_i y_{i+1} - x_{i+1} y_i) in pixel coordinates is negative (the input is reversed if
    needed). Bitangents are listed in that traversal order starting with the deepest concavity;
    within a bitangent, the tangent point where the traversal enters the concavity comes first
    and the one where it leaves comes second. A convex contour gives shape (0, 2, 2).

    Raises ValueError for a wrong shape or dtype, non-finite values or fewer than 3 points.
    """
    c = _as_contour(contour)
    area2 = _signed_area2(c)
    if area2 > 0:
        c = np.ascontiguousarray(c[::-1])
    if min_depth is None:
        min_depth = max(0.04 * np.sqrt(abs(area2) / 2.0), 1.0)
    n = len(c)
    start, end, depth = _concavities(c, min_depth)
    k = len(start)
    if k == 0:
        return np.zeros((0, 2, 2))

    # Neighbourhoods: half-way into the concavity and half-way along the adjacent convex arcs.
    span = (end - start) % n
    nxt = np.arange(1, k + 1) % k
    arc_after = (start[nxt] - end) % n  # convex arc from this end to the next start
    arc_before = arc_after[np.arange(-1, k - 1)]
    centre = np.concatenate([start, end])
    lo = np.concatenate([arc_before // 2, span // 2])
    hi = np.concatenate([span // 2, arc_after // 2])
    half = int(max(lo.max(), hi.max()))
    j = np.arange(-half, half + 1)
    mask = (j >= -lo[:, None]) & (j <= hi[:, None])
    idx = (centre[:, None] + j) % n

    # Common supporting line of the two local point sets.
    rows = np.arange(2 * k)
    pos = np.full(2 * k, half)
    X, Y = c[idx, 0], c[idx, 1]  # (2k, L)
    penalty = np.where(mask, 0.0, -np.inf)
    for _ in range(_REFINE_ITERS):
        px, py = X[rows, pos], Y[rows, pos]
        nx, ny = py[:k] - py[k:], px[k:] - px[:k]  # outward normal (unnormalised)
        nx, ny = np.concatenate([nx, nx]), np.concatenate([ny, ny])
        new = np.argmax(X * nx[:, None] + Y * ny[:, None] + penalty, axis=1)
        if np.array_equal(new, pos):
            break
        pos = new
    # Sub-sample refinement on a window of about +-_PARABOLA_HALF_WIDTH px around each point.
    spacing = float(np.hypot(*np.diff(c, axis=0).T).sum()) / max(n - 1, 1)
    m = int(min(np.ceil(_PARABOLA_HALF_WIDTH / max(spacing, 1e-3)), half))
    jj = (pos - half)[:, None] + np.arange(-m, m + 1)
    sub = (jj >= -lo[:, None]) & (jj <= hi[:, None])
    p = _parabola_refine(c[(centre[:, None] + jj) % n], sub, c[idx[rows, pos]])

    seg = np.stack([p[:k], p[k:]], axis=1)
    first = int(np.argmax(depth))
    return seg[(first + np.arange(k)) % k]  # start is sorted: traversal order from the deepest


def midpoints(segments: ArrayLike) -> FloatArray:
    """Flat midpoints (2k,) = (x1, y1, x2, y2, ...) of segments (k, 2, 2) (thesis 5.1.1)."""
    s = np.asarray(segments, dtype=np.float64)
    if s.ndim != 3 or s.shape[1:] != (2, 2):
        raise ValueError(f"segments must have shape (k, 2, 2), got {s.shape}")
    return (0.5 * (s[:, 0] + s[:, 1])).ravel()


def _as_gray(image: ArrayLike) -> NDArray[np.uint8]:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise ValueError(f"image must be uint8, got dtype {img.dtype}")
    if img.ndim == 3 and img.shape[2] == 1:
        img = img[:, :, 0]
    if img.ndim == 3 and img.shape[2] == 3:
        return np.asarray(cv2.cvtColor(np.ascontiguousarray(img), cv2.COLOR_RGB2GRAY))
    if img.ndim != 2:
        raise ValueError(f"image must be (H, W) gray or (H, W, 3) RGB, got shape {img.shape}")
    return np.ascontiguousarray(img)


def _reach(pts: NDArray[np.int64], w: int, h: int) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1): the part of a w x h image `subpixel_contour` reads for the edge
    pixels ``pts`` (their bounding box grown by the profile's half length and the Sobel
    kernel)."""
    m = int(np.ceil(_PROFILE_HALF_LENGTH)) + 2
    x0, y0 = max(int(pts[:, 0].min()) - m, 0), max(int(pts[:, 1].min()) - m, 0)
    x1, y1 = min(int(pts[:, 0].max()) + m + 1, w), min(int(pts[:, 1].max()) + m + 1, h)
    return x0, y0, x1, y1


def subpixel_contour(
    gray: ArrayLike, contour: ArrayLike, dark_below: float | None = None
) -> FloatArray:
    """Sub-pixel (N, 2) positions of the integer edge pixels `contour` ((N, 2) or (N, 1, 2)).

    Along the local Sobel gradient direction, the image is sampled (bilinear, cv2.remap) over
    +-3 px; the point moves to the edge that the profile's dark fraction, integrated over
    +-1.5 px about its nearest crossing of the mid level between its dark and light sides,
    puts it at. Points with a negligible gradient or no crossing are kept.
    With `dark_below`, points whose dark side (1.5 px from the edge against the gradient) is
    lighter than that level are dropped, so fewer than N points may return: they are edges
    between two light regions, not the dark shape's (a pixel at the level is dark, as for
    Otsu's threshold, whose level is the dark value itself in a two-level image).
    ValueError for a wrong image dtype/shape or points outside the image.
    """
    g = _as_gray(gray)
    pts = np.asarray(contour)
    if pts.ndim == 3 and pts.shape[1:] == (1, 2):
        pts = pts[:, 0, :]
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"contour must have shape (N, 2) or (N, 1, 2), got {pts.shape}")
    pts = pts.astype(np.int64)
    out = pts.astype(np.float64)
    h, w = g.shape
    if len(pts) == 0:
        return out
    inside = (pts[:, 0] >= 0) & (pts[:, 0] < w) & (pts[:, 1] >= 0) & (pts[:, 1] < h)
    if not np.all(inside):
        raise ValueError("contour points must lie inside the image")
    x0, y0, x1, y1 = _reach(pts, w, h)
    roi = g[y0:y1, x0:x1].astype(np.float32)
    px, py = pts[:, 0] - x0, pts[:, 1] - y0
    fx, fy = px.astype(np.float32), py.astype(np.float32)
    gx = cv2.Sobel(roi, cv2.CV_32F, 1, 0, ksize=3)[py, px]
    gy = cv2.Sobel(roi, cv2.CV_32F, 0, 1, ksize=3)[py, px]
    mag = np.hypot(gx, gy)
    strong = mag > _MIN_GRADIENT
    nx, ny = gx / np.maximum(mag, 1e-6), gy / np.maximum(mag, 1e-6)

    # Profiles laid out (samples, points): reductions over axis 0 stay vectorised over points.
    t = np.arange(-_PROFILE_HALF_LENGTH, _PROFILE_HALF_LENGTH + 1e-9, _PROFILE_STEP)
    t = t.astype(np.float32)[:, None]
    mapx, mapy = fx + nx * t, fy + ny * t
    prof = cv2.remap(roi, mapx, mapy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    lo, hi = prof.min(axis=0), prof.max(axis=0)
    f = prof - 0.5 * (lo + hi)  # rises along the gradient: dark -> light
    f0, f1 = f[:-1], f[1:]
    rising = (f0 < 0) & (f1 >= 0)
    frac = -f0 / np.where(rising, f1 - f0, 1.0)
    tc = np.where(rising, t[:-1] + frac * _PROFILE_STEP, np.inf)
    cols = np.arange(tc.shape[1])
    cross = tc[np.argmin(np.abs(tc), axis=0), cols]
    ok = strong & np.isfinite(cross) & ((hi - lo) > 0.5 * _MIN_GRADIENT)
    # The edge is where the dark fraction of the profile, integrated over +-_EDGE_HALF_WIDTH
    # about that crossing, puts it (an integral over several samples: steadier than the
    # crossing between two of them, whose 4x-MSAA pixel values are quantised to quarters).
    dark = np.minimum(np.maximum((hi - prof) / np.maximum(hi - lo, 1e-6), 0.0), 1.0)
    win = np.abs(t - np.where(ok, cross, 0.0)) <= _EDGE_HALF_WIDTH + 1e-6  # dark * win: float32
    first, last = np.argmax(win, axis=0), len(t) - 1 - np.argmax(win[::-1], axis=0)
    area = (dark * win).sum(axis=0) - 0.5 * (dark[first, cols] + dark[last, cols])
    shift = t[first, 0] + area * _PROFILE_STEP
    out[ok, 0] += shift[ok] * nx[ok]
    out[ok, 1] += shift[ok] * ny[ok]
    if dark_below is not None:  # keep points whose dark side, 1.5 px in, is the shape
        back = np.where(ok, shift, 0.0) - 1.5
        sx = (fx + nx * back).astype(np.float32)[None]
        sy = (fy + ny * back).astype(np.float32)[None]
        inner = cv2.remap(roi, sx, sy, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)[0]
        out = out[inner <= dark_below]
    return out


Blobs = tuple[NDArray[np.uint8], float, list[NDArray[Any]], list[float]]


def _dark_blobs(image: ArrayLike) -> Blobs | None:
    """Gray image, Otsu level, and the outer boundary contours (integer pixels) of the dark
    regions with their areas; None for an image without dark pixels.

    The thesis (Fig. 4.3, blocks I-II) traces Canny edges. The boundary of the dark region
    (Otsu's threshold) is the same edge to within a pixel, which `subpixel_contour` then
    refines, and it never runs along the edges of light objects touching the shape: where the
    light arm meets the plate, traced Canny edges follow the arm's outline, and dropping those
    points left a gap in the plate's contour that the convex hull bridged with a false
    concavity.
    """
    g = _as_gray(image)
    level, dark = cv2.threshold(g, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    if not dark.any():
        return None
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    found = [np.asarray(c) for c in contours]
    return g, float(level), found, [cv2.contourArea(c) for c in found]


def _refined(
    g: NDArray[np.uint8],
    level: float,
    contour: NDArray[np.int32],
    area: float,
    memo: dict[bytes, FloatArray | None] | None = None,
) -> FloatArray | None:
    """`subpixel_contour` of one blob's edge, or None when it is too small (8 points, 16 px^2).

    With ``memo``, a blob whose edge pixels, level and the image they read are those of one
    refined before gets that result back (a fixed object in a still part of the view)."""
    if len(contour) < _MIN_CONTOUR_POINTS or area < _MIN_CONTOUR_AREA:
        return None
    key = b""
    if memo is not None:
        pts = contour.reshape(-1, 2)
        x0, y0, x1, y1 = _reach(pts.astype(np.int64), g.shape[1], g.shape[0])
        key = pts.tobytes() + np.float64(level).tobytes() + g[y0:y1, x0:x1].tobytes()
        if key in memo:
            hit = memo[key]
            return None if hit is None else hit.copy()
    refined = subpixel_contour(g, contour, dark_below=level)
    out = refined if len(refined) >= _MIN_CONTOUR_POINTS else None
    if memo is not None:
        if len(memo) >= _MEMO_SIZE:
            memo.pop(next(iter(memo)))  # the oldest
        memo[key] = out
    return out


def shape_contour(image: ArrayLike) -> FloatArray | None:
    """Refined (N, 2) outer contour of the dark shape in a gray or RGB uint8 image, or None.

    Otsu's threshold -> the outer boundary of each dark region (cv2.findContours,
    RETR_EXTERNAL, CHAIN_APPROX_NONE; see `_dark_blobs`), the largest by area ->
    `subpixel_contour` (thesis 4.2.3, Fig. 4.3 blocks II-III). None when no contour of at
    least 8 points and 16 px^2 is found.
    """
    blobs = _dark_blobs(image)
    if blobs is None or not blobs[2]:
        return None
    g, level, contours, areas = blobs
    best = int(np.argmax(areas))
    return _refined(g, level, contours[best], areas[best])


def shape_contours(
    image: ArrayLike, memo: dict[bytes, FloatArray | None] | None = None
) -> list[FloatArray]:
    """Refined (N, 2) outer contours of every dark blob in the image, largest first: the
    pipeline of `shape_contour` keeping all blobs of at least 8 points and 16 px^2 (the
    candidates `match_shape` chooses from when several plates are in view). Blobs of equal
    area come in the reverse of cv2.findContours' order (a stable sort: the same order on
    every machine, whichever sort numpy's build picks).

    ``memo``: a dict kept between the frames of one view, in which a blob that shows exactly
    as in an earlier frame (the same edge pixels, level and surrounding image) finds its
    refined contour instead of being refined again; the results are the same."""
    blobs = _dark_blobs(image)
    if blobs is None:
        return []
    g, level, contours, areas = blobs
    out = []
    for i in np.argsort(areas, kind="stable")[::-1]:
        refined = _refined(g, level, contours[i], areas[i], memo)
        if refined is not None:
            out.append(refined)
    return out


def shape_features(image: ArrayLike, min_depth: float | None = None) -> FloatArray:
    """Bitangent midpoints s = (x1, y1, ..., xk, yk) of the dark shape in a uint8 image.

    Pipeline of thesis 4.2.3 / 5.1.1: `shape_contour` -> `bitangents` -> `midpoints`, in the
    ordering of `bitangents`. Returns shape (0,) when no shape is found (never raises for a
    blank image); ValueError for a wrong dtype or shape of `image`.
    """
    c = shape_contour(image)
    if c is None:
        return np.zeros(0)
    return midpoints(bitangents(c, min_depth))
