"""The cameras' projection Jacobians (uvs_gym.sim.camera) against central differences."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from uvs_gym.sim.camera import MicroscopeCamera, PinholeCamera

RTOL = 1e-6  # of the Jacobian's largest entry: a swapped or mis-signed term is 1e-2 or more


def _central(project: Callable[[np.ndarray], np.ndarray], p: np.ndarray, h: float) -> np.ndarray:
    """d project(p) / d p (2, 3) by central differences of step ``h``."""
    cols = [(project(p + h * d) - project(p - h * d)) / (2 * h) for d in np.eye(3)]
    return np.column_stack(cols)


def _check(
    jacobian: np.ndarray, project: Callable[[np.ndarray], np.ndarray], p: np.ndarray, h: float
) -> None:
    """``jacobian`` matches central differences to RTOL of its scale, the differences at
    ``h`` and ``2 h`` agreeing to 1e-2 RTOL (their own error is far below the tolerance)."""
    fd, fd2 = _central(project, p, h), _central(project, p, 2 * h)
    scale = float(np.abs(fd).max())
    assert float(np.abs(fd2 - fd).max()) < 1e-2 * RTOL * scale  # the reference has converged
    np.testing.assert_allclose(jacobian, fd, rtol=RTOL, atol=RTOL * scale)


@pytest.mark.parametrize("seed", range(6))
def test_the_pinhole_projection_jacobian_matches_central_differences(seed: int) -> None:
    """Random camera poses (fx != fy) and points 0.5-3 m deep anywhere in the view (eq.
    3.10, 3.16): every entry of d(pixel)/d(world point) within 1e-6 of its scale. The step
    is 1e-5 of the depth: truncation (h^2 / Z^2) and rounding (1e-16 px / h) both below
    1e-9 of the scale."""
    rng = np.random.default_rng(seed)
    K = np.array([[900.0, 0.0, 320.0], [0.0, 950.0, 240.0], [0.0, 0.0, 1.0]])
    R = Rotation.random(random_state=rng).as_matrix()
    camera = PinholeCamera(K=K, R=R, t=rng.normal(0.0, 1.0, 3), width=640, height=480)
    project = lambda p: camera.project(p[None])[0]  # noqa: E731
    for _ in range(5):
        z = rng.uniform(0.5, 3.0)
        p_cam = np.array([*(z * rng.uniform(-0.6, 0.6, 2)), z])
        p = R.T @ (p_cam - camera.t)  # the world point seen there
        _check(camera.projection_jacobian(p), project, p, 1e-5 * z)


@pytest.mark.parametrize("seed", range(3))
def test_the_microscope_projection_jacobian_matches_central_differences(seed: int) -> None:
    """Random zoom and stage angle, points within the field: the constant Jacobian is the
    projection's derivative (1e6 px/m at 1X, rounding 1e-16 px / 1e-7 m far below 1e-6)."""
    rng = np.random.default_rng(seed)
    camera = MicroscopeCamera()
    camera.zoom, camera.angle = rng.uniform(0.75, 11.25), rng.uniform(-np.pi, np.pi)
    project = lambda p: camera.project(p[None])[0]  # noqa: E731
    for p in rng.uniform(-1e-4, 1e-4, (5, 3)):
        _check(camera.projection_jacobian(p), project, p, 1e-7)
