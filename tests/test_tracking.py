"""Tests of the 50x50 window tracker (uvs_gym.vision.WindowTracker) on synthetic images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.vision import WindowTracker
from uvs_gym.vision.tracking import _vertex

F = NDArray[np.float64]
BACKGROUND = 128.0
N = 120  # side of the textured pattern (px)


def pattern(seed: int = 0, sigma: float = 3.0) -> NDArray[np.float32]:
    """High-contrast smooth random blob texture on a disc that fades into the background."""
    rng = np.random.default_rng(seed)
    tex = cv2.GaussianBlur(rng.standard_normal((N, N)).astype(np.float32), (0, 0), sigma)
    tex = np.clip((tex - tex.mean()) / tex.std(), -2.0, 2.0)
    yy, xx = np.mgrid[:N, :N] - (N - 1) / 2.0
    fade = np.clip((N / 2 - 4 - np.hypot(xx, yy)) / 3.0, 0.0, 1.0)
    return (BACKGROUND + 60.0 * tex * fade).astype(np.float32)


def render(pat: NDArray[np.float32], size: tuple[int, int], c: F, rgb: bool = False) -> NDArray:
    """uint8 image of ``size`` (W, H) with the pattern's centre at the sub-pixel point ``c``."""
    shift = c - (N - 1) / 2.0
    m = np.array([[1.0, 0.0, shift[0]], [0.0, 1.0, shift[1]]])
    img = cv2.warpAffine(pat, m, size, flags=cv2.INTER_CUBIC, borderValue=BACKGROUND)
    img = np.clip(np.rint(img), 0, 255).astype(np.uint8)
    return cv2.cvtColor(img, cv2.COLOR_GRAY2RGB) if rgb else img


def walk(rng: np.random.Generator, c: F, size: tuple[int, int], n: int, step: float) -> F:
    """n centres, each within +-step px per axis of the previous, kept 70 px from the borders."""
    out = []
    for _ in range(n):
        d = rng.uniform(-step, step, 2)
        if not ((70 < c + d) & (c + d < np.array(size) - 70)).all():
            d = -d
        c = c + d
        out.append(c)
    return np.array(out)


@pytest.mark.parametrize("size", [(320, 240), (640, 480)])
@pytest.mark.parametrize("rgb", [False, True])
def test_tracks_subpixel_translations(size: tuple[int, int], rgb: bool) -> None:
    rng = np.random.default_rng(7)
    pat = pattern(seed=1)
    c0 = np.array(size) / 2.0 + [0.37, -0.21]
    trk = WindowTracker()
    trk.init(render(pat, size, c0, rgb), c0)
    np.testing.assert_array_equal(trk.center, c0)
    errors = []
    for c in walk(rng, c0, size, 40, step=15.0):
        got = trk.update(render(pat, size, c, rgb))
        assert got is not None
        np.testing.assert_array_equal(got, trk.center)
        assert trk.score > 0.9
        errors.append(np.linalg.norm(got - c))
    assert max(errors) < 0.2


@pytest.mark.parametrize("sigma", [2.0, 4.0])
def test_other_textures_and_window_sizes(sigma: float) -> None:
    size = (320, 240)
    pat = pattern(seed=3, sigma=sigma)
    c = np.array([150.6, 110.2])
    trk = WindowTracker(window=31, search=12)
    trk.init(render(pat, size, c), c)
    for d in ([10.3, -0.4], [-0.45, 11.8], [-9.9, -9.75], [0.5, 0.5]):
        c = c + d
        got = trk.update(render(pat, size, c))
        assert got is not None and np.linalg.norm(got - c) < 0.2


