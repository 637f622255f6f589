"""Reference trajectories in the image and the linear interpolator of midway targets.

Thesis 5.1.2 and 5.2.3: the end-effector (or microgripper) pursues midway targets that a linear
interpolator moves along a square, circle or sine reference at v_mid = n_p * fps px/s (eq. 5.1).
The thesis gives neither the sizes nor n_p; the defaults below are documented choices that scale
with the image, so 640x480 (micro) references are twice the 320x240 (PA10) ones.

Pixel convention: OpenCV's (pixel (i, j) has its centre at x = i, y = j; x right, y down). The
image centre is ((width - 1) / 2, (height - 1) / 2). Directions are "as displayed" (y down).

Defaults (``size`` overrides the characteristic size):

- square: side 0.375*height (90 px at 320x240); starts at its top-left corner and runs
  counter-clockwise as displayed: down the left side, right along the bottom, up, left along
  the top. Vertices are the exact corners.
- circle: radius 0.1875*height (45 px); starts at its rightmost point and runs
  counter-clockwise as displayed (upwards first): (cx + r cos(theta), cy - r sin(theta)).
- sine: amplitude 0.125*height (30 px), one period of 0.5*width (160 px) along x; an open path
  from its left end (on the centre line) to the right, rising first: y = cy - A sin(...).

Curves are polylines with vertices about 0.25 px apart. :func:`polyline` makes a reference of
one's own from waypoints in px (closed when the first and last coincide); the envs take such
waypoints as ``trajectory=`` and follow them with the same interpolator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

REFERENCES: tuple[str, ...] = ("square", "circle", "sine")

_SPACING = 0.25  # px between the vertices of the curved references
_SQUARE_SIDE = 0.375  # x height
_CIRCLE_RADIUS = 0.1875  # x height
_SINE_AMPLITUDE = 0.125  # x height
_SINE_PERIOD = 0.5  # x width


@dataclass(frozen=True, eq=False)
class ReferencePath:
    """A polyline reference in image coordinates (px), traversed from ``points[0]``.

    ``points`` are the (N, 2) vertices; a closed path returns from the last vertex to the first
    (do not repeat it). Equality is identity (the vertices are an array); :meth:`to_dict` and
    :meth:`from_dict` are its JSON form.
    """

    name: str
    points: FloatArray
    closed: bool
    _cum: FloatArray = field(init=False, repr=False)  # arc length at each vertex (+ closing one)

    def __post_init__(self) -> None:
        p = np.array(self.points, dtype=np.float64)
        if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
            raise ValueError(f"points must have shape (N >= 2, 2), got {p.shape}")
        if not np.isfinite(p).all():
            raise ValueError("points must be finite")
        verts = np.vstack([p, p[:1]]) if self.closed else p
        seg = np.linalg.norm(np.diff(verts, axis=0), axis=1)
        if (seg <= 0.0).any():
            raise ValueError("consecutive points must be distinct (zero-length segment)")
        p.setflags(write=False)
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        cum.setflags(write=False)
        object.__setattr__(self, "points", p)
        object.__setattr__(self, "_cum", cum)

    def to_dict(self) -> dict[str, Any]:
        """The path as JSON-compatible values: ``{"name", "points" (N lists of 2), "closed"}``.
        A trajectory env takes this as ``trajectory=`` (what its ``spec.kwargs`` keep, so that
        ``env.spec.to_json()`` works); :meth:`from_dict` makes the path again."""
        return {"name": self.name, "points": self.points.tolist(), "closed": self.closed}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ReferencePath:
        """The path of a :meth:`to_dict` mapping; ValueError naming what is missing or wrong."""
        keys = {"name", "points", "closed"}
        if not isinstance(data, Mapping) or set(data) != keys:
            got = sorted(data) if isinstance(data, Mapping) else type(data).__name__
            raise ValueError(f"a reference's dict has the keys {sorted(keys)}, got {got}")
        if not isinstance(data["name"], str) or not isinstance(data["closed"], bool):
            raise ValueError("a reference's dict needs a str name and a bool closed")
        try:
            points = np.array(data["points"], dtype=np.float64)
        except (TypeError, ValueError):
            got = data["points"]
            raise ValueError(f"a reference's points must be (N, 2) numbers, got {got!r}") from None
        return cls(data["name"], points, data["closed"])

    @property
    def length(self) -> float:
        """Arc length of the polyline (px), including the closing segment of a closed path."""
        return float(self._cum[-1])

    def at(self, s: ArrayLike) -> FloatArray:
        """Point(s) (2,) or (M, 2) at arc length(s) ``s`` from the start, interpolated linearly.

        ``s`` wraps modulo :attr:`length` on a closed path and is clipped to [0, length] on an
        open one.
        """
        sa = np.asarray(s, dtype=np.float64)
        if not np.isfinite(sa).all():
            raise ValueError("arc length s must be finite")
        sa = np.mod(sa, self.length) if self.closed else np.clip(sa, 0.0, self.length)
        verts = np.vstack([self.points, self.points[:1]]) if self.closed else self.points
        x = np.interp(sa, self._cum, verts[:, 0])
        y = np.interp(sa, self._cum, verts[:, 1])
        return np.stack([x, y], axis=-1)

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the path (px)."""
        (x0, y0), (x1, y1) = self.points.min(axis=0), self.points.max(axis=0)
        return float(x0), float(y0), float(x1), float(y1)

    def _overshoot(self, width: int, height: int, margin: float) -> dict[str, float]:
        """Side -> px by which the path leaves [margin, size - 1 - margin] (only violated sides)."""
        x0, y0, x1, y1 = self.bounds()
        over = {
            "left": margin - x0,
            "top": margin - y0,
            "right": x1 - (width - 1 - margin),
            "bottom": y1 - (height - 1 - margin),
        }
        return {side: d for side, d in over.items() if d > 0.0}

    def fits(self, width: int, height: int, margin: float = 0.0) -> bool:
        """True if every point lies within ``margin`` px inside the pixel centres of a
        ``width`` x ``height`` image, i.e. in [margin, width - 1 - margin] x [margin, height - 1 -
        margin]."""
        return not self._overshoot(width, height, margin)


