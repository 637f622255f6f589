"""Features drawn on an image: the measured s as dots, the goal s* as crosses, and line
segments (a shape's bitangents), in the pixel convention of the rest of ``uvs_gym.vision``."""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

FEATURE_RGB = (0, 190, 0)  # s: green dots
GOAL_RGB = (230, 0, 0)  # s*: red crosses
SEGMENT_RGB = (0, 120, 255)  # bitangents: blue lines
_FAR_PX = 1e5  # points farther out than this are not drawn (OpenCV needs int coordinates)


def _rows(values: ArrayLike | None, scale: float, width: int = 2) -> list[list[int]]:
    """Rows of ``width`` coordinates (a point, a segment's two ends) of a flat or shaped array,
    as integer pixels of the scaled image; rows with a non-finite or absurdly far coordinate
    are left out (a lost feature has nowhere to be drawn)."""
    if values is None:
        return []
    rows = np.asarray(values, dtype=np.float64).reshape(-1, width) * scale
    keep = np.all(np.isfinite(rows) & (np.abs(rows) < _FAR_PX), axis=1)
    return np.rint(rows[keep]).astype(int).tolist()


def draw_features(
    image: NDArray[np.uint8],
    features: ArrayLike | None,
    goal: ArrayLike | None,
    segments: ArrayLike | None = None,
    *,
    scale: int = 1,
    numbered: bool = False,
) -> NDArray[np.uint8]:
    """A copy of the RGB ``image`` (enlarged ``scale`` times, nearest pixel) with the features
    ``features`` (x1, y1, x2, y2, ...) as dots, the goal ``goal`` as crosses (numbered from 1
    when ``numbered``) and ``segments`` (K, 2, 2) as lines; the input is never changed."""
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        raise ValueError(f"image must be (H, W, 3) uint8, got {image.shape} {image.dtype}")
    if isinstance(scale, bool) or not isinstance(scale, int) or scale < 1:
        raise ValueError(f"scale={scale!r} must be a positive integer")
    if scale == 1:
        out = image.copy()
    else:
        out = np.asarray(
            cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST), np.uint8
        )
    size = max(1, min(out.shape[:2]) // 48)  # marks grow with the image: 5 px at 240 rows
    for x0, y0, x1, y1 in _rows(segments, scale, 4):
        cv2.line(out, (x0, y0), (x1, y1), SEGMENT_RGB, 1, cv2.LINE_AA)
    for x, y in _rows(features, scale):
        cv2.circle(out, (x, y), max(2, size - 1), FEATURE_RGB, -1, cv2.LINE_AA)
    for i, (x, y) in enumerate(_rows(goal, scale)):
        cv2.drawMarker(out, (x, y), GOAL_RGB, cv2.MARKER_CROSS, 2 * size + 4, max(1, size // 3))
        if numbered:
            at = (x + size + 2, y + size + 2)
            cv2.putText(out, str(i + 1), at, cv2.FONT_HERSHEY_SIMPLEX, 0.5, GOAL_RGB, 1)
    return out