def test_occlusion_and_removal_are_lost_then_reacquired() -> None:
    size = (320, 240)
    pat = pattern(seed=2)
    c = np.array([160.4, 121.3])
    trk = WindowTracker()
    trk.init(render(pat, size, c), c)
    c = c + [6.2, -3.1]
    assert trk.update(render(pat, size, c)) is not None
    last = trk.center
    occluded = render(pat, size, c)
    cv2.rectangle(
        occluded, (int(c[0]) - 40, int(c[1]) - 40), (int(c[0]) + 40, int(c[1]) + 40), 90, -1
    )
    assert trk.update(occluded) is None
    assert trk.score < trk.min_score
    np.testing.assert_array_equal(trk.center, last)  # keeps the last position
    assert trk.update(np.full((240, 320), 128, np.uint8)) is None  # pattern removed
    other = render(pattern(seed=99), size, c)  # a different texture is not the feature
    assert trk.update(other) is None
    c = c + [-4.4, 2.7]
    got = trk.update(render(pat, size, c))  # back, within the search window
    assert got is not None and np.linalg.norm(got - c) < 0.2


def test_leaving_the_image_is_lost_without_raising() -> None:
    size = (320, 240)
    pat = pattern(seed=4)
    c = np.array([200.2, 120.4])
    trk = WindowTracker()
    trk.init(render(pat, size, c), c)
    results = []
    for _ in range(20):  # drifts right, 9.7 px per frame, until far outside the image
        c = c + [9.7, 0.3]
        results.append((c.copy(), trk.update(render(pat, size, c))))
    half = (trk.window - 1) / 2.0
    for ci, got in results:
        if ci[0] + half <= 319 - 1:  # window still well inside
            assert got is not None and np.linalg.norm(got - ci) < 0.2
        elif ci[0] + half > 319:  # window would stick out of the image
            assert got is None
    assert results[-1][1] is None
    assert trk.center[0] + half <= 319  # the kept position is a valid window


def test_bad_inputs_raise() -> None:
    img = np.zeros((240, 320), np.uint8)
    for kwargs in ({"window": 0}, {"window": -50}, {"search": 0}, {"min_score": 1.5}):
        with pytest.raises(ValueError):
            WindowTracker(**kwargs)
    trk = WindowTracker()
    with pytest.raises(RuntimeError, match="init"):
        trk.update(img)
    for bad in (img.astype(np.float32), np.zeros((240, 320, 4), np.uint8), np.zeros(320, np.uint8)):
        with pytest.raises(ValueError, match="image"):
            trk.init(bad, (160.0, 120.0))
    for center in ((10.0, 120.0), (160.0, 225.0), (295.0, 120.0)):
        with pytest.raises(ValueError, match="does not fit"):
            trk.init(img, center)
    for center in ((np.nan, 120.0), (160.0,), ((160.0, 120.0),)):
        with pytest.raises(ValueError, match=r"^center must be a finite \(x, y\) pair"):
            trk.init(img, center)
    trk.init(img, (24.5, 24.5))  # touches the top-left corner: fits
    with pytest.raises(ValueError, match="image"):
        trk.update(np.zeros((240, 320), np.int16))


def zoomed(pat: NDArray[np.float32], size: tuple[int, int], target: F, ratio: float) -> NDArray:
    """uint8 view of ``size`` (W, H) with the pattern scaled by ``ratio``, centred at ``target``."""
    m = np.array([[ratio, 0.0, 0.0], [0.0, ratio, 0.0]])
    m[:, 2] = target - ratio * (N - 1) / 2.0
    big = cv2.warpAffine(pat, m, size, flags=cv2.INTER_CUBIC, borderValue=BACKGROUND)
    return np.clip(np.rint(big), 0, 255).astype(np.uint8)


