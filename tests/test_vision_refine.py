"""Sub-pixel refinement of the bitangents' tangent points (uvs_gym.vision.bitangents):
the dip's half-width, the iterated line + parabola fit, and the whole `bitangents` on
contours whose tangent points are known in closed form (unions of discs)."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.vision import bitangents
from uvs_gym.vision.bitangents import (
    _concavities,
    _dark_blobs,
    _dip_half_width,
    _parabola_refine,
    _reach,
    _refined,
    _signed_area2,
)

F = NDArray[np.float64]
OFFSET = 2.0  # px: `_VERTEX_OFFSET`, where the half-width is read


def rotation(angle: float) -> F:
    return np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])


def crossing(ua: float, oa: float, ub: float, ob: float) -> float:
    """|u| where the segment (ua, oa)-(ub, ob) reaches the offset OFFSET."""
    return abs(ua + (OFFSET - oa) / (ob - oa) * (ub - ua))


def half_width(u: Sequence[float], off: Sequence[float], mask: list[bool] | None = None) -> float:
    m = np.ones(len(u), bool) if mask is None else np.array(mask)
    out = _dip_half_width(np.array([u]), np.array([off]), m[None])
    assert out.shape == (1,)
    return float(out[0])


# ------------------------------------------------------------------ the dip's half-width
def test_dip_half_width_is_the_nearer_interpolated_crossing_of_the_offset() -> None:
    """From the point nearest the line, the first samples at or above the offset on either
    side, interpolated linearly with the sample before them: the smaller |u| of the two."""
    u = [-3.7, -2.5, -1.6, -0.7, 0.3, 1.2, 2.3, 3.1, 4.6]
    off = [5.0, 3.0, 1.5, 0.5, 0.1, 0.4, 1.0, 1.8, 2.6]
    before, after = crossing(-1.6, 1.5, -2.5, 3.0), crossing(3.1, 1.8, 4.6, 2.6)
    assert before < after
    assert half_width(u, off) == pytest.approx(before, abs=1e-12)
    # mirrored: the side after the nearest point is the nearer one
    assert half_width([-x for x in u[::-1]], off[::-1]) == pytest.approx(before, abs=1e-12)
    # a sample exactly at the offset is where it is reached, even if the dip falls again
    off = [3.0, 2.5, 1.0, 0.2, 0.0, 0.5, 2.0, 1.0, 1.5]
    assert half_width([-4, -3, -2, -1, 0, 1, 2, 3, 4], off) == pytest.approx(2.0, abs=1e-12)
    # masked points count neither as the nearest nor as a crossing: only `after` is left
    mask = [False, False, False] + [True] * 6
    assert half_width(u, [5.0, 3.0, 0.0, 0.5, 0.1, 0.4, 1.0, 1.8, 2.6], mask) == pytest.approx(
        after, abs=1e-12
    )


def test_dip_half_width_at_the_ends_of_the_window() -> None:
    """A crossing next to the first or last sample, and a side that never reaches the
    offset (inf there; inf if neither does)."""
    u = [-0.2, 0.8, 1.8, 2.8, 3.8]
    off = [0.2, 3.0, 4.0, 5.0, 6.0]  # nearest first: only an `after` crossing
    assert half_width(u, off) == pytest.approx(crossing(-0.2, 0.2, 0.8, 3.0), abs=1e-12)
    back = [-x for x in u[::-1]]
    assert half_width(back, off[::-1]) == pytest.approx(crossing(-0.2, 0.2, 0.8, 3.0), abs=1e-12)
    assert half_width(u, [0.2, 1.0, 1.5, 1.9, 1.99]) == np.inf
    out = _dip_half_width(
        np.array([u, u]), np.array([off, [0.2, 1.0, 1.5, 1.9, 1.99]]), np.ones((2, 5), bool)
    )
    np.testing.assert_array_equal(out, [crossing(-0.2, 0.2, 0.8, 3.0), np.inf])


def test_dip_half_width_from_the_nearest_point_even_above_the_offset() -> None:
    """A profile all at or above the offset has it reached at the nearest point itself."""
    u = np.arange(-4.0, 5.0) + 0.5
    off = 3.0 + 0.1 * (u - 2.5) ** 2  # nearest at u = 2.5, its neighbour u = 1.5 is nearer 0
    assert half_width(list(u), list(off)) == pytest.approx(2.5, abs=1e-12)
    assert half_width(list(-u[::-1]), list(off[::-1])) == pytest.approx(2.5, abs=1e-12)
    flat = np.arange(-3.0, 4.0) + 0.25  # exactly at the offset throughout: finite, not nan
    assert half_width(list(flat), [OFFSET] * 7) == pytest.approx(0.25, abs=1e-12)


def test_dip_half_width_starts_from_the_point_nearest_the_line() -> None:
    """The dip is the one about the point nearest the line (ties: the one nearer u = 0),
    not the one about u = 0."""
    u = [-3, -2, -1, 0, 1, 2, 3, 4, 5, 6, 7]
    # two dips touching the line, at u = -1 and u = 5: the one at u = -1 counts
    w = [3.0, 1.0, 0.0, 1.0, 3.0, 4.0, 3.0, 1.0, 0.0, 1.0, 3.0]
    assert half_width(u, w) == pytest.approx(0.5, abs=1e-12)
    assert half_width([-x for x in u[::-1]], w[::-1]) == pytest.approx(0.5, abs=1e-12)
    # a shallow dip at u = 0 and a deeper one at u = 5: the deeper one counts
    u = [-2, -1, 0, 1, 2, 3, 4, 5, 6, 7, 8]
    off = [1.0, 0.5, 0.6, 2.5, 3.0, 2.5, 0.5, 0.0, 0.5, 1.5, 3.0]
    assert half_width(u, off) == pytest.approx(crossing(4, 0.5, 3, 2.5), abs=1e-12)


# ------------------------------------------------------------------ the parabola fit
def bumps(
    vertices: F, curvatures: F, spacing: float, count: int, angle: float, rng: np.random.Generator
) -> tuple[F, F]:
    """Contour samples (2, count, 2) of two parabolic bumps y = y_v - kappa (x - x_v)^2
    (their common tangent y = y_v touches both at the vertices; the shape is at smaller y),
    rotated by `angle`, with random sub-sample phases; and the vertices rotated alike."""
    R = rotation(angle)
    rows = []
    for (xv, yv), kappa in zip(vertices, curvatures, strict=True):
        s = (np.arange(count) - (count - 1) / 2 + rng.uniform(-0.5, 0.5)) * spacing
        rows.append(np.column_stack([xv + s, yv - kappa * s * s]) @ R.T)
    return np.array(rows), vertices @ R.T


def start(vertices: F, curvatures: F, ds: F, angle: float) -> F:
    """Starting points on the bumps at ds[0] from the first vertex and at the same height on
    the second, so the first line is parallel to the tangent."""
    d2 = np.sign(ds[1]) * abs(ds[0]) * np.sqrt(curvatures[0] / curvatures[1])
    s = np.array([ds[0], d2])
    p = np.column_stack([vertices[:, 0] + s, vertices[:, 1] - curvatures * s * s])
    return p @ rotation(angle).T


@pytest.mark.parametrize("seed", range(4))
def test_parabola_refine_reaches_the_vertices_of_parabolic_bumps(seed: int) -> None:
    """Contours that are exact parabolas about a common tangent: the least-squares parabola
    is exact whatever the weights, so the points land on the vertices to rounding, whether
    the bumps are far apart or 0.8 px apart, from starting points off the vertices."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, 2 * np.pi)
    kappa = rng.uniform(0.08, 0.16, 2)
    for gap in (37.3, 0.8):
        v = np.array([[100.0, 80.0], [100.0 + gap, 80.0]]) + rng.uniform(0, 1, 2)
        pts, truth = bumps(v, kappa, rng.uniform(0.6, 1.3), 25, angle, rng)
        p0 = start(v, kappa, rng.uniform(0.3, 0.9, 2) * rng.choice([-1, 1]), angle)
        p = _parabola_refine(pts, np.ones(pts.shape[:2], bool), p0)
        np.testing.assert_allclose(p, truth, atol=1e-9, rtol=0)


