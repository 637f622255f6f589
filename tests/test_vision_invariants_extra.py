"""More of uvs_gym.vision's invariants, tracking and recognition: the canonical frame's
degeneracy test and dtypes, rescale's border crops and interpolation, and the registration's
refinement steps."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.sim.shapes import three_concavity_shape
from uvs_gym.vision import (
    ShapeSignature,
    WindowTracker,
    canonical_homography,
    recognition,
    shape_signature,
    signature_distance,
    tracking,
)
from uvs_gym.vision.recognition import _refine, _resample

F = NDArray[np.float64]
UNIT = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])


def mapped(T: F, p: F) -> F:
    q = np.column_stack([p, np.ones(len(p))]) @ T.T
    return np.asarray(q[:, :2] / q[:, 2:], dtype=np.float64)


# ----------------------------------------------------------------------------- canonical frame
def test_canonical_homography_reads_integer_pixels_as_floats() -> None:
    """uint8 and int16 points give the float64 result (no wrap-round in the collinearity test:
    in uint8, 16 x (0 - 16) would be 0)."""
    pts = np.array([[0, 0], [0, 16], [16, 16], [16, 0]])
    T = canonical_homography(pts.astype(np.float64))
    np.testing.assert_allclose(mapped(T, pts.astype(float)), UNIT, atol=1e-12)
    for dtype in (np.uint8, np.int16):
        np.testing.assert_array_equal(canonical_homography(pts.astype(dtype)), T)


def test_canonical_homography_collinearity_threshold_is_relative_to_the_spread() -> None:
    """Three points count as collinear when |(b - a) x (c - a)| is at most `tol` times the
    largest squared distance of a point from the centroid: the bound sits at that ratio, at
    any position and scale of the points, and exactly collinear points are refused at tol 0."""
    base = np.array([[3.0, 7.0], [13.0, 7.5], [23.0, 8.3], [9.0, 30.0]])  # 3 nearly collinear
    for scale, offset in ((1.0, (0.0, 0.0)), (1e-6, (5.0, 3.0)), (40.0, (-700.0, 250.0))):
        p = base * scale + offset
        spread2 = float(np.max(np.sum((p - p.mean(axis=0)) ** 2, axis=1)))
        crosses = []
        for i in range(4):
            a, b, c = np.delete(p, i, axis=0)
            u, v = b - a, c - a
            crosses.append(abs(u[0] * v[1] - u[1] * v[0]))
        ratio = min(crosses) / spread2
        T = canonical_homography(p, tol=ratio * 0.999)
        np.testing.assert_allclose(mapped(T, p), UNIT, atol=1e-7)
        with pytest.raises(ValueError, match="collinear"):
            canonical_homography(p, tol=ratio * 1.001)
    line = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [0.0, 5.0]])
    with pytest.raises(ValueError, match="collinear"):
        canonical_homography(line, tol=0.0)


def test_canonical_homography_of_a_tiny_square() -> None:
    """A square of side 1e-6 is no degenerate shape: the default tolerance is relative."""
    p = UNIT * 1e-6 + [5.0, 3.0]
    np.testing.assert_allclose(mapped(canonical_homography(p), p), UNIT, atol=1e-6)


# ----------------------------------------------------------------------------- rescale
def smooth_scene(size: tuple[int, int], seed: int = 4) -> NDArray[np.float32]:
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.standard_normal((size[1], size[0])).astype(np.float32), (0, 0), 2.0)
    return (128.0 + 60.0 * np.clip(tex / tex.std(), -2.0, 2.0)).astype(np.float32)


def as_u8(a: NDArray[np.float32]) -> NDArray[np.uint8]:
    return np.clip(np.rint(a), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("distance", [14.5, 17.3])
def test_rescale_treats_the_four_borders_alike(distance: float) -> None:
    """Zooming 2X onto a point `distance` px from a border, so that the scaled template is cut
    to fit around the guess: the point found next to the right (bottom) border is the mirror
    image of the one found next to the left (top) border in the mirrored images."""
    size = (320, 240)
    scene = smooth_scene((640, 480))
    c0 = np.array([80.0, 120.0])
    target = np.array([distance, 131.0])
    first = as_u8(cv2.resize(scene, size, interpolation=cv2.INTER_AREA))
    m = np.array([[2.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    m[:, 2] = target - 2.0 * c0
    after = as_u8(
        cv2.warpAffine(
            cv2.resize(scene, size, interpolation=cv2.INTER_AREA), m, size, flags=cv2.INTER_CUBIC
        )
    )
    found = []
    for transpose, flip in ((False, False), (False, True), (True, False), (True, True)):
        f, a, c, g = first, after, c0.copy(), target + [0.0, 1.0]  # (off along the border)
        if transpose:  # the left border becomes the top one
            f, a, c, g = f.T, a.T, c[::-1], g[::-1]
        if flip:  # ... and the right (bottom) one
            axis = 0 if transpose else 1
            f, a = np.flip(f, axis), np.flip(a, axis)
            c[1 - axis], g[1 - axis] = (
                f.shape[axis] - 1 - c[1 - axis],
                f.shape[axis] - 1 - g[1 - axis],
            )
        tracker = WindowTracker(window=21, search=5)
        tracker.init(np.ascontiguousarray(f), c)
        r = tracker.rescale(np.ascontiguousarray(a), g, 2.0)
        assert r is not None, (transpose, flip)
        if flip:
            r[1 - axis] = f.shape[axis] - 1 - r[1 - axis]
        found.append(r[::-1] if transpose else r)
    assert np.abs(found[0] - target).max() < 0.2
    for r in found[1:]:
        np.testing.assert_allclose(r, found[0], atol=1e-5)


def test_rescale_interpolates_zooming_in_and_averages_zooming_out(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The template is scaled bilinearly for a ratio of 1 and above (the pixels of a zoomed-in
    view sample the scene more finely), by area averaging below 1 (each pixel of a zoomed-out
    view averages several: see test_tracking)."""
    seen: list[int] = []
    resize = cv2.resize

    def spy(src: NDArray[np.float32], dsize: tuple[int, int], **kw: int) -> NDArray[np.float32]:
        seen.append(kw["interpolation"])
        return np.asarray(resize(src, dsize, **kw))

    image = as_u8(smooth_scene((320, 240)))
    monkeypatch.setattr(tracking.cv2, "resize", spy)
    for ratio in (0.5, 0.99, 1.0, 1.01, 1.5, 1.99, 2.0, 3.0):
        tracker = WindowTracker(window=21, search=5)
        tracker.init(image, (160.0, 120.0))
        tracker.rescale(image, (160.0, 120.0), ratio)
    area, linear = cv2.INTER_AREA, cv2.INTER_LINEAR
    assert seen == [area, area, linear, linear, linear, linear, linear, linear]