@pytest.mark.parametrize(
    ("ratio", "near_border", "rgb"),
    [(4.0, False, False), (4.0, True, False), (0.5, False, False), (4.0, False, True)],
)
def test_rescale_finds_the_point_after_a_zoom(ratio: float, near_border: bool, rgb: bool) -> None:
    """A zoom by ``ratio`` about the image centre while the pattern also moved: ``rescale``
    matches the scaled template near the guess and re-centres on the point. The scaled
    template correlates less than a tracked frame: it is accepted from RESCALE_MIN_SCORE
    (0.3), whatever the tracker's own min_score."""
    size = (640, 480)
    pat = pattern(4, sigma=2.0)
    centre = np.array([319.5, 239.5])
    motion = np.array([2.0, -1.5])  # the pattern's motion during the frame of the change
    target = np.array([560.0, 400.0]) if near_border else centre + np.array([-70.2, 60.7])
    # (near a border: 80 px from two of them after the zoom, so the scaled template is cropped)
    c0 = centre + (target - centre) / ratio - motion
    tracker = WindowTracker(window=50, search=30)
    first = render(pat, size, c0)
    image = zoomed(pat, size, target, ratio)
    if rgb:
        first, image = (cv2.cvtColor(f, cv2.COLOR_GRAY2RGB) for f in (first, image))
    tracker.init(first, c0)
    guess = centre + (c0 - centre) * ratio  # the last position scaled: off by the motion
    found = tracker.rescale(image, guess, ratio)
    assert found is not None
    assert np.abs(found - target).max() < 0.5, (found, target)
    np.testing.assert_allclose(tracker.center, found)
    assert tracker.score == 1.0
    assert tracker.update(image) is not None  # the new template tracks in the new view
    strict = WindowTracker(window=50, search=30, min_score=1.0)  # no frame would pass it
    strict.init(first, c0)
    assert strict.rescale(image, guess, ratio) is not None
    for bad in (0.0, -2.0, np.inf, np.nan):
        with pytest.raises(ValueError, match="ratio"):
            tracker.rescale(image, guess, bad)
    with pytest.raises(RuntimeError, match="init"):
        WindowTracker().rescale(image, guess, ratio)


@pytest.mark.parametrize("ratio", [4.0, 0.5])
@pytest.mark.parametrize("side", ["left", "right", "top", "bottom"])
def test_rescale_next_to_each_border_crops_the_template_to_fit(side: str, ratio: float) -> None:
    """Zooming onto a point 30.3 px from a border: the scaled template (200 px at 4X) is cut
    to the part around the guess that fits the image there (a 25 px one at 0.5X is not cut),
    and the point is found."""
    size = (640, 480)
    pat = pattern(4, sigma=2.0)
    axis, sign = {"left": (0, -1), "right": (0, 1), "top": (1, -1), "bottom": (1, 1)}[side]
    target = np.array([300.2, 250.3])
    target[axis] = 30.3 if sign < 0 else size[axis] - 1 - 30.3
    c0 = np.array([319.5, 239.5])  # where it was before (a zoom about another point)
    if ratio > 1:
        c0 += (target - c0) / ratio
    tracker = WindowTracker(window=50, search=30)
    tracker.init(render(pat, size, c0), c0)
    guess = target.copy()
    guess[1 - axis] += 3.0  # off along the border only
    found = tracker.rescale(zoomed(pat, size, target, ratio), guess, ratio)
    assert found is not None and np.abs(found - target).max() < 0.5, (side, found, target)


def test_rescale_matches_only_two_windows_around_the_point() -> None:
    """Zooming in 4X, what lies farther than a window from the point may have changed (here
    turned negative): only the central 2 x 50 px of the scaled template are matched."""
    size = (640, 480)
    pat = pattern(4, sigma=2.0)
    target = np.array([300.2, 250.3])
    c0 = np.array([319.5, 239.5]) + (target - [319.5, 239.5]) / 4.0
    tracker = WindowTracker(window=50, search=30)
    tracker.init(render(pat, size, c0), c0)
    image = zoomed(pat, size, target, 4.0).astype(np.int16)
    x0, y0 = np.rint(target).astype(int) - 53
    keep = image[y0 : y0 + 107, x0 : x0 + 107].copy()
    image = 2 * int(BACKGROUND) - image  # everything turned negative...
    image[y0 : y0 + 107, x0 : x0 + 107] = keep  # ...but 53 px around the point
    found = tracker.rescale(np.clip(image, 0, 255).astype(np.uint8), target + 2.0, 4.0)
    assert found is not None and np.abs(found - target).max() < 0.5, found


