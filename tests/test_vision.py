"""Tests of the pure NumPy/OpenCV vision layer (uvs_gym.vision)."""

from __future__ import annotations

from collections.abc import Callable

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.sim.shapes import three_concavity_shape
from uvs_gym.vision import (
    bitangents,
    canonical_homography,
    canonical_mismatch,
    cross_ratio,
    cyclic_mismatches,
    midpoints,
    order_by_canonical_frame,
    point_interaction_matrix,
    project_points,
    shape_contour,
    shape_contours,
    shape_features,
    skew,
    subpixel_contour,
    velocity_transform,
)
from uvs_gym.vision.correspondence import canonical_points

F = NDArray[np.float64]
ANGLES = (0.0, 25.0, 60.0)
CENTRE = np.array([160.3, 120.7])
K = np.array([[400.0, 0.0, 160.0], [0.0, 380.0, 120.0], [0.0, 0.0, 1.0]])

# Smooth polar shapes r = R0 (1 + sum a cos(k th + ph)) with 1, 2 and 3 concavities.
SMOOTH = {
    1: [(1, 0.8, 0.0), (2, -0.1, 0.0)],
    2: [(2, 0.4, 0.0), (1, 0.1, 0.4)],
    3: [(3, 0.3, 0.0), (1, 0.08, 0.3)],
}
# Notched regular 12-gons: vertex index -> radius factor of the notch (smaller = deeper).
NOTCHES = {1: {3: 0.5}, 2: {2: 0.5, 8: 0.65}, 3: {1: 0.55, 5: 0.45, 9: 0.65}}


# ----------------------------------------------------------------------------- helpers
def signed_area2(c: F) -> float:
    x, y = c[:, 0], c[:, 1]
    return float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def rigid(c: F, angle_deg: float, t: F = CENTRE) -> F:
    a = np.deg2rad(angle_deg)
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return np.asarray(c @ R.T + t, dtype=np.float64)


def polar_curve(coefs: list[tuple[int, float, float]], r0: float, n: int) -> F:
    """Display-counter-clockwise (negative shoelace area) sampling of a polar curve."""
    th = -np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    r = np.ones_like(th)
    for k, a, ph in coefs:
        r += a * np.cos(k * th + ph)
    return r0 * np.column_stack([r * np.cos(th), r * np.sin(th)])


def resample(dense: F, step: float, phase: float) -> F:
    """Points every `step` px of arc length along a closed dense curve."""
    d = np.vstack([dense, dense[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(d, axis=0), axis=1))])
    q = np.arange(phase, s[-1], step)
    return np.column_stack([np.interp(q, s, d[:, 0]), np.interp(q, s, d[:, 1])])


def brute_force_bitangents(dense: F, min_depth: float = 1.0) -> F:
    """Reference bitangents of a densely sampled display-CCW curve: hull edges that skip a
    concavity deeper than `min_depth`, deepest first, then in traversal order."""
    assert signed_area2(dense) < 0
    n = len(dense)
    hull = np.sort(cv2.convexHull(dense.astype(np.float32), returnPoints=False).ravel())
    found = []
    for a, b in zip(hull, np.roll(hull, -1), strict=True):
        span = (b - a) % n
        if span < 2:
            continue
        p, q = dense[a], dense[b]
        t = (q - p) / np.linalg.norm(q - p)
        rel = dense[(a + np.arange(1, span)) % n] - p
        depth = np.max(np.abs(rel[:, 0] * t[1] - rel[:, 1] * t[0]))
        if depth >= min_depth:
            found.append((depth, p, q))
    first = int(np.argmax([f[0] for f in found]))
    found = found[first:] + found[:first]
    return np.array([[p, q] for _, p, q in found])


def notched_polygon(notches: dict[int, float], r0: float = 80.0, m: int = 12) -> tuple[F, F]:
    """Display-CCW 12-gon with vertices pulled in; the bitangent of the notch at vertex i
    touches the convex vertices i-1 and i+1. Returns (vertices, expected bitangents)."""
    th = -2 * np.pi * np.arange(m) / m
    r = np.array([r0 * notches.get(i, 1.0) for i in range(m)])
    v = np.column_stack([r * np.cos(th), r * np.sin(th)])
    order = sorted(notches)
    first = order.index(min(notches, key=lambda i: notches[i]))  # deepest notch
    order = order[first:] + order[:first]
    return v, np.array([[v[i - 1], v[(i + 1) % m]] for i in order])


def densify(v: F, step: float = 1.0) -> F:
    out = []
    for a, b in zip(v, np.roll(v, -1, axis=0), strict=True):
        k = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + (b - a) * np.arange(k)[:, None] / k)
    return np.vstack(out)


def render_area(poly: F, shape: tuple[int, int] = (240, 320), s: int = 8) -> NDArray[np.uint8]:
    """Dark polygon on a light background, anti-aliased by exact-ish area coverage (8x8
    supersampling + box filter, i.e. what a camera pixel integrates)."""
    h, w = shape
    big = np.full((h * s, w * s), 210, np.uint8)
    p = np.rint(((poly + 0.5) * s - 0.5) * 256).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(big, [p], 40, lineType=cv2.LINE_8, shift=8)
    return np.asarray(cv2.resize(big, (w, h), interpolation=cv2.INTER_AREA))


