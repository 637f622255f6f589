"""Recognition among look-alikes by canonical curves (uvs_gym.vision.match_shape, thesis 4.3.2)
on synthetic contours: random perspective views (plane homographies) and 0.5 px noise."""

from __future__ import annotations

import itertools

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.sim.shapes import look_alike_shapes, square_shape, three_concavity_shape
from uvs_gym.vision import (
    ShapeSignature,
    match_shape,
    recognition,
    shape_contours,
    shape_signature,
    signature_distance,
)
from uvs_gym.vision.bitangents import _MEMO_SIZE, bitangents
from uvs_gym.vision.recognition import (
    MEMO_SIZE,
    REFINE_ITERS,
    RELABEL_ABS,
    RELABEL_REL,
    SAMPLES,
    SCORE_SCALE,
    SHIFT_ITERS,
    _closest,
    _homography,
    _refine,
    _resample,
    _smoothed,
)

F = NDArray[np.float64]
TAUGHT = three_concavity_shape().outline
LOOK_ALIKES = [s.outline for s in look_alike_shapes(4)]
MAX_TILT_RAD = 0.35  # out of the image plane: 20 deg


def random_homography(rng: np.random.Generator) -> F:
    """The plane -> image homography K [r1 r2 t] of a random pose: any in-plane turn, a tilt up
    to 20 deg, 1.5-2.5 m away, up to 0.2 m off the optical axis (f = 1000 px)."""
    turn = cv2.Rodrigues(np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)]))[0]
    axis = rng.normal(size=2)
    tilt = np.append(axis / np.linalg.norm(axis), 0.0) * rng.uniform(0.0, MAX_TILT_RAD)
    R = cv2.Rodrigues(tilt)[0] @ turn
    t = np.array([rng.uniform(-0.2, 0.2), rng.uniform(-0.2, 0.2), rng.uniform(1.5, 2.5)])
    K = np.array([[1000.0, 0.0, 160.0], [0.0, 1000.0, 120.0], [0.0, 0.0, 1.0]])
    return K @ np.column_stack([R[:, 0], R[:, 1], t])