@pytest.mark.parametrize("sigma", [0.5, 0.8])
def test_rescale_zooming_out_averages_the_template_as_the_pixels_do(sigma: float) -> None:
    """Zooming out 5X on a fine texture, each new pixel averages 5x5 old ones: the template
    shrunk the same way (INTER_AREA, not aliased) finds the point to 0.03 px."""
    rng = np.random.default_rng(1)
    tex = cv2.GaussianBlur(rng.standard_normal((400, 400)).astype(np.float32), (0, 0), sigma)
    scene = (BACKGROUND + 60.0 * np.clip((tex - tex.mean()) / tex.std(), -2.0, 2.0)).astype(
        np.float32
    )
    before = np.clip(np.rint(scene), 0, 255).astype(np.uint8)
    after = cv2.resize(scene, (80, 80), interpolation=cv2.INTER_AREA)
    after = np.clip(np.rint(after), 0, 255).astype(np.uint8)
    for c0 in ([199.5, 224.5], [199.5, 199.5], [149.5, 249.5], [224.5, 174.5]):
        c0 = np.array(c0)  # the 50x50 window on whole 5x5 blocks
        target = (c0 + 0.5) / 5.0 - 0.5  # the same point, pixel centres 5x coarser
        tracker = WindowTracker(window=50, search=10)
        tracker.init(before, c0)
        found = tracker.rescale(after, target + 0.7, 0.2)
        assert found is not None and np.abs(found - target).max() < 0.03, (found, target)


@pytest.mark.parametrize("window", [3, 50])
def test_rescale_by_one_finds_what_update_finds(window: int) -> None:
    """No zoom (ratio 1): the template is matched as it is, so the point is the one update
    finds (the smallest window too)."""
    size = (320, 240)
    pat = pattern(2, sigma=2.0)
    c0, c1 = np.array([160.3, 120.6]), np.array([163.1, 118.2])
    points = []
    for how in ("update", "rescale"):
        tracker = WindowTracker(window=window, search=5, min_score=-1.0)
        tracker.init(render(pat, size, c0), c0)
        image = render(pat, size, c1)
        points.append(tracker.update(image) if how == "update" else tracker.rescale(image, c0, 1.0))
    assert points[0] is not None and points[1] is not None
    np.testing.assert_allclose(points[1], points[0], atol=1e-4)


def test_rescale_searches_twice_the_range_and_a_lost_point_changes_nothing() -> None:
    size = (640, 480)
    pat = pattern(4, sigma=2.0)
    s = 5
    target = np.array([300.5, 250.5])
    c0 = np.array([319.5, 239.5]) + (target - [319.5, 239.5]) / 2.0
    image = zoomed(pat, size, target, 2.0)
    for off in (2.0 * s, -2.0 * s):  # guess 2 x search off: found
        tracker = WindowTracker(window=50, search=s)
        tracker.init(render(pat, size, c0), c0)
        found = tracker.rescale(image, target + off, 2.0)
        assert found is not None and np.abs(found - target).max() < 0.5, (off, found)
    for off in (2.8 * s, -2.8 * s):  # beyond: lost, or a point within 2 x search + 1
        tracker = WindowTracker(window=50, search=s)
        tracker.init(render(pat, size, c0), c0)
        found = tracker.rescale(image, target + off, 2.0)
        assert found is None or np.abs(found - (target + off)).max() <= 2 * s + 1, (off, found)
    tracker = WindowTracker(window=50, search=s)
    first = render(pat, size, c0)
    tracker.init(first, c0)
    assert tracker.rescale(np.full((480, 640), 128, np.uint8), target, 2.0) is None  # lost
    np.testing.assert_array_equal(tracker.center, c0)  # the tracker is unchanged:
    got = tracker.update(first)  # its old template still finds the old point
    assert got is not None and np.abs(got - c0).max() < 0.05


def test_defaults_and_the_state_before_and_after_init() -> None:
    """The thesis's 50x50 window, +-20 px and 0.6 by default; before init the centre is NaN
    (x, y) and the score NaN, after it the centre is the float point given and the score 1."""
    trk = WindowTracker()
    assert (trk.window, trk.search, trk.min_score) == (50, 20, 0.6)
    assert trk.center.dtype == np.float64 and trk.center.shape == (2,)
    assert np.isnan(trk.center).all() and np.isnan(trk.score)
    trk.init(np.zeros((240, 320), np.uint8), (160, 120))  # integers: kept as floats
    assert trk.center.dtype == np.float64 and trk.score == 1.0
    np.testing.assert_array_equal(trk.center, [160.0, 120.0])