def render_cv_aa(poly: F, shape: tuple[int, int] = (240, 320)) -> NDArray[np.uint8]:
    img = np.full(shape, 210, np.uint8)
    p = np.rint(poly * 256).astype(np.int32).reshape(-1, 1, 2)
    cv2.fillPoly(img, [p], 40, lineType=cv2.LINE_AA, shift=8)
    return img


# ----------------------------------------------------------------------------- bitangents
@pytest.mark.parametrize("count", [1, 2, 3])
@pytest.mark.parametrize("angle", ANGLES)
def test_bitangents_notched_polygon(count: int, angle: float) -> None:
    v, expected = notched_polygon(NOTCHES[count])
    v, expected = rigid(v, angle), rigid(expected.reshape(-1, 2), angle).reshape(-1, 2, 2)
    dense = densify(v, 1.0)
    variants = {
        "dense": dense,
        "reversed": dense[::-1],
        "rolled": np.roll(dense, 77, axis=0),
        "vertices": v,
    }
    for name, c in variants.items():
        b = bitangents(c)
        assert b.shape == (count, 2, 2), name
        assert b.dtype == np.float64
        np.testing.assert_allclose(b, expected, atol=1.0, rtol=0, err_msg=name)
    # Integer OpenCV-style input: rounding moves points by up to 0.71 px, which moves the
    # tangent point of the discrete contour along an edge grazing the bitangent at 15 degrees
    # by up to 0.71 / tan(15 deg) = 2.7 px.
    b = bitangents(np.rint(dense).astype(np.int32).reshape(-1, 1, 2))
    assert b.shape == (count, 2, 2)
    np.testing.assert_allclose(b, expected, atol=2.7, rtol=0)


@pytest.mark.parametrize("count", [1, 2, 3])
@pytest.mark.parametrize("angle", ANGLES)
def test_bitangents_smooth_curve(count: int, angle: float) -> None:
    dense = rigid(polar_curve(SMOOTH[count], 50.0, 60_000), angle)  # ~0.006 px spacing
    expected = brute_force_bitangents(dense)
    assert len(expected) == count
    rng = np.random.default_rng(count * 100 + int(angle))
    for step in (0.7, 1.0, 1.4):
        c = resample(dense, step, rng.uniform(0, step))
        for variant in (c, c[::-1], np.roll(c, len(c) // 3, axis=0)):
            b = bitangents(variant)
            assert b.shape == (count, 2, 2)
            np.testing.assert_allclose(b, expected, atol=1.0, rtol=0)


def test_bitangents_ordering_is_display_ccw_from_deepest() -> None:
    v, _ = notched_polygon(NOTCHES[3])
    b = bitangents(rigid(densify(v), 10.0))
    # Display-CCW progression of the midpoints (decreasing image angle atan2(y, x)).
    mids = midpoints(b).reshape(-1, 2) - CENTRE
    ang = np.arctan2(mids[:, 1], mids[:, 0])  # image angle; display-CCW = decreasing
    steps = np.mod(ang[0] - ang[1:], 2 * np.pi)  # angle travelled from the first bitangent
    assert np.all(np.diff(steps) > 0) and steps[-1] < 2 * np.pi
    # Within a bitangent the entry point comes first: (p2 - p1) runs display-CCW,
    # i.e. the hull stays to its left on screen: cross((p1 - centre), (p2 - p1)) < 0.
    rel, d = b[:, 0] - CENTRE, b[:, 1] - b[:, 0]
    assert np.all(rel[:, 0] * d[:, 1] - rel[:, 1] * d[:, 0] < 0)
    # The first bitangent bridges the deepest notch (vertex 5, radius factor 0.45).
    th5 = -2 * np.pi * 5 / 12 + np.deg2rad(10.0)
    assert abs(np.angle(np.exp(1j * (ang[0] - th5)))) < 1e-6


@pytest.mark.parametrize(
    "contour",
    [
        rigid(polar_curve([], 40.0, 300), 0.0),
        rigid(polar_curve([(2, 0.05, 0.0)], 40.0, 500), 30.0),
        np.array([[10, 10], [10, 60], [90, 60], [90, 10]]),
    ],
)
def test_bitangents_convex_contour_gives_none(contour: F) -> None:
    b = bitangents(contour)
    assert b.shape == (0, 2, 2)
    assert midpoints(b).shape == (0,)


def test_bitangents_min_depth() -> None:
    v, _ = notched_polygon(NOTCHES[3])  # notch depths 25.3, 33.3 and 17.3 px
    assert bitangents(densify(v), min_depth=21.0).shape == (2, 2, 2)
    assert bitangents(densify(v), min_depth=50.0).shape == (0, 2, 2)


@pytest.mark.parametrize(
    "bad",
    [
        np.array([[0.0, 0.0], [1.0, np.nan], [2.0, 0.0], [1.0, 3.0]]),
        np.array([[0.0, 0.0], [1.0, 1.0]]),
        np.zeros((5, 3)),
        np.zeros(10),
        np.array([["a", "b"], ["c", "d"], ["e", "f"]]),
    ],
)
def test_bitangents_bad_input(bad: NDArray[np.generic]) -> None:
    with pytest.raises(ValueError):
        bitangents(bad)


def test_midpoints() -> None:
    seg = np.array([[[0.0, 0.0], [2.0, 4.0]], [[1.0, 1.0], [3.0, -1.0]]])
    np.testing.assert_array_equal(midpoints(seg), [1.0, 2.0, 2.0, 0.0])
    pixels = np.array([[[200, 10], [180, 250]], [[255, 0], [255, 1]]])
    for dtype in (np.uint8, np.int16, np.int64):  # integer pixels: no wrap-round in the sum
        np.testing.assert_array_equal(midpoints(pixels.astype(dtype)), [190, 130, 255, 0.5])
    with pytest.raises(ValueError):
        midpoints(np.zeros((2, 3, 2)))


# ----------------------------------------------------------------------------- images
def test_subpixel_contour_straight_edge() -> None:
    x_edge = 100.37  # dark for x < x_edge
    poly = np.array([[-5.0, -5.0], [x_edge, -5.0], [x_edge, 300.0], [-5.0, 300.0]])
    img = render_area(poly)
    pts = np.column_stack([np.full(50, 100), np.arange(60, 110)])
    for p in (pts, pts[:1]):  # many edge pixels, and a single one
        refined = subpixel_contour(img, p)
        np.testing.assert_allclose(refined[:, 0], x_edge, atol=0.1)
        np.testing.assert_array_equal(refined[:, 1], p[:, 1])
    flat = subpixel_contour(np.full((50, 50), 128, np.uint8), np.array([[20, 20], [21, 20]]))
    np.testing.assert_array_equal(flat, [[20.0, 20.0], [21.0, 20.0]])  # no gradient: kept


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ([[-1, 5]], "inside the image"),
        ([[320, 5]], "inside the image"),
        ([[5, -1]], "inside the image"),
        ([[5, 240]], "inside the image"),
        ([[300, 5]], None),  # x beyond the height, inside the width: fine
        (np.zeros((4, 3), np.int64), r"^contour must have shape \(N, 2\) or \(N, 1, 2\)"),
        (np.zeros((4, 3, 2), np.int64), r"^contour must have shape \(N, 2\) or \(N, 1, 2\)"),
        (np.zeros(4, np.int64), r"^contour must have shape \(N, 2\) or \(N, 1, 2\)"),
    ],
)
def test_subpixel_contour_refuses_points_outside_the_image_and_other_shapes(
    points: list[list[int]], message: str | None
) -> None:
    img = np.full((240, 320), 200, np.uint8)
    if message is None:
        np.testing.assert_array_equal(subpixel_contour(img, points), points)  # flat: kept
    else:
        with pytest.raises(ValueError, match=message):
            subpixel_contour(img, points)


