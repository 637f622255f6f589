"""Look-alike plates fixed in the PA10 cell, and recognising the tool plate among them.

``distractors=N`` on the PA10ShapeAlign IDs: N plates of the tool plate's colour and size with
three notches laid out otherwise are fixed in the view's corners (top-left, bottom-left,
top-right, bottom-right), about 3.1 m from the camera
(1.2 m behind the tool plate: they look about 0.6 times as large), each tilted out of the image
plane. In pixel mode the pipeline takes every dark blob and keeps the one whose canonical curve
matches the shape taught at the goal (thesis 4.3.2, ``uvs_gym.vision.match_shape``).
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

from uvs_gym.envs.checks import check_number
from uvs_gym.sim.camera import PinholeCamera
from uvs_gym.sim.scene import DARK, FixedPlate, Plate
from uvs_gym.sim.shapes import LOOK_ALIKES, look_alike_shapes
from uvs_gym.vision import (
    ShapeSignature,
    match_shape,
    shape_contour,
    shape_contours,
    shape_signature,
)

FloatArray = NDArray[np.float64]

MAX_DISTRACTORS = len(LOOK_ALIKES)
DEPTH_M = 3.1  # camera -> distractor centre, along the optical axis
# Where each stands: image centre as fractions of (W, H), then turns (deg) about its v axis, its
# u axis and its normal. The fourth stands behind the forearm, which hides part of it.
SPOTS = (
    (0.15, 0.21, 25.0, -15.0, 40.0),
    (0.15, 0.79, 20.0, 10.0, -140.0),
    (0.85, 0.21, -25.0, -10.0, 160.0),
    (0.85, 0.79, -20.0, 15.0, -70.0),
)
CLEARANCE_PX = 6.0  # the tool plate's start and taught outlines stay this far from any of them
MIN_SCORE = 0.5  # match_shape score below which no blob is taken for the tool plate


def check_distractors(value: object) -> int:
    """``distractors`` as an int in 0..MAX_DISTRACTORS (TypeError / ValueError naming it)."""
    check_number("distractors", value, 0, integer=True)
    n = int(value)  # type: ignore[call-overload]  # an Integral, checked above
    if n > MAX_DISTRACTORS:
        raise ValueError(f"distractors={value!r} must be <= {MAX_DISTRACTORS}")
    return n


def _turn(axis: int, deg: float) -> FloatArray:
    """Rotation by ``deg`` about coordinate axis ``axis`` (0, 1, 2)."""
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    i, j = [a for a in range(3) if a != axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def place(count: int, camera: PinholeCamera) -> tuple[FixedPlate, ...]:
    """The first ``count`` look-alikes at their `SPOTS`, facing ``camera``."""
    fixed = []
    for shape, (fx, fy, about_v, about_u, about_n) in zip(
        look_alike_shapes(count), SPOTS, strict=False
    ):
        ray = np.linalg.solve(camera.K, [fx * camera.width, fy * camera.height, 1.0])
        centre = camera.position + DEPTH_M * camera.R.T @ ray
        # facing the camera: u along the image's x, v against its y, normal towards the camera
        facing = camera.R.T @ np.diag([1.0, -1.0, -1.0])
        axes = facing @ _turn(1, about_v) @ _turn(0, about_u) @ _turn(2, about_n)
        fixed.append(FixedPlate(Plate(shape, DARK), centre, axes))
    return tuple(fixed)


class Distractors:
    """The look-alikes of one env: where they show in the image, and picking the tool plate
    among the dark blobs by the shape taught at the goal."""

    def __init__(self, fixed: tuple[FixedPlate, ...], camera: PinholeCamera) -> None:
        self.fixed = fixed
        self.camera = camera
        self.outlines = [camera.project(f.outline_world()) for f in fixed]
        for i, px in enumerate(self.outlines):
            if not camera.in_image(px, CLEARANCE_PX):
                raise ValueError(
                    f"distractors={len(fixed)}: look-alike {i} is not {CLEARANCE_PX:g} px inside "
                    f"this camera's {camera.width}x{camera.height} image"
                )
        size = (camera.height, camera.width)
        mask = np.zeros(size, np.uint8)
        for px in self.outlines:
            cv2.fillPoly(mask, [np.round(px).astype(np.int32)], 1)
        r = int(np.ceil(CLEARANCE_PX))
        disc = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        self._near = cv2.dilate(mask, disc).astype(bool)  # the look-alikes, grown by the clearance
        self.taught: ShapeSignature | None = None
        self._shown = np.zeros((0, 2))  # the tool plate's outline at the taught pose
        self._refined: dict[bytes, FloatArray | None] = {}  # the still look-alikes' contours

    def __len__(self) -> int:
        return len(self.fixed)

    def clear_of(self, outline_px: FloatArray) -> bool:
        """True if the tool plate's projected outline keeps CLEARANCE_PX from every look-alike."""
        if not self.fixed:
            return True
        plate = np.zeros(self._near.shape, np.uint8)
        cv2.fillPoly(plate, [np.round(outline_px).astype(np.int32)], 1)
        return not bool(np.any(self._near & plate.astype(bool)))

    def begin_teaching(self, outline_px: FloatArray) -> bool:
        """At a candidate taught pose (the tool plate's projected outline ``outline_px``):
        False if it comes near a look-alike; otherwise forget the taught shape, which the next
        `plate_contour` teaches from the blob under the outline."""
        if not self.clear_of(outline_px):
            return False
        self._shown, self.taught = outline_px, None
        return True

    def plate_contour(self, image: NDArray[np.uint8]) -> FloatArray | None:
        """The tool plate's contour in a sensor image: the largest dark blob without
        look-alikes; among them, the blob `match_shape` takes for the taught shape (taught on
        this image when none is yet: at the taught pose, in reset)."""
        if not self.fixed:
            return shape_contour(image)
        if self.taught is None:
            return self._teach(image)
        return self._pick(image)

    def _teach(self, image: NDArray[np.uint8]) -> FloatArray | None:
        """The blob under the tool plate's outline shown at the taught pose (pointed out by the
        operator, as in teach-by-showing) becomes the taught shape; returns its contour."""
        centre = self._shown.mean(axis=0)
        for contour in shape_contours(image):
            inside = cv2.pointPolygonTest(
                contour.astype(np.float32), (float(centre[0]), float(centre[1])), False
            )
            if inside > 0:
                self.taught = shape_signature(contour)
                return contour
        return None

    def _pick(self, image: NDArray[np.uint8]) -> FloatArray | None:
        """The contour that ``match_shape`` takes for the taught plate, None if none scores
        MIN_SCORE (the plate is hidden or merged with a look-alike)."""
        assert self.taught is not None
        contours = shape_contours(image, self._refined)
        index, score = match_shape(contours, self.taught)
        return contours[index] if index >= 0 and score >= MIN_SCORE else None
