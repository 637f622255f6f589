"""Pure NumPy/OpenCV vision: camera models, bitangents, invariants, shape recognition, window
tracking (no MuJoCo here)."""

from uvs_gym.vision.bitangents import (
    bitangents,
    midpoints,
    shape_contour,
    shape_contours,
    shape_features,
    subpixel_contour,
)
from uvs_gym.vision.camera import (
    point_interaction_matrix,
    project_points,
    skew,
    velocity_transform,
)
from uvs_gym.vision.correspondence import (
    canonical_mismatch,
    cyclic_mismatches,
    order_by_canonical_frame,
)
from uvs_gym.vision.invariants import canonical_homography, cross_ratio
from uvs_gym.vision.overlay import draw_features
from uvs_gym.vision.recognition import (
    ShapeSignature,
    match_shape,
    shape_signature,
    signature_distance,
)
from uvs_gym.vision.tracking import WindowTracker

__all__ = [
    "ShapeSignature",
    "WindowTracker",
    "bitangents",
    "canonical_homography",
    "canonical_mismatch",
    "cross_ratio",
    "cyclic_mismatches",
    "draw_features",
    "match_shape",
    "midpoints",
    "order_by_canonical_frame",
    "point_interaction_matrix",
    "project_points",
    "shape_contour",
    "shape_contours",
    "shape_features",
    "shape_signature",
    "signature_distance",
    "skew",
    "subpixel_contour",
    "velocity_transform",
]