@pytest.mark.parametrize("count", [2, 3])
@pytest.mark.parametrize("angle", (0.0, 25.0, 60.0, 140.0))
def test_shape_features_area_antialiased(count: int, angle: float) -> None:
    rng = np.random.default_rng(int(angle) + count)
    poly = rigid(polar_curve(SMOOTH[count], 55.0, 4000), angle, CENTRE + rng.uniform(-5, 5, 2))
    expected = midpoints(brute_force_bitangents(poly))
    img = render_area(poly)
    for im in (img, np.dstack([img] * 3), img[:, :, None]):  # gray, RGB, one channel
        s = shape_features(im)
        assert s.shape == (2 * count,)
        np.testing.assert_allclose(s, expected, atol=0.5, rtol=0)
    c = shape_contour(img)
    assert c is not None and c.ndim == 2 and c.shape[1] == 2
    for depth in (None, 8.0, 200.0):  # min_depth is passed on to `bitangents`
        np.testing.assert_array_equal(shape_features(img, depth), midpoints(bitangents(c, depth)))
    assert shape_features(img, 200.0).shape == (0,)


def test_tangent_points_move_smoothly_with_the_shape() -> None:
    # The PA10 plate at its image scale (about 1.9 mm/px: 4.4 px rims carry the tangent
    # points), area-antialiased (4x4 samples) and moved in 21 steps of 0.08 px: the tangent
    # points' deviation from the exact ones may carry a smooth bias, but it must not jump as
    # edge pixels and contour points enter or leave the fits (issue 16). The supporting line's
    # discrete contact points with a hard-windowed parabola let it vary by 0.75 px, with 1.1 px
    # jumps between neighbouring frames.
    outline = three_concavity_shape(spacing=2e-5).outline / 0.0019 * np.array([1.0, -1.0])
    deviations = []
    for k in range(21):
        poly = outline + np.array([160.2, 118.6]) + k * np.array([0.07, 0.04])
        expected = brute_force_bitangents(poly)
        c = shape_contour(render_area(poly, s=4))
        assert c is not None
        found = bitangents(c)
        assert found.shape == expected.shape == (3, 2, 2)
        deviations.append(found - expected)
    dev = np.array(deviations)
    assert np.abs(dev).max() < 1.0  # the bias: the rendered edge and the parabola model
    variation = np.linalg.norm(dev - dev.mean(axis=0), axis=-1)
    jumps = np.linalg.norm(np.diff(dev, axis=0), axis=-1)
    assert variation.max() < 0.35, variation.max()
    assert jumps.max() < 0.5, jumps.max()