def test_parabola_refine_fits_three_points_and_leaves_ill_posed_points_put() -> None:
    """Three close points carrying weight define the parabola (its vertex is found); with
    only two (others' weights below 1e-3), or a parabola curving the wrong way, the point
    stays where it is."""
    kappa = np.array([0.1, 0.15])
    v = np.array([[50.3, 40.6], [71.9, 40.6]])
    pts, truth = bumps(v, kappa, 0.5, 9, 0.0, np.random.default_rng(5))
    mask = np.zeros((2, 9), bool)
    mask[:, 3:6] = True  # the three samples about the vertex
    p0 = start(v, kappa, np.array([0.3, -0.3]), 0.0)
    np.testing.assert_allclose(_parabola_refine(pts, mask, p0), truth, atol=1e-9, rtol=0)

    # row 0: two samples near the line and two faint ones (1.98 px off: weight < 1e-3)
    near = np.array([[49.9, 40.6], [50.7, 40.6], [47.0, 40.6 - 1.98], [53.9, 40.6 - 1.98]])
    two = np.stack([np.vstack([near, near[:1].repeat(5, axis=0)]), pts[1]])
    mask2 = np.ones((2, 9), bool)
    mask2[0, 4:] = False
    p1 = np.array([[50.2, 40.6], truth[1]])  # row 1 at its vertex already
    p = _parabola_refine(two, mask2, p1)
    np.testing.assert_array_equal(p[0], p1[0])
    np.testing.assert_allclose(p[1], truth[1], atol=1e-9, rtol=0)
    # a bump curving away from the line (a negative curvature) does not move either
    flipped = pts.copy()
    flipped[0, :, 1] = 2 * 40.6 - flipped[0, :, 1] - 0.5
    p2 = np.array([flipped[0, 4], truth[1]])
    np.testing.assert_array_equal(_parabola_refine(flipped, np.ones((2, 9), bool), p2)[0], p2[0])


