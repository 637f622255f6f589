"""Planar free-form test shapes: outlines as rounded polygons and their plate meshes.

The test shape stands in for the thesis's Fig. 5.2: a smooth planar plate with three
concavities of clearly different depths. Each concavity is bridged by one bitangent whose
tangent points sit on small-radius rims, so they are well localised (thesis 4.2).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def rounded_polygon(vertices: FloatArray, radii: FloatArray, spacing: float) -> FloatArray:
    """Closed outline of a polygon whose corners are filleted with circular arcs.

    ``vertices`` (n, 2) counter-clockwise, ``radii`` (n,) fillet radius per corner (convex or
    concave), ``spacing`` the approximate distance between output points. Each fillet is the
    circle tangent to both edges at a corner; arcs are joined by straight segments, so the
    outline is smooth (G1). Returns (N, 2) points, counter-clockwise, without repeating the first.
    """
    v = np.asarray(vertices, dtype=float)
    r = np.asarray(radii, dtype=float)
    n = len(v)
    if v.shape != (n, 2) or r.shape != (n,) or n < 3:
        raise ValueError("vertices must be (n, 2) and radii (n,) with n >= 3")
    arcs: list[tuple[FloatArray, FloatArray]] = []  # (start, end) tangent points and samples
    pieces: list[FloatArray] = []
    for i in range(n):
        a, b, c = v[i - 1], v[i], v[(i + 1) % n]
        d_in = (b - a) / np.linalg.norm(b - a)
        d_out = (c - b) / np.linalg.norm(c - b)
        turn = np.arctan2(d_in[0] * d_out[1] - d_in[1] * d_out[0], d_in @ d_out)
        tan_len = r[i] * np.tan(abs(turn) / 2.0)
        if tan_len > 0.5 * min(np.linalg.norm(b - a), np.linalg.norm(c - b)) + 1e-9:
            raise ValueError(f"fillet radius {r[i]} too large for corner {i}")
        p0, p1 = b - d_in * tan_len, b + d_out * tan_len
        left = np.array([-d_in[1], d_in[0]])  # towards the centre for a left (convex) turn
        centre = p0 + np.sign(turn) * left * r[i]
        phi0 = np.arctan2(*(p0 - centre)[::-1])
        count = max(2, int(np.ceil(abs(turn) * r[i] / spacing)) + 1)
        phi = phi0 + np.linspace(0.0, turn, count)
        arc = centre + r[i] * np.column_stack([np.cos(phi), np.sin(phi)])
        arcs.append((p0, p1))
        pieces.append(arc)
    outline: list[FloatArray] = []
    for i in range(n):
        outline.append(pieces[i][:-1])
        start, end = arcs[i][1], arcs[(i + 1) % n][0]
        count = max(1, int(np.ceil(np.linalg.norm(end - start) / spacing)))
        outline.append(start + np.outer(np.arange(count) / count, end - start))
    return np.concatenate(outline)


def polar_vertices(spec: list[tuple[float, float, float]]) -> tuple[FloatArray, FloatArray]:
    """(angle_deg, radius, fillet) triples -> vertices (n, 2) and fillet radii (n,)."""
    a = np.deg2rad([s[0] for s in spec])
    rad = np.array([s[1] for s in spec])
    return np.column_stack([rad * np.cos(a), rad * np.sin(a)]), np.array([s[2] for s in spec])


def _indices_of(points: FloatArray, subset: NDArray[Any]) -> NDArray[np.intp]:
    """Indices, in order, of the rows of ``points`` that ``subset`` (float32 copies) holds:
    each row's own index when it is an exact copy (the first of equal rows), else the nearest
    row's. A lookup, not an (M, N) distance table: a PA10 env builds its plates' meshes at
    every construction."""
    first: dict[bytes, int] = {}
    for i, row in enumerate(points.astype(np.float32)):
        first.setdefault(row.tobytes(), i)
    rows = np.asarray(subset, dtype=np.float32)
    found = np.array([first.get(row.tobytes(), -1) for row in rows], dtype=np.intp)
    other = found < 0  # not copies of a row: the nearest rows
    found[other] = np.linalg.norm(points[None] - rows[other][:, None], axis=2).argmin(axis=1)
    return np.sort(found)


@dataclass(frozen=True)
class PlanarShape:
    """A planar plate: outline in its own (u, v) frame, in metres, counter-clockwise.

    The plate's frame has u to the right and v up as seen from the plate's front face; its
    normal points out of the front face.
    """

    name: str
    outline: FloatArray  # (N, 2) metres
    thickness: float

    def mesh(self, tolerance: float = 0.0) -> tuple[FloatArray, NDArray[np.int32]]:
        """Vertices (3-D, metres) and triangles of the extruded plate.

        With ``tolerance`` > 0 (metres) the outline is first thinned by Douglas-Peucker
        (``cv2.approxPolyDP``) to the fewest of its points that stay within that distance of
        it: a mesh for drawing, with far fewer triangles. The outline is star-shaped about its
        centroid (checked), so a fan triangulation of each face is valid; the front face is at
        +thickness/2 along the normal.
        """
        pts = self.outline
        if tolerance > 0.0:
            kept = cv2.approxPolyDP(pts.astype(np.float32)[:, None], tolerance, closed=True)
            pts = pts[_indices_of(pts, kept[:, 0])]
        centre = pts.mean(axis=0)
        ang = np.unwrap(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))
        if np.any(np.diff(ang) <= 0.0):
            raise ValueError(f"shape {self.name!r} is not star-shaped about its centroid")
        n = len(pts)
        h = self.thickness / 2.0
        ring = np.column_stack([pts, np.zeros(n)])
        verts = np.vstack([ring + [0, 0, h], ring - [0, 0, h], [[*centre, h], [*centre, -h]]])
        i = np.arange(n)
        j = (i + 1) % n
        front = np.column_stack([np.full(n, 2 * n), i, j])
        back = np.column_stack([np.full(n, 2 * n + 1), n + j, n + i])
        side1 = np.column_stack([i, n + i, n + j])
        side2 = np.column_stack([i, n + j, j])
        faces = np.vstack([front, back, side1, side2]).astype(np.int32)
        return verts, faces


@dataclass(frozen=True)
class Notch:
    """A concavity of `notched_shape`: centre angle and half-width (deg), the radius of its
    bottom and that corner's fillet (both as fractions of the rim radius)."""

    centre_deg: float
    half_width_deg: float
    depth_radius: float
    fillet: float