@pytest.mark.parametrize("angle", ANGLES)
def test_shape_features_opencv_line_aa(angle: float) -> None:
    # OpenCV's LINE_AA fill dilates the polygon by ~0.6-0.8 px, unevenly with edge direction,
    # which moves tangent points on flat bitangents along the line by up to ~2-3 px: only the
    # count and the ordering (nearest expected midpoint) are checked here; accuracy is checked
    # on area-coverage images above.
    poly = rigid(polar_curve(SMOOTH[3], 55.0, 4000), angle)
    expected = midpoints(brute_force_bitangents(poly)).reshape(-1, 2)
    s = shape_features(render_cv_aa(poly)).reshape(-1, 2)
    assert s.shape == (3, 2)
    dist = np.linalg.norm(s[:, None] - expected[None], axis=-1)
    np.testing.assert_array_equal(np.argmin(dist, axis=1), [0, 1, 2])
    assert np.all(np.diag(dist) < 3.0)


def test_shape_contours_lists_the_blobs_largest_first_without_specks() -> None:
    """Three plates (the largest last in OpenCV's order), a 3 x 3 px speck (8 edge pixels,
    4 px^2 < 16) and a 5 x 5 px one (16 edge pixels, exactly 16 px^2): the plates and the
    5 x 5 speck, largest first; `shape_contour` is the largest."""
    image = np.full((240, 320), 230, np.uint8)
    outline = three_concavity_shape().outline
    for scale, offset in [(400, (90, 60)), (150, (60, 200)), (250, (250, 170))]:
        cv2.fillPoly(image, [(outline * scale + offset).astype(np.int32)], 30)
    image[120:123, 300:303] = 30
    image[20:25, 280:285] = 30
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    found = shape_contours(image)
    areas = [abs(signed_area2(c)) / 2 for c in found]
    assert len(found) == 4 and areas[0] > areas[1] > areas[2] > 1000 > 50 > areas[3]
    c = shape_contour(image)
    assert c is not None
    np.testing.assert_array_equal(c, found[0])


def test_shape_contours_drop_the_edge_pixels_whose_dark_side_is_not_dark() -> None:
    """A 1 px dark wire touching the plate joins its dark region, but the wire's edge pixels
    have no dark side 1.5 px in: the pipeline (Otsu level, the outer boundary, then
    `subpixel_contour` with ``dark_below`` = the level) drops them."""
    image = np.full((240, 320), 230, np.uint8)
    cv2.fillPoly(image, [(three_concavity_shape().outline * 300 + [100, 120]).astype(np.int32)], 30)
    cv2.line(image, (130, 120), (300, 40), 0, 1)
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    level, dark = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    edge = max(contours, key=cv2.contourArea)
    expected = subpixel_contour(image, edge, dark_below=level)
    assert len(expected) < 0.6 * len(edge)  # the wire's pixels gone
    c = shape_contour(image)
    assert c is not None
    np.testing.assert_array_equal(c, expected)
    np.testing.assert_array_equal(shape_contours(image)[0], expected)


def test_shape_contours_order_blobs_of_equal_area_the_same_everywhere() -> None:
    """Two pairs of identical squares: by area, then equal ones in the reverse of OpenCV's
    order (a stable sort)."""
    image = np.full((240, 320), 230, np.uint8)
    for x, y, side in [(20, 150, 30), (200, 20, 12), (80, 190, 30), (250, 30, 12)]:
        image[y : y + side, x : x + side] = 30
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    level, dark = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    contours, _ = cv2.findContours(dark, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    areas = [cv2.contourArea(c) for c in contours]
    assert len(set(areas)) == 2  # two areas, each twice
    order = sorted(range(len(contours)), key=lambda i: areas[i])[::-1]  # Python's sort is stable
    found = shape_contours(image)
    assert len(found) == 4
    for c, i in zip(found, order, strict=True):
        np.testing.assert_array_equal(c, subpixel_contour(image, contours[i], dark_below=level))


def test_shape_features_blank_partial_and_bad_images() -> None:
    blank = np.full((240, 320), 200, np.uint8)
    assert shape_features(blank).shape == (0,)
    assert shape_features(np.zeros((240, 320, 3), np.uint8)).shape == (0,)
    assert shape_contour(blank) is None
    for shift in ([200.0, 0.0], [0.0, 130.0], [-150.0, -100.0], [400.0, 0.0]):
        poly = rigid(polar_curve(SMOOTH[3], 55.0, 2000), 10.0, CENTRE + np.array(shift))
        s = shape_features(render_area(poly))
        assert s.ndim == 1 and s.size % 2 == 0 and np.all(np.isfinite(s))
    with pytest.raises(ValueError):
        shape_features(blank.astype(np.float32))
    with pytest.raises(ValueError):
        shape_features(np.zeros((4, 240, 320), np.uint8))
    with pytest.raises(ValueError):
        shape_features(np.zeros(10, np.uint8))


# ----------------------------------------------------------------------------- camera
def test_project_points() -> None:
    p = np.array([[0.0, 0.0, 2.0], [0.1, -0.2, 1.0]])
    np.testing.assert_allclose(project_points(p, K), [[160.0, 120.0], [200.0, 44.0]])
    with pytest.raises(ValueError, match="depth"):
        project_points(np.array([[0.0, 0.0, -1.0]]), K)
    with pytest.raises(ValueError, match="shape"):
        project_points(np.zeros((3, 2)), K)


def test_point_interaction_matrix_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    P = np.column_stack([rng.uniform(-0.3, 0.3, (5, 2)), rng.uniform(0.8, 2.0, 5)])
    J = point_interaction_matrix(project_points(P, K), P[:, 2], K)
    assert J.shape == (10, 6)
    h = 1e-6
    for i in range(6):
        screw = np.zeros(6)
        screw[i] = 1.0
        v, w = screw[:3], screw[3:]

        def moved(eps: float, v: F = v, w: F = w) -> F:
            return project_points(P + eps * (v + np.cross(w, P)), K).ravel()  # eq. 3.6

        fd = (moved(h) - moved(-h)) / (2 * h)
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-5, atol=1e-5 * np.abs(fd).max())


