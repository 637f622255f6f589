"""Pinhole camera model and point-feature image Jacobian (thesis 3.1.1, eq. 3.6-3.24).

Pixel convention (whole project, OpenCV's): pixel (i, j) has its centre at x = i, y = j,
x to the right, y down.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]


def _as_finite(a: ArrayLike, name: str, shape: tuple[int | None, ...]) -> FloatArray:
    """`a` as a float64 array of the given shape (None = any size) with finite entries."""
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != len(shape) or any(
        s is not None and s != d for s, d in zip(shape, arr.shape, strict=True)
    ):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr


def _check_intrinsics(K: ArrayLike) -> FloatArray:
    k = _as_finite(K, "K", (3, 3))
    if k[2, 0] != 0.0 or k[2, 1] != 0.0 or abs(k[2, 2] - 1.0) > 1e-12 or k[1, 0] != 0.0:
        raise ValueError("K must be upper triangular with last row (0, 0, 1)")
    if k[0, 0] <= 0.0 or k[1, 1] <= 0.0:
        raise ValueError("K must have positive focal lengths fx = K[0, 0], fy = K[1, 1]")
    return k


def skew(v: ArrayLike) -> FloatArray:
    """Skew-symmetric matrix [v]x with [v]x w = v x w (eq. 3.8)."""
    x, y, z = _as_finite(v, "v", (3,))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def project_points(points_cam: ArrayLike, K: ArrayLike) -> FloatArray:
    """Pixel coordinates (N, 2) of camera-frame points (N, 3): x = X/Z (eq. 3.10), xp = fx x + xc
    (eq. 3.16; the full K, skew included, is applied)."""
    p = _as_finite(points_cam, "points_cam", (None, 3))
    k = _check_intrinsics(K)
    if (p[:, 2] <= 0.0).any():
        raise ValueError("points_cam must have positive depth Z (in front of the camera)")
    uvw = p @ k.T
    return uvw[:, :2] / uvw[:, 2:3]


def point_interaction_matrix(points_px: ArrayLike, depths: ArrayLike, K: ArrayLike) -> FloatArray:
    """Stacked pixel image Jacobian J_I (2N, 6) of N point features (eq. 3.19, 3.24).

    Thesis convention: a fixed camera observes points moving with the velocity screw
    r_dot = (V, Omega) expressed in the camera frame, P_dot = V + Omega x P (eq. 3.6), so that
    s_dot = J_I r_dot with s = (xp1, yp1, xp2, yp2, ...). Per point, with x = (xp - xc)/fx and
    y = (yp - yc)/fy (eq. 3.15), the normalized rows of eq. 3.14 are

        [1/Z, 0, -x/Z, -x y, 1 + x^2, -y]
        [0, 1/Z, -y/Z, -(1 + y^2), x y, x]

    scaled by fx and fy (eq. 3.18). This is minus the camera-motion interaction matrix of
    Chaumette and Hutchinson.
    """
    uv = _as_finite(points_px, "points_px", (None, 2))
    z = _as_finite(depths, "depths", (uv.shape[0],))
    k = _check_intrinsics(K)
    if np.any(z <= 0.0):
        raise ValueError("depths must be positive")
    homog = np.column_stack([uv, np.ones(len(uv))])
    x, y = np.linalg.solve(k, homog.T)[:2]  # eq. 3.15 (exact inverse of K, skew included)
    zero = np.zeros_like(x)
    L = np.stack(  # (N, 2, 6), eq. 3.14
        [
            np.stack([1 / z, zero, -x / z, -x * y, 1 + x**2, -y], axis=-1),
            np.stack([zero, 1 / z, -y / z, -(1 + y**2), x * y, x], axis=-1),
        ],
        axis=1,
    )
    J = np.einsum("ab,nbc->nac", k[:2, :2], L)  # eq. 3.18-3.19
    return J.reshape(-1, 6)  # eq. 3.24


def velocity_transform(R: ArrayLike, t: ArrayLike) -> FloatArray:
    """Robot-to-camera screw transform T (6, 6) of eq. 3.22: V_c = T V_R (eq. 3.21).

    T = [[R, [t]x R], [0, R]] for the frame change p_cam = R p + t; screws are (V, Omega) with
    point velocities p_dot = V + Omega x p in their own frame.
    """
    r = _as_finite(R, "R", (3, 3))
    tt = _as_finite(t, "t", (3,))
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) <= 0.0:
        raise ValueError("R must be a rotation matrix")
    T = np.zeros((6, 6))
    T[:3, :3] = r
    T[:3, 3:] = skew(tt) @ r
    T[3:, 3:] = r
    return T