def view(outline: F, rng: np.random.Generator, noise_px: float = 0.5) -> F:
    """The outline (m) seen through a random homography, resampled at about 1 px as an edge
    tracer gives it, plus Gaussian noise of ``noise_px``."""
    image = cv2.perspectiveTransform(outline.reshape(-1, 1, 2), random_homography(rng))[:, 0]
    closed = np.vstack([image, image[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    u = np.arange(0.0, s[-1], 1.0)
    px = np.column_stack([np.interp(u, s, closed[:, 0]), np.interp(u, s, closed[:, 1])])
    return px + rng.normal(0.0, noise_px, px.shape)


@pytest.mark.parametrize("seed", range(12))
def test_match_shape_picks_the_taught_plate_among_look_alikes(seed: int) -> None:
    """Taught from one noisy perspective view, the plate is found among the four look-alikes
    in another (shuffled, all at random poses and sizes), scoring higher than any of them."""
    rng = np.random.default_rng(seed)
    taught = shape_signature(view(TAUGHT, rng))
    order = rng.permutation(5)
    outlines = [TAUGHT, *LOOK_ALIKES]
    contours = [view(outlines[i], rng) for i in order]
    index, score = match_shape(contours, taught)
    assert order[index] == 0, (order, index, score)
    assert 0.5 < score <= 1.0
    others = [match_shape([c], taught)[1] for i, c in zip(order, contours, strict=True) if i]
    assert max(others) < score


def test_match_shape_relabels_concavities_whose_depth_order_changes_with_the_view() -> None:
    """Taught a look-alike whose notches A and B are equally deep (which one `bitangents` lists
    first depends on the view), the matcher still finds it among the others: it tries every
    cyclic relabelling of the concavities."""
    rng = np.random.default_rng(1)
    outlines = [TAUGHT, *LOOK_ALIKES]
    for _ in range(8):
        taught = shape_signature(view(LOOK_ALIKES[1], rng))
        order = rng.permutation(5)
        index, _ = match_shape([view(outlines[i], rng) for i in order], taught)
        assert order[index] == 2


def test_canonical_curves_are_projective_invariants() -> None:
    """Noise-free views of the plate agree in the canonical frame (eq. 4.10-4.11) within 0.2 %
    of the unit square, whatever the view; every look-alike is at least 5 times farther."""
    rng = np.random.default_rng(100)
    taught = shape_signature(view(TAUGHT, rng, 0.0))
    same = [signature_distance(view(TAUGHT, rng, 0.0), taught) for _ in range(5)]
    assert max(same) < 0.002
    others = [signature_distance(view(o, rng, 0.0), taught) for o in LOOK_ALIKES]
    assert min(others) > 5 * max(same)
    assert match_shape([view(TAUGHT, rng, 0.0)], taught)[1] > 0.8


def test_a_signature_remembers_a_bounded_number_of_contours() -> None:
    """A contour seen again (a fixed look-alike) is looked up, with the same result; the
    memory stays bounded."""
    rng = np.random.default_rng(3)
    taught = shape_signature(view(TAUGHT, rng))
    contours = [view(o, rng) for o in [TAUGHT, *LOOK_ALIKES]]
    first = match_shape(contours, taught)
    assert match_shape(contours, taught) == first
    assert match_shape([c.copy() for c in contours], taught) == first
    square = view(square_shape(0.2, 0.02).outline, rng)
    for i in range(MEMO_SIZE + 5):
        match_shape([square + i], taught)
    assert len(taught._memo) == MEMO_SIZE


def test_match_shape_without_a_comparable_candidate_and_bad_input() -> None:
    rng = np.random.default_rng(0)
    taught = shape_signature(view(TAUGHT, rng))
    square = view(square_shape(0.2, 0.02).outline, rng)  # no concavity: not comparable
    assert match_shape([square], taught) == (-1, 0.0)
    assert match_shape([], taught) == (-1, 0.0)
    assert signature_distance(square, taught) == np.inf
    candidate = view(TAUGHT, rng)
    index, score = match_shape([square, candidate], taught)
    assert index == 1
    assert score == pytest.approx(1 / (1 + signature_distance(candidate, taught) / SCORE_SCALE))
    assert isinstance(taught, ShapeSignature) and taught.n_concavities == 3
    with pytest.raises(ValueError, match="at least two concavities"):
        shape_signature(square)
    with pytest.raises(TypeError, match="ShapeSignature"):
        match_shape([square], "taught")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="shape"):
        match_shape([np.zeros((5, 3))], taught)


def test_shape_contours_remembers_still_blobs_and_refines_changed_ones() -> None:
    """With a memo, every frame's contours equal those refined afresh: a blob that shows
    exactly as before is looked up, one whose surroundings changed is refined again."""
    rng = np.random.default_rng(5)
    image = np.full((240, 320), 230, np.uint8)
    still = (three_concavity_shape().outline * 300 + [70, 70]).astype(np.int32)
    cv2.fillPoly(image, [still], 30)
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    memo: dict[bytes, NDArray[np.float64] | None] = {}
    for step in range(6):
        frame = image.copy()
        moving = (look_alike_shapes(1)[0].outline * 250 + [230 + 3 * step, 150]).astype(np.int32)
        cv2.fillPoly(frame, [moving], 30)
        frame[rng.integers(0, 240), rng.integers(0, 320)] = 200  # a speck anywhere
        fresh = shape_contours(frame)
        seen = shape_contours(frame, memo)
        assert len(seen) == len(fresh) == 2
        for a, b in zip(seen, fresh, strict=True):
            np.testing.assert_array_equal(a, b)
    assert 2 <= len(memo) <= 1 + 6  # the still plate once (unless a speck fell on it)
    # the light side of the still plate's edge brightened: the same edge pixels and level,
    # other sub-pixel positions, which the memo must not hand back
    near = frame.copy()
    ramp = (near >= 150) & (near < 229)
    ramp[:, 200:] = False  # the still plate's side only
    near[ramp] += 12
    level = cv2.threshold(frame, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)[0]
    assert cv2.threshold(near, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)[0] == level
    again = shape_contours(near, memo)
    assert np.abs(again[0] - seen[0]).max() > 0.05  # it moved
    for a, b in zip(again, shape_contours(near), strict=True):
        np.testing.assert_array_equal(a, b)


SQUARE = np.array([[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]])


def polyline_distance(points: F, curve: F, step: float = 1e-4) -> F:
    """Reference: the distance of each point to the closed polyline sampled every ``step``."""
    closed = np.vstack([curve, curve[:1]])
    dense = np.vstack(
        [
            a + (b - a) * np.linspace(0.0, 1.0, int(np.linalg.norm(b - a) / step) + 2)[:, None]
            for a, b in itertools.pairwise(closed)
        ]
    )
    return np.array([np.linalg.norm(dense - p, axis=1).min() for p in points])


@pytest.mark.parametrize(
    ("count", "expected"),
    [
        (8, [[0, 0], [0, 0.5], [0, 1], [0.5, 1], [1, 1], [1, 0.5], [1, 0], [0.5, 0]]),
        (5, [[0, 0], [0, 0.8], [0.6, 1], [1, 0.6], [0.8, 0]]),
    ],
)
def test_resample_spaces_points_evenly_round_the_closed_curve(
    count: int, expected: list[list[float]]
) -> None:
    """Arc-length steps of perimeter / count from the first point, the closing side included,
    the first point not repeated at the end."""
    np.testing.assert_allclose(_resample(SQUARE, count), expected, atol=1e-12)


def test_smoothed_resamples_at_1_px_and_keeps_straight_sides() -> None:
    side = np.arange(100.0)
    square = np.vstack(  # 100 px sides, sampled every px, a corner at each end
        [
            np.column_stack([side, 0 * side]),
            np.column_stack([100 + 0 * side, side]),
            np.column_stack([100 - side, 100 + 0 * side]),
            np.column_stack([0 * side, 100 - side]),
        ]
    )
    dense = _smoothed(square + [30.0, 40.0])
    assert dense.shape == (400, 2)  # the perimeter, 400 px, at 1 px
    steps = np.linalg.norm(np.diff(np.vstack([dense, dense[:1]]), axis=0), axis=1)
    middle = (dense[:, 0] > 40) & (dense[:, 0] < 120)  # away from the corners
    assert np.all(dense[middle & (dense[:, 1] < 70), 1] == pytest.approx(40.0, abs=1e-9))
    assert np.all(steps[(steps > 0) & np.roll(middle, 1) & middle] == pytest.approx(1.0, abs=1e-9))


def test_closest_gives_the_distance_foot_and_segment_on_the_curve() -> None:
    rng = np.random.default_rng(3)
    curve = np.array([[0.0, 0.0], [0.0, 2.0], [1.0, 3.0], [3.0, 3.0], [3.0, 0.0]])
    points = rng.uniform(-1.5, 4.5, (60, 2))
    d, foot, j = _closest(points, curve)
    np.testing.assert_allclose(d, polyline_distance(points, curve), atol=2e-4)
    np.testing.assert_allclose(np.linalg.norm(points - foot, axis=1), d, atol=1e-12)
    a, b = curve[j], np.roll(curve, -1, axis=0)[j]  # the foot lies on segment j, from a to b
    cross = (b - a)[:, 0] * (foot - a)[:, 1] - (b - a)[:, 1] * (foot - a)[:, 0]
    np.testing.assert_allclose(cross, 0.0, atol=1e-9)
    along = ((foot - a) * (b - a)).sum(axis=1) / ((b - a) ** 2).sum(axis=1)
    assert np.all((along >= -1e-12) & (along <= 1 + 1e-12))


def test_refine_converges_to_the_exact_registration() -> None:
    """Samples lying exactly on the taught canonical curve, seen through a homography, and a
    start 2 % off it: the Gauss-Newton steps recover it (distance < 1e-9 in 4 steps)."""
    taught = shape_signature(view(TAUGHT, np.random.default_rng(7), 0.0))
    H = np.array([[300.0, 20.0, 100.0], [-15.0, 280.0, 90.0], [0.2, -0.1, 1.0]])
    samples = cv2.perspectiveTransform(taught.curve.reshape(-1, 1, 2), H)[:, 0]
    start = (np.eye(3) + 0.02 * np.random.default_rng(8).normal(size=(3, 3))) @ np.linalg.inv(H)
    assert _refine(samples, start, taught, 0)[0] > 1e-3
    distance, fitted = _refine(samples, start, taught, 4)
    assert distance < 1e-9
    assert fitted is not None
    np.testing.assert_allclose(
        fitted / fitted[2, 2], np.linalg.inv(H) / np.linalg.inv(H)[2, 2], rtol=1e-6, atol=1e-9
    )


def test_a_candidate_without_a_registration_is_at_infinity(monkeypatch: pytest.MonkeyPatch) -> None:
    assert _homography(np.zeros((6, 2)), np.eye(6, 2)) is None  # OpenCV finds none
    taught = shape_signature(view(TAUGHT, np.random.default_rng(0)))
    candidate = view(TAUGHT, np.random.default_rng(1))
    assert _refine(candidate, None, taught, 2) == (np.inf, None)
    monkeypatch.setattr(recognition, "_homography", lambda src, dst: None)
    assert signature_distance(candidate, taught) == np.inf
    assert match_shape([candidate], taught) == (-1, 0.0)


def test_a_shape_with_two_concavities_has_a_signature() -> None:
    th = -np.linspace(0.0, 2 * np.pi, 2000, endpoint=False)
    r = 80 * (1 + 0.4 * np.cos(2 * th) + 0.1 * np.cos(th + 0.4))  # two lobes, two concavities
    outline = np.column_stack([160 + r * np.cos(th), 120 + r * np.sin(th)])
    taught = shape_signature(outline)
    assert taught.n_concavities == 2 and taught.points.shape == (4, 2)
    np.testing.assert_allclose(taught.points, SQUARE, atol=1e-9)  # its frame's four points
    turned = cv2.perspectiveTransform(
        outline.reshape(-1, 1, 2),
        np.array([[0.9, -0.3, 40.0], [0.3, 0.9, -20.0], [1e-4, 0.0, 1.0]]),
    )[:, 0]
    assert signature_distance(turned, taught) < 0.002


def polar_outline(radius: F, theta: F, centre: tuple[float, float] = (0.0, 0.0)) -> F:
    """The closed outline of the radii ``radius`` at the angles ``theta``."""
    return np.column_stack([centre[0] + radius * np.cos(theta), centre[1] + radius * np.sin(theta)])


ANGLES = -np.linspace(0.0, 2 * np.pi, 3000, endpoint=False)
# two lobes (m) made unlike by a cos(theta) term: one relabelling fits, the other is 180 deg off
TWO_LOBES = polar_outline(0.1 * (1 + 0.4 * np.cos(2 * ANGLES) + 0.1 * np.cos(ANGLES + 0.4)), ANGLES)


def three_lobes(asymmetry: float, turn: float) -> F:
    """Three lobes (px) of 3-fold symmetric outline, but for an ``asymmetry`` term turned by
    ``turn``, and in the three concavities narrow notches 0, 6 and 14 px deep, which stay
    inside the bitangents: the tangent points are those of the lobes, the notches tell the
    concavities apart."""
    notch_angles = np.pi / 3 + 2 * np.pi / 3 * np.arange(3)
    offsets = np.angle(np.exp(1j * (ANGLES[:, None] - notch_angles)))  # wrapped to +-pi
    notches = (np.array([0.0, 6.0, 14.0]) * np.exp(-((offsets / 0.12) ** 2))).sum(axis=1)
    lobes = 1 + 0.3 * np.cos(3 * ANGLES) + asymmetry * np.cos(ANGLES - turn + 0.7)
    return polar_outline(80 * lobes - notches, ANGLES, (160.0, 120.0))


def every_relabelling(contour: F, taught: ShapeSignature) -> list[tuple[float, float]]:
    """Reference: (misfit, refined distance) of every cyclic relabelling of the contour's
    concavities, none skipped: the least-squares homography of its tangent points onto the
    taught ones, the root of their summed squared distances after it, and SHIFT_ITERS then
    REFINE_ITERS more Gauss-Newton steps from it, the smaller distance of the two."""
    segments = bitangents(contour)
    assert len(segments) == taught.n_concavities
    samples = _resample(_smoothed(contour), SAMPLES)
    out = []
    for shift in range(len(segments)):
        P = np.roll(segments, -shift, axis=0).reshape(-1, 2)
        H = _homography(P, taught.points)
        assert H is not None
        mapped = cv2.perspectiveTransform(P.reshape(-1, 1, 2), H)[:, 0]
        first = _refine(samples, H, taught, SHIFT_ITERS)
        refined = _refine(samples, first[1], taught, REFINE_ITERS)[0]
        out.append((float(np.linalg.norm(mapped - taught.points)), min(first[0], refined)))
    return out


@pytest.mark.parametrize(("noise_px", "limit"), [(0.0, 0.001), (0.5, 0.005)])
def test_every_relabelling_of_two_concavities_is_refined(noise_px: float, limit: float) -> None:
    """4 tangent points are fitted exactly by either relabelling of two concavities (their
    misfits differ by rounding only), and the wrong one, 180 deg off the unlike lobes,
    registers at least 2.5 times worse: in 6 views the distance is the right one's, the
    smallest of the two refined."""
    rng = np.random.default_rng(3)
    taught = shape_signature(view(TWO_LOBES, rng, noise_px))
    for _ in range(6):
        seen = view(TWO_LOBES, rng, noise_px)
        (fit, right), (other_fit, wrong) = sorted(
            every_relabelling(seen, taught), key=lambda f: f[1]
        )
        assert max(fit, other_fit) < 0.1 * RELABEL_ABS  # exact fits: no ranking
        assert right < limit and wrong > 2.5 * right
        assert signature_distance(seen, taught) == pytest.approx(right, rel=1e-9)


@pytest.mark.parametrize(
    ("asymmetry", "noise_px", "seed"),
    [(0.0015, 0.0, 0), (0.03, 0.5, 2), (0.03, 0.5, 0)],
)
def test_a_relabelling_that_fits_a_little_worse_is_refined(
    asymmetry: float, noise_px: float, seed: int
) -> None:
    """`three_lobes` seen with its lobes turned by 120 deg, its notches not: the relabelling
    that matches the lobes fits the tangent points best (exactly without noise), the right one,
    matching the notches, a little worse (by the asymmetry), yet it registers at least 1.4
    times better. It is refined too, and the distance is the smallest of every relabelling's."""
    taught = shape_signature(three_lobes(asymmetry, 0.0))
    plane = np.array([[0.9, -0.3, 40.0], [0.3, 0.9, -20.0], [1e-4, 0.0, 1.0]])
    seen = cv2.perspectiveTransform(three_lobes(asymmetry, 2 * np.pi / 3).reshape(-1, 1, 2), plane)
    seen = seen[:, 0] + np.random.default_rng(seed).normal(0.0, noise_px, (len(seen), 2))
    fits = every_relabelling(seen, taught)
    misfits, distances = np.array(fits).T
    best_fit, right = int(misfits.argmin()), int(distances.argmin())
    assert best_fit != right and misfits[best_fit] < 0.95 * misfits[right]  # not a tie
    assert misfits[right] < 0.9 * ((1 + RELABEL_REL) * misfits[best_fit] + RELABEL_ABS)
    assert distances[best_fit] > 1.4 * distances[right]
    assert signature_distance(seen, taught) == pytest.approx(distances[right], rel=1e-9)


def test_only_relabellings_that_fit_about_as_well_as_the_best_are_refined(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Both relabellings of two concavities are refined; of the plate's three, those whose
    misfit is beyond (1 + RELABEL_REL) times the best plus RELABEL_ABS are not."""
    starts: list[int] = []
    refine = recognition._refine

    def spy(samples: F, H: F | None, taught: ShapeSignature, iters: int) -> tuple[float, F | None]:
        starts.append(iters == SHIFT_ITERS)
        return refine(samples, H, taught, iters)

    monkeypatch.setattr(recognition, "_refine", spy)
    rng = np.random.default_rng(4)
    taught = shape_signature(view(TWO_LOBES, rng))
    signature_distance(view(TWO_LOBES, rng), taught)
    assert sum(starts) == 2
    taught = shape_signature(view(TAUGHT, rng, 0.0))
    left_out = 0
    for _ in range(4):
        seen = view(TAUGHT, rng, 0.0)
        misfits = np.array([misfit for misfit, _ in every_relabelling(seen, taught)])
        near = misfits <= (1 + RELABEL_REL) * misfits.min() + RELABEL_ABS
        starts.clear()
        signature_distance(seen, taught)
        assert sum(starts) == near.sum()
        left_out += len(near) - int(near.sum())
    assert left_out >= 4  # of 12


def test_the_tolerance_is_relative_to_the_best_misfit_plus_an_absolute_term(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The plate's three relabellings, given misfits 0.1 % inside and 0.1 % outside the bound
    (1 + RELABEL_REL) m + RELABEL_ABS of the best one's m, and m: the one outside is not
    refined, the two others are."""
    rng = np.random.default_rng(6)
    taught = shape_signature(view(TAUGHT, rng))
    seen = view(TAUGHT, rng)
    fits = recognition._relabelling_fits(bitangents(seen), taught)
    assert len(fits) == 3
    bound = (1 + RELABEL_REL) * 0.02 + RELABEL_ABS
    misfits = [0.999 * bound, 1.001 * bound, 0.02]
    given = [(m, H) for m, (_, H) in zip(misfits, fits, strict=True)]
    monkeypatch.setattr(recognition, "_relabelling_fits", lambda segments, taught: given)
    refined: list[int] = []
    registered = recognition._registered_distance

    def spy(samples: F, H: F, taught: ShapeSignature) -> float:
        refined.append(next(i for i, (_, G) in enumerate(fits) if G is H))
        return registered(samples, H, taught)

    monkeypatch.setattr(recognition, "_registered_distance", spy)
    signature_distance(seen, taught)
    assert refined == [0, 2]


def test_shape_contours_memo_reads_the_whole_height_of_a_tall_image() -> None:
    """A portrait image (taller than wide), the plate low in it: brightening the light side of
    its edge below the image's width is a change the memo sees."""
    image = np.full((320, 200), 230, np.uint8)
    cv2.fillPoly(image, [(three_concavity_shape().outline * 300 + [100, 260]).astype(np.int32)], 30)
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    memo: dict[bytes, NDArray[np.float64] | None] = {}
    (first,) = shape_contours(image, memo)
    assert first[:, 1].min() > 200  # the plate lies below y = 200, the width
    near = image.copy()
    ramp = (near >= 150) & (near < 229)
    ramp[:240] = False  # only rows below y = 240
    near[ramp] += 12
    level = cv2.threshold(image, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)[0]
    assert cv2.threshold(near, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)[0] == level
    (again,) = shape_contours(near, memo)
    (fresh,) = shape_contours(near)
    assert np.abs(fresh - first).max() > 0.05  # the edge moved
    np.testing.assert_array_equal(again, fresh)


def test_shape_contours_memo_is_bounded() -> None:
    """20 blobs in view: the memo holds _MEMO_SIZE (16) of them, dropping one for each new
    one, and the results stay those refined afresh."""
    image = np.full((240, 320), 230, np.uint8)
    for i in range(20):
        x, y = 15 + 60 * (i % 5), 15 + 55 * (i // 5)
        image[y : y + 8 + i, x : x + 12] = 30  # 20 sizes
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    memo: dict[bytes, NDArray[np.float64] | None] = {}
    fresh = shape_contours(image)
    assert len(fresh) == 20
    for _ in range(2):
        seen = shape_contours(image, memo)
        assert len(memo) == _MEMO_SIZE
        for a, b in zip(seen, fresh, strict=True):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("side", ["left", "top"])
def test_shape_contours_memo_sees_the_image_border(side: str) -> None:
    """A plate 2 px from the left (top) border: the first column (row) is read for its edge,
    so a change there is a change the memo sees."""
    image = np.full((240, 320), 230, np.uint8)
    outline = three_concavity_shape().outline * 300
    offset = (
        [2, 120] - outline.min(axis=0) * [1, 0]
        if side == "left"
        else [160, 2] - outline.min(axis=0) * [0, 1]
    )
    cv2.fillPoly(image, [(outline + offset).astype(np.int32)], 30)
    image = cv2.GaussianBlur(image, (5, 5), 0.8)
    memo: dict[bytes, NDArray[np.float64] | None] = {}
    (first,) = shape_contours(image, memo)
    near = image.copy()
    edge = near[:, 0] if side == "left" else near[0, :]
    edge[(edge >= 150) & (edge < 229)] += 12  # the light side of the edge, in the border line
    (fresh,) = shape_contours(near)
    assert np.abs(fresh - first).max() > 0.01  # the edge moved
    (again,) = shape_contours(near, memo)
    np.testing.assert_array_equal(again, fresh)