def test_point_interaction_matrix_formula_and_validation() -> None:
    x, y, z = 0.2, -0.1, 1.5
    J = point_interaction_matrix(np.array([[160 + 400 * x, 120 + 380 * y]]), np.array([z]), K)
    row_x = 400 * np.array([1 / z, 0, -x / z, -x * y, 1 + x**2, -y])
    row_y = 380 * np.array([0, 1 / z, -y / z, -(1 + y**2), x * y, x])
    np.testing.assert_allclose(J, np.vstack([row_x, row_y]))
    uv, d = np.array([[100.0, 100.0]]), np.array([1.0])
    with pytest.raises(ValueError, match="depths must be positive"):
        point_interaction_matrix(uv, np.array([0.0]), K)
    with pytest.raises(ValueError, match="depths"):
        point_interaction_matrix(uv, np.array([1.0, 2.0]), K)
    with pytest.raises(ValueError, match="finite"):
        point_interaction_matrix(np.array([[np.nan, 1.0]]), d, K)
    with pytest.raises(ValueError, match="points_px"):
        point_interaction_matrix(np.zeros((2, 3)), np.ones(2), K)
    with pytest.raises(ValueError, match="K"):
        point_interaction_matrix(uv, d, np.eye(2))


def test_velocity_transform_maps_robot_screw_to_camera_screw() -> None:
    rng = np.random.default_rng(1)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    t = rng.normal(size=3)
    p_robot = rng.normal(size=(6, 3))
    v_r, w_r = rng.normal(size=3), rng.normal(size=3)
    pdot_robot = v_r + np.cross(w_r, p_robot)
    Vc = velocity_transform(R, t) @ np.concatenate([v_r, w_r])
    p_cam = p_robot @ R.T + t
    np.testing.assert_allclose(Vc[:3] + np.cross(Vc[3:], p_cam), pdot_robot @ R.T, atol=1e-12)
    np.testing.assert_allclose(skew(t) @ v_r, np.cross(t, v_r))
    with pytest.raises(ValueError, match="rotation"):
        velocity_transform(2 * np.eye(3), t)


CAM_P = np.array([[0.1, -0.2, 1.0], [0.0, 0.0, 2.0]])
CAM_UV, CAM_Z = np.array([[100.0, 100.0], [150.0, 90.0]]), np.array([1.0, 2.0])


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: project_points(np.zeros((4, 2)), K),
            r"^points_cam must have shape \(N, 3\), got \(4, 2\)$",
        ),
        (lambda: project_points(CAM_P, np.eye(2)), r"^K must have shape \(3, 3\), got \(2, 2\)$"),
        (lambda: project_points(CAM_P, np.full((3, 3), np.inf)), r"^K must be finite$"),
        (lambda: project_points([[0.0, 0.0, np.nan]], K), r"^points_cam must be finite$"),
        (lambda: project_points([[0.1, 0.0, 0.0]], K), r"^points_cam must have positive depth"),
        (lambda: project_points([[0.1, 0.0, -1.0]], K), r"^points_cam must have positive depth"),
        (
            lambda: point_interaction_matrix(np.zeros((2, 3)), CAM_Z, K),
            r"^points_px must have shape \(N, 2\), got \(2, 3\)$",
        ),
        (
            lambda: point_interaction_matrix(CAM_UV, np.ones(3), K),
            r"^depths must have shape \(2\), got \(3,\)$",
        ),
        (lambda: point_interaction_matrix(CAM_UV, [1.0, np.nan], K), r"^depths must be finite$"),
        (lambda: skew([1.0, 2.0]), r"^v must have shape \(3\), got \(2,\)$"),
        (lambda: skew([1.0, np.inf, 2.0]), r"^v must be finite$"),
        (
            lambda: velocity_transform(np.eye(2), np.zeros(3)),
            r"^R must have shape \(3, 3\), got \(2, 2\)$",
        ),
        (
            lambda: velocity_transform(np.eye(3), np.zeros(2)),
            r"^t must have shape \(3\), got \(2,\)$",
        ),
        (lambda: velocity_transform(np.full((3, 3), np.nan), np.zeros(3)), r"^R must be finite$"),
        (lambda: velocity_transform(np.eye(3), [0.0, np.nan, 0.0]), r"^t must be finite$"),
    ],
)
def test_camera_argument_checks_name_the_argument_and_its_shape(
    call: Callable[[], object], message: str
) -> None:
    with pytest.raises(ValueError, match=message):
        call()


