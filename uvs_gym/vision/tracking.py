"""Window (template) tracker of a feature point (thesis 5.1.2, 5.2: a 50x50 window).

The thesis tracks a 50x50 window with ESM; this is a normalized cross-correlation tracker with a
sub-pixel peak, which suffices for translating features. Pixel convention: OpenCV's (pixel
(i, j) has its centre at x = i, y = j; x right, y down).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
# A template scaled by a zoom ratio is blurred (zooming in) or aliased (zooming out) against the
# new view, so its correlation peak is lower than a tracked frame's (0.4-0.6 measured at 1X ->
# 4X); re-acquisition accepts it from this score, within the local search window only.
RESCALE_MIN_SCORE = 0.3


def _check_image(image: np.ndarray) -> None:
    """ValueError unless ``image`` is a non-empty gray (H, W) or RGB (H, W, 3) uint8 array."""
    if not isinstance(image, np.ndarray) or image.dtype != np.uint8:
        raise ValueError(f"image must be a uint8 array, got {getattr(image, 'dtype', type(image))}")
    if not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)) or image.size == 0:
        raise ValueError(f"image must be gray (H, W) or RGB (H, W, 3), got shape {image.shape}")


def _point(name: str, value: ArrayLike) -> FloatArray:
    """``value`` as a new float64 (x, y) array; ValueError naming ``name`` unless it is a
    finite pair."""
    p = np.array(value, dtype=np.float64)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise ValueError(f"{name} must be a finite (x, y) pair, got {value!r}")
    return p


def _gray(image: np.ndarray) -> np.ndarray:
    """Gray (H, W) uint8 version of a validated gray or RGB image."""
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def _vertex(a: float, b: float, c: float) -> float:
    """Abscissa in [-0.5, 0.5] of the vertex of the parabola through (-1, a), (0, b), (1, c)."""
    curv = a - 2.0 * b + c
    return 0.0 if curv >= 0.0 else float(np.clip(0.5 * (a - c) / curv, -0.5, 0.5))


class WindowTracker:
    """Track a ``window`` x ``window`` template by normalized cross-correlation.

    :meth:`init` stores the template centred exactly on a sub-pixel point; :meth:`update`
    searches +-``search`` px (+1 for the sub-pixel fit) around the last position with
    ``cv2.matchTemplate`` (TM_CCOEFF_NORMED), refines the peak to sub-pixel (separable parabola on
    its 3x3 neighbourhood, clipped to +-0.5 px) and returns the new centre, or None if the best
    score is below ``min_score`` or the window leaves the image (the correlation peak is
    pinned to the image border; the feature is lost, the last position is kept and the search
    resumes there next frame). The template is not updated.
    """

    def __init__(self, window: int = 50, search: int = 20, min_score: float = 0.6) -> None:
        if int(window) != window or window < 3:
            raise ValueError(f"window must be an integer >= 3 px, got {window}")
        if int(search) != search or search <= 0:
            raise ValueError(f"search must be a positive integer (px), got {search}")
        if not -1.0 <= min_score <= 1.0:
            raise ValueError(f"min_score must be in [-1, 1], got {min_score}")
        self.window, self.search, self.min_score = int(window), int(search), float(min_score)
        self._template: np.ndarray | None = None
        self._center = np.full(2, np.nan)
        self._score = math.nan

    @property
    def center(self) -> FloatArray:
        """Last tracked centre (x, y) in px (NaN before :meth:`init`)."""
        return self._center.copy()

    @property
    def score(self) -> float:
        """Best correlation score of the last :meth:`update` (1.0 after :meth:`init`)."""
        return self._score

    def _fits(self, c: FloatArray, shape: tuple[int, ...]) -> bool:
        half = (self.window - 1) / 2.0  # template samples span c +- half
        h, w = shape[:2]
        return bool(
            c[0] - half >= 0 and c[1] - half >= 0 and c[0] + half <= w - 1 and c[1] + half <= h - 1
        )

    def init(self, image: np.ndarray, center: ArrayLike) -> None:
        """Store the template centred on the sub-pixel point ``center`` (x, y) of ``image``."""
        _check_image(image)
        gray = _gray(image)
        c = _point("center", center)  # a copy: the caller's array may change
        if not self._fits(c, gray.shape):
            raise ValueError(
                f"a {self.window}x{self.window} window at {tuple(c)} does not fit in the "
                f"{gray.shape[1]}x{gray.shape[0]} image"
            )
        size = (self.window, self.window)
        self._template = cv2.getRectSubPix(gray, size, (c[0], c[1]), patchType=cv2.CV_32F)
        self._center, self._score = c, 1.0

    def update(self, image: np.ndarray) -> FloatArray | None:
        """New centre (2,) of the feature in ``image``, or None if it is lost."""
        if self._template is None:
            raise RuntimeError("call init() before update()")
        c = self._match(image, self._template, self._center, self.search)
        if c is None or not self._fits(c, image.shape):
            return None
        self._center = c
        return c.copy()

    def rescale(self, image: np.ndarray, guess: ArrayLike, ratio: float) -> FloatArray | None:
        """After the optics scaled the view by ``ratio`` (a zoom change): find the feature near
        ``guess`` with the template scaled by ``ratio`` (``cv2.resize``), searching twice the
        usual range, and take a new template there. The new centre, or None if it is lost (the
        tracker is then unchanged)."""
        if self._template is None:
            raise RuntimeError("call init() before rescale()")
        if not (np.isfinite(ratio) and ratio > 0):
            raise ValueError(f"ratio must be a finite number > 0, got {ratio!r}")
        size = max(3, round(self.window * ratio))
        area = cv2.INTER_AREA if ratio < 1 else cv2.INTER_LINEAR
        scaled = cv2.resize(self._template, (size, size), interpolation=area)
        guess_c = _point("guess", guess)
        # Zooming in, keep the centre of the scaled template: at most two windows wide, and
        # small enough to fit the image around the guess (the point may be near a border).
        h, w = image.shape[:2]
        room = 2 * int(min(guess_c[0], guess_c[1], w - 1 - guess_c[0], h - 1 - guess_c[1]))
        crop = max(3, min(size, 2 * self.window, room))
        cut = (size - crop) // 2
        scaled = np.ascontiguousarray(scaled[cut : cut + crop, cut : cut + crop])
        c = self._match(image, scaled, guess_c, 2 * self.search, RESCALE_MIN_SCORE)
        if c is None or not self._fits(c, image.shape):
            return None
        self.init(image, c)
        return c.copy()

    def _match(
        self,
        image: np.ndarray,
        template: np.ndarray,
        center: FloatArray,
        search: int,
        min_score: float | None = None,
    ) -> FloatArray | None:
        """The sub-pixel centre of the best match of ``template`` within +-``search`` px of
        ``center``, or None (score below ``min_score``, or pinned to the image border)."""
        _check_image(image)
        win, h, w = template.shape[0], image.shape[0], image.shape[1]
        half = (win - 1) / 2.0
        # Template top-left corners u (integers) within +-(search + 1) of the current one (the
        # extra pixel gives a peak at +-search its 3x3 neighbourhood), clipped to the image.
        reach = search + 1
        u0 = np.rint(center - half).astype(int)
        lo = np.maximum(u0 - reach, 0)
        hi = np.minimum(u0 + reach, np.array([w, h]) - win)
        if (hi < lo).any():
            self._score = math.nan
            return None
        # Only the search region is converted to gray.
        region = _gray(image[lo[1] : hi[1] + win, lo[0] : hi[0] + win])
        res = cv2.matchTemplate(region.astype(np.float32), template, cv2.TM_CCOEFF_NORMED)
        res = np.nan_to_num(res, nan=-1.0)
        _, best, _, (px, py) = cv2.minMaxLoc(res)
        self._score = float(best)
        peak = np.array([px, py])
        clipped_lo, clipped_hi = lo > u0 - reach, hi < u0 + reach
        at_border = (clipped_lo & (peak == 0)) | (clipped_hi & (peak == hi - lo))
        floor = self.min_score if min_score is None else min_score
        if best < floor or at_border.any():  # lost, or pinned to the image border
            return None
        # Sub-pixel peak: separable parabola fit through the 3x3 neighbourhood, per axis.
        dx = _vertex(*res[py, px - 1 : px + 2]) if 0 < px < res.shape[1] - 1 else 0.0
        dy = _vertex(*res[py - 1 : py + 2, px]) if 0 < py < res.shape[0] - 1 else 0.0
        return np.asarray(lo + peak + np.array([dx, dy]) + half, dtype=np.float64)
