"""Contour helpers of uvs_gym.vision.bitangents: validation, orientation, concavities, and
`subpixel_contour` measured on row-constant images against a 1-D statement of its method."""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.vision import bitangents, subpixel_contour
from uvs_gym.vision.bitangents import _as_contour, _concavities, _signed_area2

F = NDArray[np.float64]
U8 = NDArray[np.uint8]
BITANGENTS = importlib.import_module("uvs_gym.vision.bitangents")  # the module, not the function


# ----------------------------------------------------------------------------- _as_contour
def test_as_contour_accepts_n2_and_n12_int_and_float_from_3_points() -> None:
    """(N, 2) and (N, 1, 2), any integer or float dtype, give the same float64 (N, 2) copy;
    three points are enough."""
    tri = np.array([[0, 0], [5, 1], [2, 7]])
    for dtype in (np.uint8, np.int16, np.int64, np.float16, np.float32, np.float64):
        for a in (tri.astype(dtype), tri.astype(dtype).reshape(-1, 1, 2)):
            c = _as_contour(a)
            assert c.dtype == np.float64 and c.shape == (3, 2)
            np.testing.assert_array_equal(c, tri)
    assert bitangents(tri.astype(np.float32)).shape == (0, 2, 2)  # a triangle: convex


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        (np.zeros((4, 3, 2)), r"^contour must have shape \(N, 2\) or \(N, 1, 2\), got \(4, 3, 2\)"),
        (np.zeros((4, 1, 3)), r"^contour must have shape"),
        (np.zeros((4, 2), bool), r"^contour must be integer or float, got dtype bool"),
        (np.zeros((4, 2), complex), r"^contour must be integer or float, got dtype complex128"),
        (np.array([[0.0, 0.0], [1.0, np.nan], [2.0, 3.0]]), r"^contour must be finite$"),
        (np.zeros((2, 2)), r"^contour needs at least 3 points, got 2$"),
    ],
)
def test_as_contour_refuses_other_shapes_dtypes_and_sizes(
    bad: NDArray[np.generic], message: str
) -> None:
    """Each refusal names what is wrong; bitangents passes it on."""
    for f in (_as_contour, bitangents):
        with pytest.raises(ValueError, match=message):
            f(bad)


# ----------------------------------------------------------------------------- _signed_area2
def test_signed_area2_is_twice_the_shoelace_area() -> None:
    """Twice the signed area, the closing edge included, for either orientation and any start."""
    rng = np.random.default_rng(0)
    for n in (3, 4, 7):
        c = rng.uniform(-50.0, 80.0, (n, 2))
        x, y = c[:, 0], c[:, 1]
        expected = float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))
        assert _signed_area2(c) == pytest.approx(expected, rel=1e-12, abs=1e-9)
        assert _signed_area2(c[::-1]) == pytest.approx(-expected, rel=1e-12, abs=1e-9)
    rect = np.array([[2.0, 3.0], [2.0, 8.0], [7.0, 8.0], [7.0, 3.0]])  # 5 x 5, y down
    assert _signed_area2(rect) == -50.0  # counter-clockwise as displayed: negative
    assert _signed_area2(np.roll(rect, 1, axis=0)) == -50.0