@pytest.mark.parametrize(
    ("entry", "value", "message"),
    [
        ((2, 0), 1.0, "be upper triangular"),
        ((2, 1), 1.0, "be upper triangular"),
        ((2, 2), 2.0, "be upper triangular"),
        ((2, 2), 1.0 + 1e-11, "be upper triangular"),
        ((1, 0), 1.0, "be upper triangular"),
        ((0, 0), 0.0, "have positive focal lengths"),
        ((0, 0), -400.0, "have positive focal lengths"),
        ((1, 1), 0.0, "have positive focal lengths"),
        ((1, 1), -380.0, "have positive focal lengths"),
    ],
)
def test_intrinsics_must_be_upper_triangular_with_positive_focal_lengths(
    entry: tuple[int, int], value: float, message: str
) -> None:
    bad = K.copy()
    bad[entry] = value
    with pytest.raises(ValueError, match="^K must " + message):
        project_points(CAM_P, bad)
    with pytest.raises(ValueError, match="^K must " + message):
        point_interaction_matrix(CAM_UV, CAM_Z, bad)


@pytest.mark.parametrize(
    "k",
    [
        K,
        np.array([[0.5, 0.0, 0.01], [0.0, 0.8, -0.02], [0.0, 0.0, 1.0]]),  # focal lengths < 1
        np.array([[400.0, 0.0, 160.0], [0.0, 380.0, 120.0], [0.0, 0.0, 1.0 + 1e-13]]),
    ],
)
def test_project_points_agrees_with_opencv(k: F) -> None:
    rng = np.random.default_rng(4)
    P = np.column_stack([rng.uniform(-0.5, 0.5, (8, 2)), rng.uniform(0.3, 3.0, 8)])
    ref, _ = cv2.projectPoints(P, np.zeros(3), np.zeros(3), k, None)
    np.testing.assert_allclose(project_points(P, k), ref[:, 0], rtol=1e-12, atol=1e-12)
    J = point_interaction_matrix(project_points(P, k), P[:, 2], k)
    assert J.shape == (16, 6) and np.all(np.isfinite(J))


def test_integer_arguments_are_read_as_floats() -> None:
    """Any real dtype is read as float64: a uint8 vector's negatives do not wrap round."""
    np.testing.assert_array_equal(skew(np.array([1, 2, 3], np.uint8)), skew([1.0, 2.0, 3.0]))
    t = np.array([1, 0, 2], np.uint8)
    np.testing.assert_array_equal(
        velocity_transform(np.eye(3), t), velocity_transform(np.eye(3), t.astype(float))
    )


def test_velocity_transform_takes_rotations_to_1e_6_and_refuses_others() -> None:
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    R = q * np.sign(np.linalg.det(q))
    t = rng.normal(size=3)
    rounded = R + rng.uniform(-2e-7, 2e-7, (3, 3))  # R R^T off I by about 1e-7
    assert 1e-8 < np.abs(rounded @ rounded.T - np.eye(3)).max() < 1e-6
    T = velocity_transform(rounded, t)
    np.testing.assert_array_equal(T[:3, :3], rounded)
    np.testing.assert_array_equal(T[3:, 3:], rounded)
    np.testing.assert_allclose(T[:3, 3:], np.cross(t, rounded.T).T, atol=1e-15)  # [t]x R
    np.testing.assert_array_equal(T[3:, :3], np.zeros((3, 3)))
    for bad in (1.01 * R, R + 0.3 * np.outer([1, 0, 0], [0, 1, 0]), -R, np.diag([1.0, 1.0, -1.0])):
        with pytest.raises(ValueError, match=r"^R must be a rotation matrix$"):
            velocity_transform(bad, t)


# ----------------------------------------------------------------------------- invariants
def test_canonical_homography() -> None:
    pts = np.array([[12.0, 30.0], [20.0, 90.0], [85.0, 100.0], [70.0, 20.0]])
    T = canonical_homography(pts)
    assert T[2, 2] == 1.0
    mapped = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), T).reshape(-1, 2)
    np.testing.assert_allclose(mapped, [[0, 0], [0, 1], [1, 1], [1, 0]], atol=1e-9)
    unit = np.array([[0, 0], [0, 1], [1, 1], [1, 0]], np.float32)
    T_cv = cv2.getPerspectiveTransform(pts.astype(np.float32), unit)
    np.testing.assert_allclose(T, T_cv, rtol=1e-4, atol=1e-6)
    with pytest.raises(ValueError, match="collinear"):
        canonical_homography(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 5.0]]))
    with pytest.raises(ValueError):
        canonical_homography(np.zeros((3, 2)))