def test_arguments_at_their_bounds_and_just_beyond() -> None:
    for kwargs in ({"window": 3}, {"search": 1}, {"min_score": -1.0}, {"min_score": 1.0}):
        WindowTracker(**kwargs)  # type: ignore[arg-type]
    for kwargs, name in (
        ({"window": 2}, "window"),
        ({"window": 2.5}, "window"),
        ({"search": 0}, "search"),
        ({"search": 1.5}, "search"),
        ({"min_score": -1.01}, "min_score"),
        ({"min_score": 1.01}, "min_score"),
    ):
        with pytest.raises(ValueError, match=name):
            WindowTracker(**kwargs)  # type: ignore[arg-type]
    trk = WindowTracker()
    img = np.zeros((240, 320), np.uint8)
    # the 50x50 window (samples c +- 24.5) touching each border fits; 0.5 px further does not
    for center in ((24.5, 24.5), (294.5, 214.5), (24.5, 214.5), (294.5, 24.5)):
        trk.init(img, center)
    for center in ((24.0, 120.0), (160.0, 24.0), (295.0, 120.0), (160.0, 215.0)):
        with pytest.raises(ValueError, match="does not fit"):
            trk.init(img, center)
    for empty in (np.zeros((0, 320), np.uint8), np.zeros((240, 0, 3), np.uint8)):
        with pytest.raises(ValueError, match="gray"):
            trk.init(empty, (160.0, 120.0))
        with pytest.raises(ValueError, match="gray"):
            trk.update(empty)
    trk.init(img, (160.0, 120.0))
    assert trk.update(np.zeros((20, 20), np.uint8)) is None  # the window has no place at all
    assert np.isnan(trk.score)
    strip = render(pattern(seed=1), (50, 240), np.array([24.5, 120.0]))  # as wide as the window
    trk.init(strip, (24.5, 120.0))
    assert trk.update(strip) is None  # one place across: pinned to both borders, lost...
    assert trk.score > 0.99  # ...but its score measured there


def test_an_rgb_image_is_tracked_as_its_gray_version() -> None:
    """Each channel a different texture: the tracker sees only their gray mix."""
    size = (320, 240)
    c0, c1 = np.array([160.3, 120.6]), np.array([166.1, 115.8])
    frames = []
    for c in (c0, c1):
        channels = [render(pattern(seed), size, c + 9.0 * k) for k, seed in enumerate((5, 6, 7))]
        frames.append(np.dstack(channels))
    results = []
    for to_gray in (False, True):
        trk = WindowTracker()
        first, second = (cv2.cvtColor(f, cv2.COLOR_RGB2GRAY) if to_gray else f for f in frames)
        trk.init(first, c0)
        results.append((trk.update(second), trk.score))
    assert results[0][0] is not None and results[1][0] is not None
    np.testing.assert_array_equal(results[0][0], results[1][0])
    assert results[0][1] == results[1][1]


SEARCH = 6


@pytest.mark.parametrize("near_left", [False, True])
def test_the_search_range_and_its_sub_pixel_margin(near_left: bool) -> None:
    """From a window on whole pixels, motions up to +-(search + 0.5) px per axis are found to
    sub-pixel accuracy (the extra pixel of the search gives the peak at +-search its 3x3
    neighbourhood), also next to a border that clips the search; beyond, with min_score -1
    (never lost but at a border), the point found stays within search + 1 px of the last."""
    size = (320, 240)
    pat = pattern(seed=5, sigma=4.0)
    start = np.array([27.5 if near_left else 160.5, 120.5])  # near_left: 3 px from the border
    trk = WindowTracker(window=50, search=SEARCH, min_score=-1.0)
    d = SEARCH + 0.4
    moves = [(0.0, d), (0.0, -d)] + ([] if near_left else [(d, 0.0), (-d, 0.0), (d, -d)])
    for move in moves:
        trk.init(render(pat, size, start), start)
        c = start + move
        got = trk.update(render(pat, size, c))
        assert got is not None and np.abs(got - c).max() < 0.2, (move, got, c)
    if near_left:
        return
    for move in [
        (0.0, 3.0 * SEARCH),
        (0.0, -3.0 * SEARCH),
        (3.0 * SEARCH, 0.0),
        (-3.0 * SEARCH, 0.0),
    ]:
        trk.init(render(pat, size, start), start)
        got = trk.update(render(pat, size, start + move))
        assert got is not None, move
        assert np.abs(got - start).max() <= SEARCH + 1 + 1e-9, (move, got)


