"""Tests of uvs_gym.vision.draw_features: the measured features as green dots, the goal as red
crosses (numbered on request), segments as blue lines, on an enlarged copy of the image."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from numpy.typing import NDArray

from uvs_gym.vision import draw_features
from uvs_gym.vision.overlay import FEATURE_RGB, GOAL_RGB, SEGMENT_RGB

U8 = NDArray[np.uint8]


def black(rows: int, cols: int | None = None) -> U8:
    return np.zeros((rows, cols or rows * 4 // 3, 3), np.uint8)


def run_length(line: NDArray[np.bool_], at: int) -> int:
    """Length of the run of True through index ``at``."""
    if not line[at]:
        return 0
    lo, hi = at, at
    while lo > 0 and line[lo - 1]:
        lo -= 1
    while hi < line.size - 1 and line[hi + 1]:
        hi += 1
    return hi - lo + 1


def test_draw_features_marks_a_copy() -> None:
    image = np.full((60, 80, 3), 255, np.uint8)
    out = draw_features(image, [20.0, 30.0, np.nan, 5.0], [60.0, 30.0], [[[10, 10], [70, 10]]])
    assert (image == 255).all()  # the input is untouched
    assert not np.shares_memory(out, image)
    assert tuple(out[30, 20]) == FEATURE_RGB == (0, 190, 0)  # s: a green dot
    assert tuple(out[30, 60]) == GOAL_RGB == (230, 0, 0)  # s*: a red cross
    assert out[10, 40, 2] > out[10, 40, 0] and SEGMENT_RGB == (0, 120, 255)  # segment: blue
    assert out.shape == image.shape and out.dtype == np.uint8
    assert draw_features(image, [20.0, 30.0], None, scale=2).shape == (120, 160, 3)


def test_bad_image_or_scale_is_refused() -> None:
    for image in (
        np.zeros((60, 80), np.uint8),  # gray
        np.zeros((60, 80, 4), np.uint8),  # RGBA
        np.zeros((60, 80, 3), np.float32),  # not uint8
    ):
        with pytest.raises(ValueError, match="image"):
            draw_features(image, None, None)
    for scale in (0, -1, 2.0, True, "2"):
        with pytest.raises(ValueError, match="scale"):
            draw_features(black(60), None, None, scale=scale)  # type: ignore[arg-type]


def test_scale_enlarges_by_the_nearest_pixel_and_the_marks_go_with_it() -> None:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (40, 50, 3), dtype=np.uint8)
    for scale in (1, 2, 3):
        plain = draw_features(image, None, None, scale=scale)
        np.testing.assert_array_equal(plain, image.repeat(scale, 0).repeat(scale, 1))
    # a point at (20.2, 30.4) is at (60.6, 91.2) in the 3x image: drawn at its nearest pixel
    out = draw_features(black(120), [20.2, 30.4], [10.0, 10.0], scale=3)
    assert out.shape == (360, 480, 3)
    assert tuple(out[91, 61]) == FEATURE_RGB and tuple(out[30, 30]) == GOAL_RGB
    # an integer array of coordinates is scaled without overflowing its type
    out = draw_features(black(150, 250), np.array([200, 100], np.uint8), None, scale=2)
    assert tuple(out[200, 400]) == FEATURE_RGB


@pytest.mark.parametrize(("rows", "size"), [(60, 1), (240, 5), (480, 10)])
def test_the_marks_grow_with_the_image(rows: int, size: int) -> None:
    """size = rows // 48 (at least 1; 5 px at 240 rows): a filled, smoothed dot of radius
    max(2, size - 1); a cross of arms size + 2 px, max(1, size // 3) px thick."""
    assert size == max(1, rows // 48)
    y, x = rows // 2, rows // 2
    dot = draw_features(black(rows), [x, y], None)
    radius = max(2, size - 1)
    for line in (dot[y, :, 1], dot[:, x, 1]):  # across and down: a filled disc
        assert run_length(line >= 95, x) == 2 * radius + 1
    assert tuple(dot[y, x]) == FEATURE_RGB
    assert ((dot[..., 1] > 0) & (dot[..., 1] < 190)).any()  # antialiased edge
    cross = draw_features(black(rows), None, [x, y])
    red = cross[..., 0] == GOAL_RGB[0]
    arm, thick = size + 2, max(1, size // 3)
    width = {1: 1, 3: 5}[thick]  # as OpenCV draws a line of that thickness
    assert run_length(red[y], x) == run_length(red[:, x], y) == 2 * arm + width
    assert run_length(red[:, x + arm - 1], y) == width  # near an arm's end
    assert run_length(red[y + arm - 1], x) == width
    assert not red[y + arm, x + arm] and not red[y - arm, x + arm]  # a cross, not an x
    assert (cross[..., 1:] == 0).all()  # pure red
    label_free = red.copy()
    reach = arm + width // 2
    label_free[y - reach : y + reach + 1, x - reach : x + reach + 1] = False
    assert not label_free.any()  # not numbered by default


def glyph(text: str) -> tuple[U8, tuple[int, int]]:
    """The red pixels of ``text`` in the label font, cropped to their bounding box, and the
    box's offset from the text's origin (bottom left)."""
    canvas = black(100)
    cv2.putText(canvas, text, (30, 60), cv2.FONT_HERSHEY_SIMPLEX, 0.5, GOAL_RGB, 1)
    ys, xs = np.nonzero(canvas[..., 0])
    box = canvas[ys.min() : ys.max() + 1, xs.min() : xs.max() + 1]
    return box, (int(xs.min()) - 30, int(ys.min()) - 60)


def test_numbered_goals_are_labelled_from_one_below_right_of_their_cross() -> None:
    rows = 240
    size = rows // 48
    goal = [[60.0, 60.0], [200.0, 60.0], [60.0, 170.0]]
    out = draw_features(black(rows), None, goal, numbered=True)
    plain = draw_features(black(rows), None, goal)
    for i, (x, y) in enumerate(np.array(goal, int)):
        text, (dx, dy) = glyph(str(i + 1))
        x0, y0 = x + size + 2 + dx, y + size + 2 + dy  # the text's origin: size + 2 px off
        h, w = text.shape[:2]
        expected = plain.copy()  # the plain cross, with the text drawn over it
        box = expected[y0 : y0 + h, x0 : x0 + w]
        drawn = text[..., 0] > 0
        box[drawn] = text[drawn]
        np.testing.assert_array_equal(
            out[y - 20 : y + 40, x - 20 : x + 60], expected[y - 20 : y + 40, x - 20 : x + 60]
        )


def test_segments_are_thin_smoothed_blue_lines() -> None:
    out = draw_features(black(120), None, None, [[[10, 20], [150, 20]], [[10, 40], [150, 110]]])
    blue = out[..., 2] >= 128
    assert blue[20, 10:151].all() and out[20, 80, 0] == 0 and out[20, 80, 2] > 200
    assert run_length(blue[:, 80], 20) == 1  # one pixel wide
    assert blue[75, 80]  # the diagonal, through its midpoint
    column = out[45:105, 80, 2]
    assert ((column > 0) & (column < 255)).sum() >= 2  # antialiased: partial pixels
    assert blue[:118, 10:151].sum() < 2 * 141 + 2 * 141  # both about a pixel wide


def test_lost_and_far_points_are_left_out() -> None:
    """A row with a non-finite or absurdly far (1e5 px and beyond) coordinate is not drawn;
    the others are."""
    empty = black(120)
    far = 1e5
    for features in ([np.nan, 30.0], [30.0, np.inf], [far, 30.0], [-far, 30.0], [30.0, 1e7]):
        assert (draw_features(empty, features, features) == 0).all(), features
    for segment in ([[20, 30], [far, 30]], [[20, 30], [np.nan, 30]], [[20, 30], [30, -2 * far]]):
        assert (draw_features(empty, None, None, [segment]) == 0).all(), segment
    out = draw_features(empty, [np.nan, 5.0, 40.0, 50.0], [[far - 1, 0.0], [80.0, 60.0]])
    assert tuple(out[50, 40]) == FEATURE_RGB and tuple(out[60, 80]) == GOAL_RGB
    kept = draw_features(empty, None, None, [[[20, 30], [far - 1, 30]]])  # just within: drawn
    assert kept[30, 100, 0] == 0 and kept[30, 100, 2] > 200