def reference_path(
    name: str,
    *,
    width: int = 320,
    height: int = 240,
    size: float | None = None,
    center: ArrayLike | None = None,
) -> ReferencePath:
    """The ``"square"``, ``"circle"`` or ``"sine"`` reference for a ``width`` x ``height`` image.

    Defaults (see the module table): centre = image centre ((width-1)/2, (height-1)/2); square
    side 0.375*height, circle radius 0.1875*height, sine amplitude 0.125*height over one period of
    0.5*width. ``size`` overrides the characteristic size: the side (square), the radius
    (circle) or the amplitude (sine; its period stays 0.5*width). Raises ValueError for an
    unknown name, a non-finite or non-positive size, or a path that leaves the image.
    """
    if name not in REFERENCES:
        raise ValueError(f"unknown reference {name!r}; expected one of {', '.join(REFERENCES)}")
    if width <= 0 or height <= 0:
        raise ValueError(f"width and height must be positive, got {width}x{height}")
    default = {"square": _SQUARE_SIDE, "circle": _CIRCLE_RADIUS, "sine": _SINE_AMPLITUDE}[name]
    a = default * height if size is None else float(size)
    if not (math.isfinite(a) and a > 0.0):
        raise ValueError(f"size must be finite and positive, got {size}")
    c = np.array([(width - 1) / 2.0, (height - 1) / 2.0] if center is None else center, float)
    if c.shape != (2,) or not np.isfinite(c).all():
        raise ValueError(f"center must be a finite (x, y) pair, got {center!r}")

    if name == "square":  # corners: top-left, bottom-left, bottom-right, top-right
        pts = c + 0.5 * a * np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [1.0, -1.0]])
    elif name == "circle":  # theta counter-clockwise as displayed: y = cy - r sin(theta)
        n = math.ceil(2.0 * math.pi * a / _SPACING)
        th = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
        pts = c + a * np.column_stack([np.cos(th), -np.sin(th)])
    else:  # sine: x from cx - P/2 to cx + P/2, y = cy - A sin(2 pi (x - x0) / P)
        period = _SINE_PERIOD * width
        n = math.ceil(period / _SPACING) + 1
        u = np.linspace(0.0, 1.0, n)
        pts = c + np.column_stack([(u - 0.5) * period, -a * np.sin(2.0 * math.pi * u)])
    path = ReferencePath(name, pts, closed=name != "sine")
    check_fits(path, width, height)
    return path


