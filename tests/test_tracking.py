"""Tests of the 50x50 window tracker (uvs_gym.vision.WindowTracker) on synthetic images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.vision import WindowTracker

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
    with pytest.raises(ValueError, match="center"):
        trk.init(img, (np.nan, 120.0))
    trk.init(img, (24.5, 24.5))  # touches the top-left corner: fits
    with pytest.raises(ValueError, match="image"):
        trk.update(np.zeros((240, 320), np.int16))


@pytest.mark.parametrize(("ratio", "near_border"), [(4.0, False), (4.0, True), (0.5, False)])
def test_rescale_finds_the_point_after_a_zoom(ratio: float, near_border: bool) -> None:
    """A zoom by ``ratio`` about the image centre while the pattern also moved: ``rescale``
    matches the scaled template near the guess and re-centres on the point."""
    size = (640, 480)
    pat = pattern(4, sigma=2.0)
    centre = np.array([319.5, 239.5])
    motion = np.array([2.0, -1.5])  # the pattern's motion during the frame of the change
    target = np.array([560.0, 400.0]) if near_border else centre + np.array([-70.2, 60.7])
    # (near a border: 80 px from two of them after the zoom, so the scaled template is cropped)
    c0 = centre + (target - centre) / ratio - motion
    tracker = WindowTracker(window=50, search=30)
    tracker.init(render(pat, size, c0), c0)
    m = np.array([[ratio, 0.0, 0.0], [0.0, ratio, 0.0]])  # the pattern itself scaled by ratio
    m[:, 2] = target - ratio * (N - 1) / 2.0
    big = cv2.warpAffine(pat, m, size, flags=cv2.INTER_CUBIC, borderValue=BACKGROUND)
    image = np.clip(np.rint(big), 0, 255).astype(np.uint8)
    guess = centre + (c0 - centre) * ratio  # the last position scaled: off by the motion
    found = tracker.rescale(image, guess, ratio)
    assert found is not None
    assert np.abs(found - target).max() < 0.5, (found, target)
    np.testing.assert_allclose(tracker.center, found)
    assert tracker.update(image) is not None  # the new template tracks in the new view
    with pytest.raises(ValueError, match="ratio"):
        tracker.rescale(image, guess, 0.0)