# ------------------------------------------------------------------ bitangents of disc unions
Discs = list[tuple[tuple[float, float], float]]
# name: discs ((centre), radius), a point all of them contain, bitangent count
UNIONS: dict[str, tuple[Discs, tuple[float, float], int]] = {
    "three": ([((-14.0, 0.0), 16.0), ((14.0, 0.0), 16.0), ((0.0, -14.0), 12.0)], (0.0, -3.0), 3),
    "close pair": ([((0.0, 0.0), 20.0), ((20.0, 0.0), 20.0)], (10.0, 0.0), 2),
    "large pair": ([((0.0, 0.0), 60.0), ((100.0, 0.0), 60.0)], (50.0, 0.0), 2),
}


def disc_union(
    discs: Discs, inner: F, step: float, phase: float, angle: float, shift: F
) -> tuple[F, F]:
    """Display-CCW boundary of a union of discs (rotated by `angle`, then shifted), sampled
    every `step` px of arc on each circle, and its candidate tangent segments (c, 2, 2): the
    outer common tangents of every ordered pair of circles, touching at c_i + r_i n where
    n . (c_j - c_i) = r_i - r_j (closed form)."""
    R = rotation(angle)
    centres = np.array([c for c, _ in discs]) @ R.T + shift
    radii = np.array([r for _, r in discs])
    pts = []
    for i, (c, r) in enumerate(zip(centres, radii, strict=True)):
        th = (np.arange(int(2 * np.pi * r / step)) + phase) * step / r
        e = c + r * np.column_stack([np.cos(th), np.sin(th)])
        d = np.linalg.norm(e[:, None] - centres[None], axis=2)
        d[:, i] = np.inf  # outside every other disc
        pts.append(e[np.all(d > radii, axis=1)])
    p = np.vstack(pts)
    o = inner @ R.T + shift
    p = p[np.argsort(-np.arctan2(p[:, 1] - o[1], p[:, 0] - o[0]))]
    segments = []
    for i in range(len(radii)):
        for j in range(len(radii)):
            if i != j:
                dist = np.linalg.norm(centres[j] - centres[i])
                e, cos = (centres[j] - centres[i]) / dist, (radii[i] - radii[j]) / dist
                for side in (-1.0, 1.0):
                    n = cos * e + side * np.sqrt(1 - cos * cos) * np.array([-e[1], e[0]])
                    segments.append([centres[i] + radii[i] * n, centres[j] + radii[j] * n])
    return p, np.array(segments)


def tangent_errors(found: F, segments: F) -> F:
    """(k, 2): the largest error along and across the matching tangent line, per bitangent."""
    out = []
    for seg in found:
        t = segments[np.argmin(np.abs(segments - seg).max(axis=(1, 2)))]
        along = (t[1] - t[0]) / np.linalg.norm(t[1] - t[0])
        e = seg - t
        out.append([np.abs(e @ along).max(), np.abs(e @ [-along[1], along[0]]).max()])
    return np.array(out)