CLOSE_TOL_PX = 1e-6  # first and last waypoints this close coincide: the polyline is closed


def polyline(points: ArrayLike, *, name: str = "polyline") -> ReferencePath:
    """A reference through ``points``, (N, 2) waypoints in px, traversed from the first.

    The path is closed (it returns to its start and goes round) when the first and last
    waypoints coincide (within 1e-6 px), open otherwise (the target stops at the last one).
    Raises ValueError unless the waypoints are finite, of shape (N, 2) with at least 2 distinct
    points, and consecutive ones are distinct.
    """
    try:
        p = np.array(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"waypoints must be an (N, 2) array of numbers, got {points!r}") from None
    if p.ndim != 2 or p.shape[1] != 2 or len(p) < 2:
        raise ValueError(f"waypoints must have shape (N >= 2, 2), got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("waypoints must be finite (no NaN or infinity)")
    closed = bool(np.abs(p[0] - p[-1]).max() <= CLOSE_TOL_PX)
    if closed and len(p) < 3:
        raise ValueError("a closed polyline (first point = last) needs at least 3 waypoints")
    return ReferencePath(name, p[:-1] if closed else p, closed=closed)


def check_fits(path: ReferencePath, width: int, height: int, margin: float = 0.0) -> None:
    """Raise ValueError, naming the sides and the overshoot, unless ``path`` stays ``margin``
    px inside the pixel centres of a ``width`` x ``height`` image."""
    over = path._overshoot(width, height, margin)
    if over:
        sides = ", ".join(f"{side} by {d:.3g} px" for side, d in over.items())
        inside = f" (keeping {margin:g} px from its border)" if margin else ""
        raise ValueError(
            f"{path.name} reference does not fit in the {width}x{height} image{inside}: {sides}"
        )


class MidwayTargets:
    """Linear interpolator of midway targets (thesis 5.1.2, 5.2.3).

    Each :meth:`advance` (one camera frame) moves the target ``n_p`` px of arc length along
    ``path``, so the target speed is v_mid = n_p * fps px/s (eq. 5.1). The first target (after
    construction or :meth:`reset`) is the path's start. An open path's target stops at its end;
    a closed path's keeps going round. Deterministic.
    """

    def __init__(self, path: ReferencePath, n_p: float, fps: float) -> None:
        if not (math.isfinite(n_p) and n_p > 0.0):
            raise ValueError(f"n_p (px per frame) must be finite and positive, got {n_p}")
        if not (math.isfinite(fps) and fps > 0.0):
            raise ValueError(f"fps (frames per second) must be finite and positive, got {fps}")
        self.path = path
        self.n_p = float(n_p)
        self.fps = float(fps)
        self.frame = 0  # advances since reset

    @property
    def speed_px_s(self) -> float:
        """v_mid = n_p * fps, the target speed along the path in px/s (eq. 5.1)."""
        return self.n_p * self.fps

    @property
    def frames_per_lap(self) -> int:
        """Advances needed to cover the whole path once: ceil(length / n_p)."""
        return max(1, math.ceil(self.path.length / self.n_p - 1e-9))

    @property
    def done(self) -> bool:
        """True once the target has covered the path once (one lap, or reached the open end)."""
        return self.frame >= self.frames_per_lap

    def _arc(self, frame: ArrayLike) -> FloatArray:
        s = np.asarray(frame, dtype=np.float64) * self.n_p
        return np.mod(s, self.path.length) if self.path.closed else np.minimum(s, self.path.length)

    @property
    def position(self) -> float:
        """Arc length (px) of the current target from the start: in [0, length) on a closed
        path, [0, length] on an open one."""
        return float(self._arc(self.frame))

    @property
    def current(self) -> FloatArray:
        """The current midway target (x, y) in px."""
        return self.path.at(self.position)

    def advance(self) -> FloatArray:
        """Move the target n_p px along the path and return it (2,)."""
        self.frame += 1
        return self.current

    def preview(self, n: int) -> FloatArray:
        """The next ``n`` targets (n, 2), as ``n`` calls of :meth:`advance` would return them,
        without advancing."""
        if n < 0:
            raise ValueError(f"n must be >= 0, got {n}")
        return self.path.at(self._arc(self.frame + np.arange(1, n + 1))).reshape(n, 2)

    def reset(self) -> None:
        """Back to the start of the path."""
        self.frame = 0