LOBE_AT = (0.375, 0.625)  # a lobe's two vertices, as fractions of the gap between notch centres
RIM_FILLET = 0.07  # the rims beside a notch, and the lobes' bulge (fractions of the rim radius)
LOBE_RADIUS, LOBE_FILLET = 1.16, 0.6


def notched_shape(
    name: str, notches: tuple[Notch, ...], scale: float = 0.12, spacing: float = 0.0005
) -> PlanarShape:
    """A plate with a notch per ``notches`` (counter-clockwise, 110-130 deg apart) on a
    rim of radius ``scale`` m, separated by lobes bulging to 1.16 x scale with large fillets;
    the rims beside each notch have a small fillet, so its tangent points are well localised
    (thesis 4.2). A lobe's vertices sit at 3/8 and 5/8 of the gap between notch centres."""
    s = scale
    spec: list[tuple[float, float, float]] = []
    for i, n in enumerate(notches):
        gap = (notches[(i + 1) % len(notches)].centre_deg - n.centre_deg) % 360.0
        spec += [
            (n.centre_deg - n.half_width_deg, 1.00 * s, RIM_FILLET * s),
            (n.centre_deg, n.depth_radius * s, n.fillet * s),
            (n.centre_deg + n.half_width_deg, 1.00 * s, RIM_FILLET * s),
            *(
                ((n.centre_deg + f * gap) % 360.0, LOBE_RADIUS * s, LOBE_FILLET * s)
                for f in LOBE_AT
            ),
        ]
    verts, radii = polar_vertices(spec)
    return PlanarShape(name, rounded_polygon(verts, radii, spacing), 0.006)