# ----------------------------------------------------------------------------- _concavities
def notched_square(depth: int, side: int = 40) -> NDArray[np.int64]:
    """Integer display-CCW square (negative area), every pixel of its boundary, whose top edge
    has a V notch `depth` px deep at its middle."""
    half = side // 2
    pts = [(x, depth - depth * abs(x - half) // half) for x in range(side + 1)]  # the top
    pts += [(side, y) for y in range(1, side)]
    pts += [(x, side) for x in range(side, 0, -1)]
    pts += [(0, y) for y in range(side, 0, -1)]
    c = np.array(pts[::-1], dtype=np.int64)  # reversed: negative area
    assert _signed_area2(c.astype(float)) < 0
    return c


def test_concavities_gives_hull_vertex_indices_and_the_exact_depth() -> None:
    """One V notch: its start and end are the hull vertices either side (the square's top
    corners, in traversal order), its depth the notch's, in px."""
    c = notched_square(10)
    start, end, depth = _concavities(c.astype(float), 1.0)
    assert start.dtype == np.intp and end.dtype == np.intp and depth.dtype == np.float64
    np.testing.assert_array_equal(c[start], [[40, 0]])
    np.testing.assert_array_equal(c[end], [[0, 0]])
    np.testing.assert_array_equal(depth, [10.0])


def test_concavities_of_degenerate_contours_are_empty_with_the_same_types() -> None:
    """Fewer than 3 distinct rounded points, or all of them on a line: no concavity, as empty
    index and depth arrays of the types a real concavity has."""
    for c in (
        np.array([[0.0, 0.0], [0.2, 0.1], [0.1, 0.3]]),  # one pixel once rounded
        np.array([[0.0, 0.0], [5.0, 0.0], [10.0, 0.0], [5.0, 0.0]]),  # a line, back and forth
        np.array([[0.0, 0.0], [10.0, 0.0], [3.0, 4.0]]),  # a triangle
    ):
        start, end, depth = _concavities(c, 1.0)
        for a, dtype in ((start, np.intp), (end, np.intp), (depth, np.float64)):
            assert a.dtype == dtype and a.shape == (0,)
        assert bitangents(c).shape == (0, 2, 2)


def test_a_notch_exactly_min_depth_deep_counts_and_zero_depth_never_does() -> None:
    """`min_depth` is inclusive (1 px and 10 px notches at min_depth 1 and 10); a straight side
    sampled at every pixel has no concavity even at min_depth 0."""
    for depth in (1, 10):
        c = notched_square(depth)
        assert bitangents(c, min_depth=float(depth)).shape == (1, 2, 2)
        assert bitangents(c, min_depth=depth + 1 / 128).shape == (0, 2, 2)
    square = notched_square(0)
    assert bitangents(square, min_depth=0.0).shape == (0, 2, 2)
    assert bitangents(square, min_depth=-1.0).shape == (0, 2, 2)
    # (999, 1) is 0.001 px inside the hull edge (0, 0)-(1000, 1): OpenCV reports depth 0
    dent = np.array([[0, 0], [999, 1], [1000, 1], [1000, 50], [0, 50]])
    assert bitangents(dent, min_depth=0.0).shape == (0, 2, 2)


def test_a_notched_triangle_has_its_bitangent() -> None:
    """A hull of exactly three vertices still bridges a concavity."""
    tri = np.array(
        [[0, 60], [60, 60], [30, 0]], dtype=float
    )  # display clockwise: bitangents reverses it
    side = np.linspace(tri[2], tri[0], 31)[:-1]
    side[15] += [12.0, 6.0]  # pulled in, towards the centre
    c = np.vstack(
        [np.linspace(tri[0], tri[1], 31)[:-1], np.linspace(tri[1], tri[2], 31)[:-1], side]
    )
    seg = bitangents(c)
    assert seg.shape == (1, 2, 2)
    # both tangent points on the notched side's line 2 x + y = 60 (the side is straight)
    np.testing.assert_allclose(seg[0] @ [2.0, 1.0], [60.0, 60.0], atol=1e-9)


# ----------------------------------------------------------------------------- subpixel_contour
# Row-constant images (each 1-D profile repeated over 16 rows, or columns) make the method of
# `subpixel_contour` a 1-D computation: the Sobel gradient is 4 (v[x+1] - v[x-1]) (mirrored at
# the image border), the profile along it the linear interpolation of the row (replicated past
# the border), and the edge t_first + the trapezoid integral of the dark fraction over the
# samples within 1.5 px of the mid-level crossing nearest the pixel.
ROWS, ROW = 16, 8


def method_1d(v: F, x: int, dark_below: float | None = None) -> tuple[float, bool]:
    """(edge position, kept) of pixel `x` of the row `v` by the documented method."""
    w = len(v)
    g = 4.0 * (v[x + 1 if x < w - 1 else w - 2] - v[x - 1 if x > 0 else 1])
    n = float(np.sign(g))  # no gradient: the dark side is read at the pixel itself
    t = np.arange(-3.0, 3.25, 0.5)
    p = np.interp(x + n * t, np.arange(w), v)
    lo, hi = p.min(), p.max()
    f = p - 0.5 * (lo + hi)
    rising = np.flatnonzero((f[:-1] < 0) & (f[1:] >= 0))
    cross = t[rising] - f[rising] / (f[rising + 1] - f[rising]) * 0.5
    ok = abs(g) > 8.0 and len(cross) > 0 and hi - lo > 4.0
    shift = 0.0
    if ok:
        c = cross[np.argmin(np.abs(cross))]
        win = np.abs(t - c) <= 1.5 + 1e-6
        shift = t[win][0] + np.trapezoid((hi - p[win]) / (hi - lo), dx=0.5)
    if dark_below is None:
        return x + n * shift, True
    back = np.rint((x + n * (shift - 1.5)) * 32) / 32  # remap interpolates on a 1/32-px grid
    return x + n * shift, bool(np.interp(back, np.arange(w), v) <= dark_below)


def area_step(edge: float, w: int, lo: float = 40.0, hi: float = 210.0) -> F:
    """Row of an area-sampled step: dark (`lo`) left of `edge`, light right, rounded to uint8."""
    cover = np.clip(edge - (np.arange(w) - 0.5), 0.0, 1.0)
    return np.rint(hi - (hi - lo) * cover)


def blurred_step(edge: float, w: int, sigma: float, lo: float = 40.0, hi: float = 210.0) -> F:
    x = np.linspace(-0.5, w - 0.5, 64 * w, endpoint=False) + 1 / 128
    fine = lo + (hi - lo) * 0.5 * (1 + np.tanh((x - edge) / sigma))
    return np.rint(fine.reshape(w, 64).mean(axis=1))


W = 24
PROFILES = {
    "sharp": area_step(10.37, W),
    "sharp, half a pixel": area_step(10.0, W),
    "sharp, low contrast": area_step(10.62, W, 100.0, 112.0),
    "sharp, 2 px from the border": area_step(2.3, W),
    "sharp, 1.4 px from the far border": area_step(W - 1.4, W),
    "blurred": blurred_step(11.2, W, 0.9),
    "blurred more": blurred_step(11.7, W, 1.6),
    "blurred, at the border": blurred_step(0.8, W, 1.2),
    "asymmetric": np.array([40.0] * 10 + [125, 200, 208] + [210.0] * (W - 13)),
    "a band at the mid level": np.array([40.0] * 10 + [125.0] * 3 + [210.0] * (W - 13)),
    "a second step 3.5 px on": np.array([40.0] * 10 + [150.0] * 3 + [210.0] * (W - 13)),
    "a thin dark line": 210.0
    - 170.0
    * np.clip(
        np.clip(12.6 - (np.arange(W) - 0.5), 0, 1) - np.clip(10.4 - (np.arange(W) - 0.5), 0, 1),
        0,
        1,
    ),
    "two dark levels": np.array([40.0] * 6 + [120.0] * 8 + [210.0] * (W - 14)),
    "a ramp of Sobel magnitude 8": np.clip(100.0 + np.arange(W) - 10, 98.0, 103.0),
    "a ramp of 1 per px": 80.0 + np.arange(W, dtype=float),
    "flat": np.full(W, 128.0),
}


def images_of(v: F) -> list[tuple[U8, F, bool]]:
    """(image, profile read along +x or +y, whether it runs along y) for the profile and its
    mirror image, along rows and along columns."""
    out = []
    for u in (v, v[::-1]):
        img = np.tile(u.astype(np.uint8), (ROWS, 1))
        out += [(img, u, False), (np.ascontiguousarray(img.T), u, True)]
    return out


@pytest.mark.parametrize("name", PROFILES)
def test_subpixel_contour_follows_its_method_on_row_constant_images(name: str) -> None:
    """Every pixel of the row at once: the positions, and which points a `dark_below` level
    keeps, are those of the 1-D method, for profiles along +-x and +-y."""
    for img, v, vertical in images_of(PROFILES[name]):
        xs = np.arange(W)
        pts = np.column_stack([xs, np.full(W, ROW)])
        if vertical:
            pts = pts[:, ::-1]
        got = subpixel_contour(img, pts)
        along, across = (1, 0) if vertical else (0, 1)
        expected = np.array([method_1d(v, x)[0] for x in xs])
        np.testing.assert_allclose(got[:, along], expected, atol=2e-4, rtol=0, err_msg=name)
        np.testing.assert_array_equal(got[:, across], ROW)
        for level in (60.0, 100.3, 125.1, 170.7):
            kept = np.array([method_1d(v, x, level)[1] for x in xs])
            np.testing.assert_allclose(
                subpixel_contour(img, pts, dark_below=level), got[kept], atol=0, rtol=0
            )


@pytest.mark.parametrize(
    ("edge", "lo", "hi"), [(10.37, 40, 210), (10.0, 40, 210), (10.81, 90, 180)]
)
def test_subpixel_contour_puts_a_sharp_edge_where_its_pixels_say(
    edge: float, lo: int, hi: int
) -> None:
    """An area-sampled step: the edge pixels either side move to the edge their dark fractions
    give (within 1e-4 px of it, itself within 1/255 px of the true edge)."""
    v = area_step(edge, W, lo, hi)
    exact = -0.5 + float(np.sum((hi - v) / (hi - lo)))
    assert abs(exact - edge) < 1 / 255
    img = np.tile(v.astype(np.uint8), (ROWS, 1))
    xs = np.arange(int(np.floor(edge)) - 1, int(np.floor(edge)) + 3)
    xs = xs[np.abs(np.roll(v, -1) - np.roll(v, 1))[xs] > 2]  # the pixels with a gradient
    got = subpixel_contour(img, np.column_stack([xs, np.full(len(xs), ROW)]))
    np.testing.assert_allclose(got[:, 0], exact, atol=1e-4)


@pytest.mark.parametrize("step", [0, 2, 4])
def test_a_strong_sobel_response_from_the_next_rows_alone_moves_nothing(step: int) -> None:
    """Bright pixels right of the point in the rows above and below give a Sobel magnitude of
    20 + 4 step, but the point's own profile rises by `step` <= 4 gray levels at most: kept."""
    img = np.full((20, 20), 100, np.uint8)
    img[9, 11:] += 10
    img[11, 11:] += 10
    img[10, 11:] += step
    got = subpixel_contour(img, np.array([[10, 10], [10, 4]]))
    np.testing.assert_array_equal(got, [[10.0, 10.0], [10.0, 4.0]])
    brighter = img.copy()
    brighter[10, 11:] = 106  # a rise of 6: moved
    assert subpixel_contour(brighter, np.array([[10, 10]]))[0, 0] != 10.0


def test_the_edge_window_includes_samples_on_its_bound(monkeypatch: pytest.MonkeyPatch) -> None:
    """The crossing of this profile is at -0.25 px, so its samples at -1.5 and +1.0 px lie
    exactly 1.25 px from it: with the window's half-width set to that, both are still in the
    window, which then holds the samples of the usual +-1.5 px one (the same edge)."""
    v = np.array([30.0] * 10 + [150.0, 200.0] + [210.0] * 8)
    img = np.tile(v.astype(np.uint8), (ROWS, 1))
    pts = np.array([[10, ROW]])
    usual = subpixel_contour(img, pts)
    np.testing.assert_allclose(usual[0, 0], method_1d(v, 10)[0], atol=2e-4)
    monkeypatch.setattr(BITANGENTS, "_EDGE_HALF_WIDTH", 1.25 - 1e-6)  # bound: 1.25
    np.testing.assert_array_equal(subpixel_contour(img, pts), usual)