def test_cross_ratio_projective_invariance() -> None:
    rng = np.random.default_rng(2)
    s = np.array([0.0, 1.3, 2.1, 4.0])
    pts = np.array([3.0, -1.0]) + s[:, None] * np.array([0.6, 0.8])
    I0 = cross_ratio(*pts)
    assert I0 == pytest.approx((2.1 * 2.7) / (0.8 * 4.0), rel=1e-12)
    for _ in range(5):
        H = np.eye(3) + 0.1 * rng.normal(size=(3, 3))
        q = cv2.perspectiveTransform(pts.reshape(-1, 1, 2), H).reshape(-1, 2)
        assert cross_ratio(*q) == pytest.approx(I0, abs=1e-9)
    with pytest.raises(ValueError, match="collinear"):
        cross_ratio([0, 0], [1, 0], [2, 0.5], [3, 0])
    with pytest.raises(ValueError, match="distinct"):
        cross_ratio([0, 0], [1, 0], [1, 0], [3, 0])
    with pytest.raises(ValueError):
        cross_ratio([0, 0, 0], [1, 0], [2, 0], [3, 0])


@pytest.mark.parametrize(
    ("a", "b", "c", "d", "tol", "expected"),
    [
        ([0, 0], [0.25, 0], [0.5, 0], [1, 0], 1e-6, 1.5),  # a spread of exactly 1
        (
            [100, 100],
            [200, 100 + 1e-5],
            [300, 100],
            [500, 100],
            1e-6,
            1.5,
        ),  # 1e-5 px < tol x 400 px
        (
            [0, 0],
            [1, 0],
            [2, 0.5],
            [4, 0],
            0.125,
            np.sqrt(4.25) * 3 / (np.sqrt(1.25) * 4),
        ),  # = tol x spread
        (
            [0, 0],
            [0.5 + 2**-20, 0],
            [2, 0],
            [4, 0],
            0.125,
            2 * 3.5 / (1.5 * 4),
        ),  # just over tol x spread apart
    ],
)
def test_cross_ratio_tolerances_scale_with_the_spread(
    a: list[float], b: list[float], c: list[float], d: list[float], tol: float, expected: float
) -> None:
    """Collinear: no point farther than tol x spread from the line; distinct: no two closer
    than that (the spread being the largest distance between two of the points)."""
    assert cross_ratio(a, b, c, d, tol=tol) == pytest.approx(expected, rel=1e-4)


@pytest.mark.parametrize(
    ("points", "tol", "message"),
    [
        (
            ([100, 100], [100 + 1e-5, 100], [250, 100], [500, 100]),
            1e-6,
            "distinct",
        ),  # 1e-5 px < 4e-4 px
        (([0, 0], [0.5, 0], [2, 0], [4, 0]), 0.125, "distinct"),  # exactly tol x spread apart
        (([0, 0], [1, 0], [2, 0.5 + 2**-20], [4, 0]), 0.125, "collinear"),
        (
            ([100, 100], [200, 100.001], [300, 100], [500, 100]),
            1e-6,
            "collinear",
        ),  # 1e-3 px > 4e-4 px
        (([0, 0, 0], [1, 0], [2, 0], [3, 0]), 1e-6, r"^a must be a finite 2-vector"),
        (([0, 0], [1, 0], [2, 0], [3, np.nan]), 1e-6, r"^d must be a finite 2-vector"),
        (([0, 0], [1, 0], [2, None], [3, 0]), 1e-6, r"^c must be a finite 2-vector"),
    ],
)
def test_cross_ratio_refuses(points: tuple[list[float], ...], tol: float, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        cross_ratio(*points, tol=tol)


def test_cross_ratio_reads_integer_pixels_as_floats() -> None:
    pts = np.array([[10, 200], [40, 160], [70, 120], [130, 40]], np.uint8)  # on one line
    assert cross_ratio(*pts) == pytest.approx(cross_ratio(*pts.astype(float)), rel=1e-12)
    assert cross_ratio(*pts) == pytest.approx((60 * 90) / (30 * 120), rel=1e-12)


# ----------------------------------------------------------------------------- correspondence
UNIT = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])


def general_points(rng: np.random.Generator, k: int) -> F:
    """2k points around a circle, radius jittered: no three collinear."""
    th = np.sort(rng.uniform(0, 2 * np.pi, 2 * k))
    r = rng.uniform(60, 100, 2 * k)
    return np.column_stack([200 + r * np.cos(th), 150 + r * np.sin(th)])


def dlt_homography(src: F, dst: F) -> F:
    """The homography of four point pairs as the null vector (SVD) of the 8 x 9 DLT system."""
    rows = []
    for (x, y), (u, v) in zip(src, dst, strict=True):
        rows.append([x, y, 1, 0, 0, 0, -u * x, -u * y, -u])
        rows.append([0, 0, 0, x, y, 1, -v * x, -v * y, -v])
    return np.linalg.svd(np.array(rows))[2][-1].reshape(3, 3)


def apply_h(H: F, q: F) -> F:
    h = np.column_stack([q, np.ones(len(q))]) @ H.T
    return np.asarray(h[:, :2] / h[:, 2:], dtype=np.float64)


