"""Tests of the reference paths and the midway-target interpolator (uvs_gym.trajectories)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from uvs_gym.trajectories import REFERENCES, MidwayTargets, ReferencePath, reference_path

F = NDArray[np.float64]
FPS = 30.0


def project(path: ReferencePath, q: F) -> tuple[F, F]:
    """Distance of each query point (M, 2) to the polyline, and the arc length of its foot."""
    v = np.vstack([path.points, path.points[:1]]) if path.closed else path.points
    a, b = v[:-1], v[1:]
    ab = b - a
    seg = np.linalg.norm(ab, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(seg)])[:-1]
    t = np.clip(np.einsum("msk,sk->ms", q[:, None, :] - a, ab) / seg**2, 0.0, 1.0)
    d = np.linalg.norm(a + t[..., None] * ab - q[:, None, :], axis=2)
    k = d.argmin(axis=1)
    rows = np.arange(len(q))
    return d[rows, k], cum[k] + t[rows, k] * seg[k]


def run(mt: MidwayTargets, n: int) -> F:
    return np.array([mt.advance() for _ in range(n)])


@pytest.mark.parametrize("name", REFERENCES)
def test_targets_lie_on_the_path_n_p_apart(name: str) -> None:
    path = reference_path(name)
    n_p = 1.7
    mt = MidwayTargets(path, n_p, FPS)
    assert mt.speed_px_s == pytest.approx(n_p * FPS)
    q = np.vstack([mt.current, run(mt, mt.frames_per_lap - 1)])  # one lap, start included
    dist, s = project(path, q)
    assert dist.max() < 1e-9
    np.testing.assert_allclose(np.diff(s), n_p, atol=1e-9)  # arc length n_p per frame
    np.testing.assert_allclose(s[0], 0.0, atol=1e-12)


@settings(max_examples=25, deadline=None)
@given(name=st.sampled_from(REFERENCES), n_p=st.floats(0.3, 40.0))
def test_targets_on_path_any_step(name: str, n_p: float) -> None:
    path = reference_path(name)
    mt = MidwayTargets(path, n_p, FPS)
    q = run(mt, mt.frames_per_lap + 3)
    dist, _ = project(path, q)
    assert dist.max() < 1e-9
    assert mt.done


def test_square_turns_its_corners_counter_clockwise() -> None:
    path = reference_path("square")
    c = np.array([159.5, 119.5])
    corners = c + 45.0 * np.array([[-1, -1], [-1, 1], [1, 1], [1, -1], [-1, -1]])  # TL BL BR TR
    np.testing.assert_allclose(path.points, corners[:4])
    assert path.length == pytest.approx(360.0)
    mt = MidwayTargets(path, 2.5, FPS)  # 2.5 divides the 90 px side
    q = np.vstack([mt.current, run(mt, mt.frames_per_lap + 1)])
    assert mt.frames_per_lap == 144
    for k, corner in zip(range(0, 145, 36), corners, strict=True):
        np.testing.assert_allclose(q[k], corner, atol=1e-9)
        if k > 0:
            v1, v2 = q[k] - q[k - 1], q[k + 1] - q[k]
            cos = v1 @ v2 / (np.linalg.norm(v1) * np.linalg.norm(v2))
            assert math.degrees(math.acos(cos)) == pytest.approx(90.0)
            # y points down, so a negative cross product turns counter-clockwise as displayed
            assert v1[0] * v2[1] - v1[1] * v2[0] < 0.0
    assert q[1, 1] > q[0, 1] and q[1, 0] == pytest.approx(q[0, 0])  # first move: down


def test_circle_closes_at_the_radius() -> None:
    path = reference_path("circle")
    c, r, n_p = np.array([159.5, 119.5]), 45.0, 3.1
    np.testing.assert_allclose(path.points[0], c + [r, 0.0])  # rightmost point
    mt = MidwayTargets(path, n_p, FPS)
    start = mt.current.copy()
    q = run(mt, mt.frames_per_lap - 1)
    assert not mt.done
    assert q[0, 1] < start[1]  # counter-clockwise as displayed: up first
    last = mt.advance()
    assert mt.done
    assert np.linalg.norm(last - start) <= n_p
    assert np.linalg.norm(last - start) > 0.0  # 3.1 does not divide the perimeter
    radii = np.linalg.norm(np.vstack([q, last]) - c, axis=1)
    np.testing.assert_allclose(radii, r, atol=1e-3)  # chords of 0.25 px sag < 2e-4 px
    assert path.length == pytest.approx(2 * math.pi * r, rel=1e-5)
    assert not np.array_equal(mt.advance(), last)  # keeps going round


def test_sine_amplitude_period_and_open_end() -> None:
    path = reference_path("sine")
    c, amp, period = np.array([159.5, 119.5]), 30.0, 160.0
    x0, y0, x1, y1 = path.bounds()
    assert (x0, x1) == pytest.approx((c[0] - 80.0, c[0] + 80.0))
    assert (y0, y1) == pytest.approx((c[1] - amp, c[1] + amp), abs=1e-3)
    assert not path.closed
    np.testing.assert_allclose(path.points[0], [c[0] - 80.0, c[1]])
    np.testing.assert_allclose(path.points[-1], [c[0] + 80.0, c[1]], atol=1e-9)
    mt = MidwayTargets(path, 2.0, FPS)
    q = run(mt, mt.frames_per_lap)
    assert mt.done
    expect = c[1] - amp * np.sin(2 * np.pi * (q[:, 0] - x0) / period)
    np.testing.assert_allclose(q[:, 1], expect, atol=1e-2)
    assert q[0, 1] < c[1]  # rising first as displayed
    np.testing.assert_allclose(q[-1], path.points[-1], atol=1e-12)
    np.testing.assert_allclose(mt.advance(), path.points[-1], atol=1e-12)  # stays at the end
    assert mt.position == pytest.approx(path.length)


@pytest.mark.parametrize("name", REFERENCES)
def test_preview_equals_advancing_a_copy(name: str) -> None:
    mt = MidwayTargets(reference_path(name), 4.3, FPS)
    run(mt, mt.frames_per_lap - 5)  # the preview crosses the lap / end
    before = mt.position
    ahead = mt.preview(12)
    assert mt.position == before
    other = copy.deepcopy(mt)
    np.testing.assert_array_equal(ahead, run(other, 12))
    assert mt.preview(0).shape == (0, 2)
    mt.reset()
    assert mt.position == 0.0 and mt.frame == 0 and not mt.done
    np.testing.assert_array_equal(mt.current, mt.path.points[0])


@pytest.mark.parametrize(("name", "size"), [("square", 90.0), ("circle", 45.0), ("sine", 30.0)])
def test_defaults_fit_and_scale_with_the_image(name: str, size: float) -> None:
    small = reference_path(name)
    big = reference_path(name, width=640, height=480)
    assert small.fits(320, 240) and big.fits(640, 480)
    assert small.fits(320, 240, margin=20.0)
    ws, hs = np.subtract(small.bounds()[2:], small.bounds()[:2])
    wb, hb = np.subtract(big.bounds()[2:], big.bounds()[:2])
    assert (wb, hb) == pytest.approx((2 * ws, 2 * hs), rel=1e-4)
    assert big.length == pytest.approx(2 * small.length, rel=1e-4)
    assert hs == pytest.approx(2 * size if name != "square" else size, abs=1e-3)
    np.testing.assert_allclose(big.points.mean(axis=0), [319.5, 239.5], atol=1e-6)
    # size overrides the characteristic size; center moves the path
    half = reference_path(name, size=size / 2, center=(100.0, 100.0))
    _, hh = np.subtract(half.bounds()[2:], half.bounds()[:2])
    assert hh == pytest.approx(hs / 2, abs=1e-3)
    np.testing.assert_allclose(half.points.mean(axis=0), [100.0, 100.0], atol=1e-6)


def test_path_at_wraps_or_clips_and_fits() -> None:
    sq = reference_path("square")
    np.testing.assert_allclose(sq.at(sq.length + 10.0), sq.at(10.0))
    np.testing.assert_allclose(sq.at(-10.0), sq.at(sq.length - 10.0))
    np.testing.assert_allclose(sq.at(45.0), [114.5, 119.5])
    assert sq.at([0.0, 1.0, 2.0]).shape == (3, 2)
    sine = reference_path("sine")
    np.testing.assert_allclose(sine.at(-5.0), sine.points[0])
    np.testing.assert_allclose(sine.at(sine.length + 5.0), sine.points[-1])
    assert sq.bounds() == pytest.approx((114.5, 74.5, 204.5, 164.5))
    assert sq.fits(320, 240, margin=74.5) and not sq.fits(320, 240, margin=75.0)
    assert not sq.fits(200, 240)
    with pytest.raises(ValueError, match="finite"):
        sq.at(np.nan)
    with pytest.raises(ValueError, match="distinct"):
        ReferencePath("bad", np.array([[0.0, 0.0], [0.0, 0.0], [1.0, 1.0]]), closed=False)
    with pytest.raises(ValueError, match="shape"):
        ReferencePath("bad", np.zeros((1, 2)), closed=False)


def test_bad_inputs_raise() -> None:
    with pytest.raises(ValueError, match="square, circle, sine"):
        reference_path("triangle")
    with pytest.raises(
        ValueError, match=r"does not fit .*320x240.*top by 30.5 px, bottom by 30.5 px"
    ):
        reference_path("square", size=300.0)
    with pytest.raises(ValueError, match=r"right by"):
        reference_path("circle", center=(300.0, 120.0))
    for bad in (0.0, -3.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="finite and positive"):
            reference_path("circle", size=bad)
    path = reference_path("square")
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match=r"n_p .* must be finite and positive"):
            MidwayTargets(path, bad, FPS)
    with pytest.raises(ValueError, match="fps"):
        MidwayTargets(path, 1.0, 0.0)
    with pytest.raises(ValueError, match="n must be"):
        MidwayTargets(path, 1.0, FPS).preview(-1)