def union_cases(name: str, seed: int, count: int, noise: float) -> list[tuple[F, F]]:
    discs, inner, _ = UNIONS[name]
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        angle, shift = rng.uniform(0, 2 * np.pi), rng.uniform(150, 160, 2)
        step = rng.uniform(0.5, 1.2) if noise else rng.uniform(0.6, 1.1)
        c, segments = disc_union(discs, np.array(inner), step, rng.uniform(), angle, shift)
        out.append((c + rng.normal(0, noise, c.shape), segments))
    return out


# largest error (px) along and across the tangent line on exact circles, with margin
CLEAN_TOL = {"three": (0.003, 0.0055), "close pair": (0.009, 0.004), "large pair": (0.001, 0.001)}


@pytest.mark.parametrize("name", list(UNIONS))
def test_bitangents_touch_circles_where_their_common_tangent_does(name: str) -> None:
    """Unions of discs, sampled every 0.6-1.1 px at any phase, rotation and sub-pixel shift:
    each tangent point within a few thousandths of a pixel of the closed-form one (the
    discrete contour point it starts from is up to half a sample, tenths of a px, off).
    (Sampled coarser, the close pair's windows are clipped at the neck: up to 0.03 px.)"""
    k = UNIONS[name][2]
    along, across = CLEAN_TOL[name]
    for c, segments in union_cases(name, 1, 4, 0.0):
        found = bitangents(c)
        assert found.shape == (k, 2, 2)
        err = tangent_errors(found, segments).max(axis=0)
        assert err[0] < along and err[1] < across, err


NOISE_RMS = {"three": 0.105, "close pair": 0.095, "large pair": 0.17}  # px along the line


@pytest.mark.parametrize("name", list(UNIONS))
def test_bitangents_average_contour_noise_along_the_line(name: str) -> None:
    """With 0.05 px of noise on every contour point (as a sub-pixel edge has), the fit's
    weights, a Gaussian of half the dip's half-width over about +-12 px of contour, average
    it: the RMS error along the line (the ill-conditioned direction) stays 1.5-3x the noise
    (narrower weights, of a few points, give up to 13x), and across it below the noise."""
    errors = []
    for c, segments in union_cases(name, 2, 12, 0.05):
        found = bitangents(c)
        assert found.shape == (UNIONS[name][2], 2, 2)
        errors.append(tangent_errors(found, segments))
    rms = np.sqrt(np.mean(np.vstack(errors) ** 2, axis=0))
    assert rms[0] < NOISE_RMS[name] and rms[1] < 0.04, rms


def rounded_star(rho: float, step: float, phase: float, angle: float, shift: F) -> tuple[F, F]:
    """Display-CCW 5-pointed star (tips at 60 px, inner corners at 25 px) with every tip
    rounded by a circle of radius `rho`, sampled every ~`step` px; and its bitangents (5, 2,
    2) in closed form: each the outer tangent of two neighbouring tip circles (equal radii)."""
    th = -np.arange(10) * np.pi / 5 + angle
    r = np.where(np.arange(10) % 2 == 0, 60.0, 25.0)
    v = np.column_stack([r * np.cos(th), r * np.sin(th)])
    arcs = []  # (fillet centre, its first and last point)
    for i in range(0, 10, 2):
        a, b = v[i - 1] - v[i], v[i + 1] - v[i]
        a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
        half = np.arccos(a @ b) / 2
        centre = v[i] + (a + b) / np.linalg.norm(a + b) * rho / np.sin(half)
        arcs.append((centre, v[i] + a * rho / np.tan(half), v[i] + b * rho / np.tan(half)))

    def piece(p: F, q: F) -> F:
        k = max(int(np.linalg.norm(q - p) / step), 1)
        return p + (q - p) * ((np.arange(k) + phase) / k)[:, None]

    pts = []
    for i, (centre, t1, t2) in enumerate(arcs):
        a1, a2 = (np.arctan2(*(t - centre)[::-1]) for t in (t1, t2))
        turn = (a2 - a1 + np.pi) % (2 * np.pi) - np.pi  # the short way, round the tip
        k = max(int(abs(turn) * rho / step), 1)
        a = a1 + turn * (np.arange(k) + phase) / k
        pts += [centre + rho * np.column_stack([np.cos(a), np.sin(a)])]
        pts += [piece(t2, v[2 * i + 1]), piece(v[2 * i + 1], arcs[(i + 1) % 5][1])]
    segments = []
    for (ci, _, _), (cj, _, _) in zip(arcs, arcs[1:] + arcs[:1], strict=True):
        e = (cj - ci) / np.linalg.norm(cj - ci)
        n = np.array([e[1], -e[0]]) * np.sign(np.array([e[1], -e[0]]) @ (ci + cj))
        segments.append([ci + rho * n, cj + rho * n])
    return np.vstack(pts) + shift, np.array(segments) + shift