def reference_mismatch(p: F, t: F) -> float:
    """Eq. 4.10-4.11 independently: for each base j, the homography of points 2j..2j+3 onto
    the unit square applied to all points, the squared distances summed; the mean over j."""
    k = len(p) // 2
    total = 0.0
    for j in range(k):
        four = [(2 * j + i) % (2 * k) for i in range(4)]
        a, b = (apply_h(dlt_homography(q[four], UNIT), q) for q in (p, t))
        total += float(((a - b) ** 2).sum())
    return total / k


@pytest.mark.parametrize("k", [3, 4, 5])
def test_canonical_mismatch_is_the_mean_over_the_k_frames(k: int) -> None:
    rng = np.random.default_rng(k)
    p, t = general_points(rng, k), general_points(rng, k)
    ref = reference_mismatch(p, t)
    assert ref > 1e-3
    for layout in (p, p.reshape(k, 2, 2), p.ravel()):  # (2k, 2), (k, 2, 2), (4k,)
        assert canonical_mismatch(layout, t) == pytest.approx(ref, rel=1e-8)
        assert canonical_mismatch(t, layout) == pytest.approx(ref, rel=1e-8)
        shifts = cyclic_mismatches(layout, t)
        assert shifts.shape == (k,)
        for j in range(k):
            assert shifts[j] == pytest.approx(
                reference_mismatch(np.roll(p, -2 * j, axis=0), t), rel=1e-8
            )
        ordered, best = order_by_canonical_frame(layout, t)
        j = int(np.argmin(shifts))
        np.testing.assert_array_equal(ordered, np.roll(p, -2 * j, axis=0))
        assert best == shifts[j]
    for base in range(k):
        c = canonical_points(p, base)
        assert c.shape == (2 * k, 2)
        four = [(2 * base + i) % (2 * k) for i in range(4)]
        np.testing.assert_allclose(c[four], UNIT, atol=1e-9)
        np.testing.assert_allclose(
            c, apply_h(dlt_homography(p[four], UNIT), p), rtol=1e-9, atol=1e-9
        )


@pytest.mark.parametrize(
    "bad",
    [
        np.zeros((6, 1, 2)),  # OpenCV's contour layout is not a bitangent one
        np.zeros((3, 4)),
        np.zeros((3, 2, 2, 1)),
        np.zeros((7, 2)),  # an odd number of points
        np.zeros((6, 3)),
        np.zeros(5),
        np.zeros(18),  # 9 points
        np.zeros((4, 2)),  # k = 2
        np.zeros((2, 2, 2)),
    ],
)
def test_correspondence_refuses_other_layouts_naming_the_argument(bad: F) -> None:
    good = general_points(np.random.default_rng(0), 3)
    message = r"must be the tangent points of k >= 3 bitangents, \(2k, 2\), \(k, 2, 2\) or \(4k,\)"
    with pytest.raises(ValueError, match="^points " + message):
        canonical_mismatch(bad, good)
    with pytest.raises(ValueError, match="^taught " + message):
        canonical_mismatch(good, bad)
    with pytest.raises(ValueError, match="^points " + message):
        cyclic_mismatches(bad, good)
    with pytest.raises(ValueError, match="^points " + message):
        order_by_canonical_frame(bad, good)


def test_correspondence_refuses_missing_values_and_points_at_infinity() -> None:
    good = general_points(np.random.default_rng(0), 3)
    missing = good.tolist()
    missing[4][1] = None
    for call in (canonical_mismatch, cyclic_mismatches, order_by_canonical_frame):
        with pytest.raises(ValueError, match=r"^points must be finite$"):
            call(missing, good)
    with pytest.raises(ValueError, match=r"^taught must be finite$"):
        canonical_mismatch(good, missing)
    # the base's four points the image of the unit square under G, a fifth that of a point at
    # infinity: the canonical frame (G^-1) sends it to infinity
    G = np.array([[80.0, 10.0, 100.0], [-5.0, 90.0, 120.0], [0.3, 0.2, 1.0]])
    h = np.column_stack([UNIT, np.ones(4)]) @ G.T
    far = G @ [1.0, -1.0, 0.0]
    p = np.vstack([h[:, :2] / h[:, 2:], far[:2] / far[2], [150.0, 60.0]])
    with pytest.raises(ValueError, match="infinity"):
        canonical_points(p, 0)
    with pytest.raises(ValueError, match="infinity"):
        canonical_mismatch(p, good)


def test_a_two_level_image_without_anti_aliasing_gives_its_contour() -> None:
    """Otsu's level of a two-level image is the dark value itself: the shape's pixels are at
    the level, and dark, so its edge is kept (it used to give no contour at all)."""
    img = np.full((120, 160), 230, np.uint8)
    cv2.circle(img, (80, 60), 30, 30, -1)
    contour = shape_contour(img)
    assert contour is not None and len(contour) > 100
    radius = np.hypot(contour[:, 0] - 80, contour[:, 1] - 60)
    assert np.abs(radius - 30.5).max() < 1.0  # the disc's edge, half a pixel out
    assert shape_features(img).size == 0  # a disc has no concavity