# The default plate: notch A (deepest) up, B (medium) lower-left, C (shallow) lower-right.
THREE_CONCAVITIES = (
    Notch(90.0, 16.0, 0.28, 0.06),
    Notch(210.0, 14.0, 0.58, 0.06),
    Notch(330.0, 12.0, 0.80, 0.05),
)
# Look-alikes (recognition among distractors): three notches too, laid out otherwise.
LOOK_ALIKES = {
    "mirrored": (  # the depths in the other cyclic order: the default plate's mirror image
        Notch(90.0, 16.0, 0.28, 0.06),
        Notch(210.0, 12.0, 0.80, 0.05),
        Notch(330.0, 14.0, 0.58, 0.06),
    ),
    "two_deep": (  # notch B as deep as A
        Notch(90.0, 16.0, 0.28, 0.06),
        Notch(210.0, 14.0, 0.28, 0.06),
        Notch(330.0, 12.0, 0.80, 0.05),
    ),
    "narrow_top": (  # notch A narrower
        Notch(90.0, 10.0, 0.28, 0.06),
        Notch(210.0, 14.0, 0.58, 0.06),
        Notch(330.0, 12.0, 0.80, 0.05),
    ),
    "two_medium": (  # notches B and C of the same, medium depth
        Notch(90.0, 16.0, 0.28, 0.06),
        Notch(210.0, 14.0, 0.45, 0.06),
        Notch(330.0, 12.0, 0.45, 0.05),
    ),
}


def three_concavity_shape(scale: float = 0.12, spacing: float = 0.0005) -> PlanarShape:
    """The default test shape: three lobes, three notches of depth about 0.7, 0.4 and 0.2 x scale.

    ``scale`` is the rim radius in metres (default 0.12 m: about 130 px across at the PA10's
    1.9 m viewing distance). Notches point up (deepest), lower-left and lower-right; the rims
    beside each notch have a 1.5 %-of-scale fillet, the lobes bulge with large radii.
    """
    return notched_shape("three_concavity", THREE_CONCAVITIES, scale, spacing)


def look_alike_shapes(count: int, scale: float = 0.12) -> tuple[PlanarShape, ...]:
    """``count`` (0-4) plates of the default one's size with three notches laid out otherwise
    (`LOOK_ALIKES`, in that order): distractors for recognition (thesis 4.3.2)."""
    if not 0 <= count <= len(LOOK_ALIKES):
        raise ValueError(f"count must be in 0..{len(LOOK_ALIKES)}, got {count}")
    names = list(LOOK_ALIKES)[:count]
    return tuple(notched_shape(f"look_alike_{n}", LOOK_ALIKES[n], scale) for n in names)


def disc_shape(radius: float, name: str = "disc", spacing: float = 0.0005) -> PlanarShape:
    """A round plate of ``radius`` metres (a point marker: its image centre is the feature)."""
    count = max(16, int(np.ceil(2 * np.pi * radius / spacing)))
    phi = np.linspace(0.0, 2 * np.pi, count, endpoint=False)
    return PlanarShape(name, radius * np.column_stack([np.cos(phi), np.sin(phi)]), 0.002)


def square_shape(side: float, corner: float, name: str = "square") -> PlanarShape:
    """A square plate of ``side`` metres with corners rounded to ``corner`` metres."""
    h = side / 2.0
    verts = np.array([[h, h], [-h, h], [-h, -h], [h, -h]])
    return PlanarShape(name, rounded_polygon(verts, np.full(4, corner), 0.002), 0.004)