def test_bitangents_touch_the_rounded_tips_of_a_star() -> None:
    """A star whose rounded tips each carry two tangent points a few px apart: the
    neighbourhoods (half-way along the tip's arc) clip the fit windows; each point still
    within about 0.01 px of the closed-form one."""
    rng = np.random.default_rng(3)
    for rho in (5.0, 8.0):
        for _ in range(3):
            step, phase, angle = rng.uniform(0.6, 1.1), rng.uniform(), rng.uniform(0, 2 * np.pi)
            c, segments = rounded_star(rho, step, phase, angle, rng.uniform(150, 160, 2))
            found = bitangents(c)
            assert found.shape == (5, 2, 2)
            err = tangent_errors(found, np.concatenate([segments, segments[:, ::-1]]))
            assert err[:, 0].max() < 0.015 and err[:, 1].max() < 0.012, err


def moved_by(c: F, j: int) -> NDArray[np.bool_]:
    """Which bitangents of `c` move when contour point j moves by 1e-4 px (too little to
    change the integer contour that finds the concavities)."""
    moved = c.copy()
    moved[j, 0] += 1e-4
    assert np.array_equal(np.rint(moved), np.rint(c))
    return np.asarray(np.any(bitangents(moved) != bitangents(c), axis=(1, 2)))


def concavities(c: F) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]]:
    """Start and end indices of the concavities (display-CCW `c`, default depth) and the
    row of each one's bitangent (deepest first)."""
    area2 = _signed_area2(c)
    assert area2 < 0
    start, end, depth = _concavities(c, max(0.04 * np.sqrt(-area2 / 2), 1.0))
    return start, end, (np.arange(len(start)) - np.argmax(depth)) % len(start)