def test_a_score_equal_to_min_score_is_kept() -> None:
    """A blank image correlates 0 with any texture: min_score 0 keeps it, a hair above loses it."""
    size = (320, 240)
    c = np.array([160.0, 120.0])
    blank = np.full((240, 320), 128, np.uint8)
    for floor, kept in ((0.0, True), (1e-6, False)):
        trk = WindowTracker(min_score=floor)
        trk.init(render(pattern(seed=1), size, c), c)
        got = trk.update(blank)
        assert trk.score == 0.0 and (got is not None) == kept
        if got is not None:  # somewhere in the search window, as any other point there
            assert np.abs(got - c).max() <= trk.search + 1


@pytest.mark.parametrize("side", ["left", "right", "top", "bottom"])
def test_a_window_next_to_each_border_is_tracked_and_one_leaving_it_is_lost(side: str) -> None:
    """1.3 px from the border the window is found (sub-pixel); moving on, the correlation
    peak is pinned to the border and the feature is lost (None), its last position kept."""
    size = (320, 240)
    pat = pattern(seed=4)
    half = 24.5
    axis, sign = {"left": (0, -1), "right": (0, 1), "top": (1, -1), "bottom": (1, 1)}[side]
    edge = (half + 1.3) if sign < 0 else (size[axis] - 1 - half - 1.3)
    c = np.array([160.2, 120.4])
    trk = WindowTracker()
    trk.init(render(pat, size, c), c)
    c_near = c.copy()
    c_near[axis] = edge
    n = int(np.ceil(abs(c_near[axis] - c[axis]) / 15.0))  # steps within the search range
    for target in np.linspace(c, c_near, n + 1)[1:]:
        got = trk.update(render(pat, size, target))
        assert got is not None and np.abs(got - target).max() < 0.2, (side, target, got)
    last = trk.center
    for step in (3.0, 9.0, 20.0):
        c_out = c_near.copy()
        c_out[axis] += sign * step
        assert trk.update(render(pat, size, c_out)) is None, (side, step)
        np.testing.assert_array_equal(trk.center, last)


@pytest.mark.parametrize(
    ("abc", "vertex"),
    [
        ((0.5, 1.0, 0.5), 0.0),  # symmetric peak
        ((0.0, 1.0, 0.5), 1.0 / 6.0),
        ((0.5, 1.0, 0.0), -1.0 / 6.0),
        ((5.0, 0.0, -10.0), -0.5),  # vertex at -1.5: clipped to the half pixel
        ((-10.0, 0.0, 5.0), 0.5),
        ((1.0, 1.0, 1.0), 0.0),  # flat: no vertex, the integer peak stays
        ((0.0, 0.0, 0.9), 0.0),  # curving up (a minimum): no vertex
        ((2.0, 0.0, 1.0), 0.0),
    ],
)
def test_the_sub_pixel_vertex_is_clipped_and_absent_without_a_maximum(
    abc: tuple[float, float, float], vertex: float
) -> None:
    """The parabola fit of the peak: its vertex, clipped to +-0.5 px, or 0 where the three
    scores have no maximum (which float32 ties at a flat correlation peak can give)."""
    got = _vertex(*abc)
    assert isinstance(got, float) and got == pytest.approx(vertex, abs=1e-12)


def test_the_tracker_keeps_its_own_copy_of_the_centre_and_checks_the_guess() -> None:
    image = render(pattern(), (320, 240), np.array([160.0, 120.0]))
    centre = np.array([160.0, 120.0])
    tracker = WindowTracker()
    tracker.init(image, centre)
    centre[:] = [10.0, 10.0]  # the caller reuses its array
    np.testing.assert_array_equal(tracker.center, [160.0, 120.0])
    for guess in ([np.nan, 120.0], [160.0], [[160.0, 120.0]]):
        with pytest.raises(ValueError, match=r"^guess must be a finite"):
            tracker.rescale(image, guess, 2.0)