# ----------------------------------------------------------------------------- registration
def test_the_best_relabelling_is_refined_again(monkeypatch: pytest.MonkeyPatch) -> None:
    """signature_distance refines each relabelling it keeps REFINE_ITERS more times: with
    no steps per relabelling, that refinement alone brings a noise-free projective view of the
    taught plate to under half the tangent-point registration's distance."""
    outline = three_concavity_shape().outline  # (m)
    plane = np.array([[900.0, 60.0, 160.0], [-40.0, 950.0, 120.0], [0.4, -0.3, 1.0]])
    taught = shape_signature(_resample(cv2.perspectiveTransform(outline[None], plane)[0], 900))
    H = np.array([[1000.0, -80.0, 150.0], [90.0, 1020.0, 110.0], [-0.3, 0.5, 1.0]])
    seen = _resample(cv2.perspectiveTransform(outline[None], H)[0], 900)
    monkeypatch.setattr(recognition, "SHIFT_ITERS", 0)
    monkeypatch.setattr(recognition, "REFINE_ITERS", 0)
    unrefined = signature_distance(seen, taught)
    monkeypatch.setattr(recognition, "REFINE_ITERS", 2)
    refined = signature_distance(seen, taught)
    assert refined < 0.5 * unrefined, (refined, unrefined)


def test_refine_weighs_samples_by_distance_not_by_segment_length() -> None:
    """The Gauss-Newton steps minimise the samples' distances to the lines of their closest
    segments: cutting the taught curve's segments into uneven pieces, which moves no point of
    the curve, leaves the fitted homography as it was."""
    rng = np.random.default_rng(5)
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    curve = 0.5 * np.column_stack([np.cos(t), 0.8 * np.sin(t)]) + 0.5
    nxt = np.roll(curve, -1, axis=0)
    cut = np.empty((180, 2))
    cut[0::3], cut[1::3], cut[2::3] = (
        curve,
        curve + 0.05 * (nxt - curve),
        curve + 0.3 * (nxt - curve),
    )
    points = curve[:4]
    s = np.linspace(0, 2 * np.pi, 150, endpoint=False)
    samples = 200.0 * np.column_stack([np.cos(s) * 1.03, 0.8 * np.sin(s)]) + rng.normal(
        0, 2.0, (150, 2)
    )
    start = np.array([[1 / 400, 0.0, 0.5], [0.0, 1 / 400, 0.5], [0.0, 0.0, 1.0]])
    fits = [_refine(samples, start, ShapeSignature(c, points), 3)[1] for c in (curve, cut)]
    assert fits[0] is not None and fits[1] is not None
    np.testing.assert_allclose(fits[1], fits[0], rtol=1e-9, atol=1e-12)