def test_tangent_points_read_the_convex_arc_up_to_half_way() -> None:
    """On a tip's arc between two concavities, each side's tangent point is refined from the
    contour up to half-way along it (inclusive) and nothing beyond: moving a point there
    moves the bitangent on its side only (both at the exact middle)."""
    c, _ = rounded_star(4.0, 0.6, 0.37, 0.3, np.array([155.2, 152.6]))
    start, end, row = concavities(c)
    n, k = len(c), len(start)
    assert k == 5
    for i in range(k):
        arc = (start[(i + 1) % k] - end[i]) % n
        assert arc >= 3
        for d in range(1, arc):
            moved = moved_by(c, (end[i] + d) % n)
            assert moved[row[i]] == (d <= arc // 2), (i, d, arc)
            assert moved[row[(i + 1) % k]] == (arc - d <= arc // 2), (i, d, arc)


@pytest.mark.parametrize(("step", "ratio"), [(0.9261, 12.975), (0.92174, 13.007)])
def test_tangent_points_are_fitted_on_ceil_12_px_over_the_spacing_either_side(
    step: float, ratio: float
) -> None:
    """Where the contour is flat (a 60 px circle: 1.2 px off the line 12 px along it), the
    fit of each tangent point reads exactly m = ceil(12 px / mean spacing) contour points
    either side of its starting point: 2m + 1 in a row. (12 px / spacing is chosen just
    below and just above an integer.)"""
    discs, inner, _ = UNIONS["large pair"]
    c, _ = disc_union(discs, np.array(inner), step, 0.5, 0.3, np.array([150.2, 150.6]))
    spacing = float(np.linalg.norm(np.diff(c, axis=0), axis=1).mean())
    assert 12.0 / spacing == pytest.approx(ratio, abs=5e-4)
    m = int(np.ceil(12.0 / spacing))
    start, end, row = concavities(c)
    n = len(c)
    for centre in (start[0], end[0]):
        near = [(centre + d) % n for d in range(-m - 12, m + 13)]
        read = [j for j in near if moved_by(c, j)[row[0]]]
        assert len(read) == 2 * m + 1 and (read[-1] - read[0]) % n == 2 * m, read


def test_bitangents_do_not_depend_on_orientation_or_start_point() -> None:
    """The same points for the contour reversed or started elsewhere, also for a sliver
    (a V 0.004 px thick: |area| 0.3 px^2) whose orientation only the sign tells."""
    for c, _ in union_cases("three", 1, 2, 0.0):
        found = bitangents(c)
        np.testing.assert_array_equal(bitangents(c[::-1]), found)
        for shift in (7, len(c) // 3):
            np.testing.assert_array_equal(bitangents(np.roll(c, shift, axis=0)), found)
    t = np.linspace(0.0, 40.0, 60)
    v = np.vstack(
        [np.column_stack([100 + t, 100 + t]), np.column_stack([140 + t[1:], 140 - t[1:]])]
    )
    sliver = np.vstack([v, v[-2:0:-1] + [0.0, 0.004]])
    assert 0 < _signed_area2(sliver) < 1
    assert bitangents(sliver).shape == (1, 2, 2)
    np.testing.assert_array_equal(bitangents(sliver), bitangents(sliver[::-1]))


def test_bitangents_default_depth_is_at_least_one_pixel() -> None:
    """On a 20 x 20 px square (4 % of sqrt(area) is 0.8 px) a notch 1 px deep is a
    concavity by default, as with min_depth=1; one 1 px deep is not with min_depth=1.5."""
    top = [(x, 0) for x in range(8)] + [(8, 0), (9, 1), (10, 1), (11, 1)]
    top += [(x, 0) for x in range(12, 20)]
    square = top + [(20, y) for y in range(20)] + [(x, 20) for x in range(20, 0, -1)]
    c = np.array(square + [(0, y) for y in range(20, 0, -1)], float) + [50.0, 40.0]
    assert bitangents(c).shape == (1, 2, 2)
    assert bitangents(c, 1.0).shape == (1, 2, 2)
    assert bitangents(c, 1.5).shape == (0, 2, 2)


# ------------------------------------------------------------------ the refined blob edge
def test_reach_is_the_bounding_box_grown_by_five_pixels() -> None:
    """(x0, y0, x1, y1), end exclusive: the points' box grown by 5 px on every side (the
    3 px profile, the Sobel kernel and bilinear reads), clipped to the image."""
    pts = np.array([[20, 30], [41, 17], [33, 52]], np.int64)
    assert _reach(pts, 100, 80) == (15, 12, 47, 58)
    assert _reach(pts, 44, 55) == (15, 12, 44, 55)
    assert _reach(np.array([[3, 16], [24, 3], [16, 38]], np.int64), 100, 80) == (0, 0, 30, 44)


def disc_blob() -> tuple[NDArray[np.uint8], float, NDArray[np.int32]]:
    image = np.full((60, 60), 220, np.uint8)
    cv2.circle(image, (30, 30), 10, 30, -1, lineType=cv2.LINE_AA)
    blobs = _dark_blobs(image)
    assert blobs is not None
    g, level, contours, _ = blobs
    return g, level, contours[0]


def test_refined_keeps_eight_points_and_needs_eight() -> None:
    """A blob edge of exactly 8 points (16 px^2 or more) whose points all stay is refined;
    7 points are too few."""
    g, level, contour = disc_blob()
    eight = contour[np.linspace(0, len(contour), 8, endpoint=False).astype(int)]
    out = _refined(g, level, eight, cv2.contourArea(eight))
    assert out is not None and out.shape == (8, 2)
    assert _refined(g, level, eight[:7], cv2.contourArea(eight[:7])) is None


def test_refined_memo_keys_on_the_level_and_remembers_misses() -> None:
    """The same edge pixels and image at another level are refined afresh (a level below
    the dark side keeps no point: None), and a blob remembered as None is None again."""
    g, level, contour = disc_blob()
    area = cv2.contourArea(contour)
    memo: dict[bytes, NDArray[np.float64] | None] = {}
    first = _refined(g, level, contour, area, memo)
    assert first is not None and len(first) == len(contour)
    assert _refined(g, 0.0, contour, area, memo) is None  # no point is that dark
    assert len(memo) == 2
    assert _refined(g, 0.0, contour, area, memo) is None  # remembered
    again = _refined(g, level, contour, area, memo)
    assert again is not None
    np.testing.assert_array_equal(again, first)
