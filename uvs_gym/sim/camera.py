"""Camera sensors in MuJoCo: a pinhole (eye-to-hand) camera with exact intrinsics, and an
orthographic microscope camera with zoom.

Pixel convention (shared with ``uvs_gym.vision``): OpenCV's, pixel (i, j) has its centre at
x = i, y = j, x right, y down. MuJoCo's rasteriser puts the optical axis at the centre of the
image, x = (W - 1) / 2 in that convention, so the camera's ``principal_pixel`` offset is set
to move it onto (cx, cy). A test checks that projection and rendering agree within 0.5 px.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.sim.gl import new_renderer
from uvs_gym.vision import project_points

FloatArray = NDArray[np.float64]

# MuJoCo cameras look along -z with y up; OpenCV cameras along +z with y down.
_CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class PinholeCamera:
    """A fixed pinhole camera: ``p_cam = R p_world + t`` (OpenCV camera axes), intrinsics K."""

    K: FloatArray
    R: FloatArray
    t: FloatArray
    width: int
    height: int
    name: str = "sensor"

    def __post_init__(self) -> None:
        project_points(np.array([[0.0, 0.0, 1.0]]), self.K)  # validates K
        if not np.allclose(self.R @ self.R.T, np.eye(3)) or np.linalg.det(self.R) <= 0:
            raise ValueError("R must be a rotation matrix")

    @property
    def position(self) -> FloatArray:
        """Optical centre in the world frame, -R^T t."""
        return -self.R.T @ self.t

    def to_camera(self, points_world: FloatArray) -> FloatArray:
        """World points (N, 3) -> camera-frame points (N, 3)."""
        return points_world @ self.R.T + self.t

    def project(self, points_world: FloatArray) -> FloatArray:
        """World points (N, 3) -> pixels (N, 2) through the true camera (eq. 3.10, 3.16).

        Unchecked (it runs every frame on points the simulation made); the checked,
        general form is ``uvs_gym.vision.project_points``."""
        uvw = self.to_camera(points_world) @ self.K.T
        return uvw[:, :2] / uvw[:, 2:]

    def projection_jacobian(self, point_world: FloatArray) -> FloatArray:
        """d(pixel)/d(world point), (2, 3), of the pinhole projection at one point."""
        X, Y, Z = self.to_camera(point_world[None])[0]
        fx, fy = self.K[0, 0], self.K[1, 1]
        d_cam = np.array([[fx / Z, 0.0, -fx * X / Z**2], [0.0, fy / Z, -fy * Y / Z**2]])
        return d_cam @ self.R

    def add_to(self, spec: mujoco.MjSpec) -> None:
        """Add this camera to a model spec, with sensor size, focal and principal in pixels."""
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (self.R.T @ _CV_FROM_MJ).ravel())  # MuJoCo camera -> world
        cam = spec.worldbody.add_camera(name=self.name, pos=self.position, quat=quat)
        cam.resolution = [self.width, self.height]
        cam.sensor_size = [
            self.width * 1e-3,
            self.height * 1e-3,
        ]  # 1 mm "pixels"; only ratios count
        cam.focal_pixel = [self.K[0, 0], self.K[1, 1]]
        cam.principal_pixel = [
            (self.width - 1) / 2.0 - self.K[0, 2],
            (self.height - 1) / 2.0 - self.K[1, 2],
        ]

    def in_image(self, pixels: FloatArray, margin: float = 0.0) -> bool:
        """True when every pixel lies inside the image, ``margin`` px away from its border."""
        return inside_image(pixels, self.width, self.height, margin)


def inside_image(pixels: FloatArray, width: int, height: int, margin: float = 0.0) -> bool:
    """True when every pixel (N, 2) lies inside a width x height image, ``margin`` px in."""
    if len(pixels) == 1:  # one point (the hot path of the point tasks): no reductions
        low = high = pixels[0].tolist()
    else:
        low, high = pixels.min(axis=0).tolist(), pixels.max(axis=0).tolist()
    return bool(
        low[0] >= margin - 0.5
        and low[1] >= margin - 0.5
        and high[0] <= width - 0.5 - margin
        and high[1] <= height - 0.5 - margin
    )


PIXEL_SIZE_1X = 6.18e-6  # m per pixel at zoom 1X (thesis 5.2: 4 x 3 mm field at 640x480)
ZOOM_RANGE = (0.75, 11.25)  # Nikon SMZ1500


class MicroscopeCamera:
    """A microscope camera looking down the world -z axis with orthographic projection.

    Weak perspective (thesis 5.2): a world point p maps to ``c + (R p)[:2] / pixel_size`` with
    pixel_size = 6.18 um / zoom (1.55 um at 4X) and c the image centre; ``R`` rotates the stage
    frame into the camera frame (OpenCV axes: x right, y down, z along the optical axis) by
    ``angle`` about the optical axis. ``zoom`` and ``angle`` may change between frames;
    :meth:`apply` writes them into the model for rendering.
    """

    def __init__(
        self, width: int = 640, height: int = 480, name: str = "microscope", height_m: float = 0.005
    ) -> None:
        self.width, self.height, self.name = width, height, name
        self.height_m = height_m  # camera above the stage origin (orthographic: only clipping)
        self.principal = np.array([(width - 1) / 2.0, (height - 1) / 2.0])
        self.zoom = 1.0
        self.angle = 0.0
        self._cached: tuple[float, float, FloatArray] | None = None  # (zoom, angle, R[:2] / px)

    @staticmethod
    def check_zoom(zoom: float, name: str = "zoom") -> float:
        """``zoom`` as a float, ValueError unless it is in the microscope's range (the envs
        check first that it is a number)."""
        low, high = ZOOM_RANGE
        if not low <= zoom <= high:
            raise ValueError(f"{name}={zoom!r} is outside the microscope's range {low}-{high}X")
        return float(zoom)

    @property
    def pixel_size(self) -> float:
        """Metres per pixel on the object plane at the current zoom."""
        return PIXEL_SIZE_1X / self.zoom

    @property
    def R(self) -> FloatArray:
        """World (stage) frame -> camera frame rotation, OpenCV axes, camera looking down."""
        c, s = np.cos(self.angle), np.sin(self.angle)
        return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])

    @property
    def K(self) -> FloatArray:
        """The affine camera's intrinsics: 1 / pixel_size px per metre, principal point c."""
        f = 1.0 / self.pixel_size
        return np.array([[f, 0.0, self.principal[0]], [0.0, f, self.principal[1]], [0, 0, 1.0]])

    def _matrix(self) -> FloatArray:
        """``R[:2] / pixel_size``, recomputed only when the zoom or the angle changed."""
        if self._cached is None or self._cached[:2] != (self.zoom, self.angle):
            self._cached = (self.zoom, self.angle, self.R[:2] / self.pixel_size)
        return self._cached[2]

    def project(self, points_world: FloatArray) -> FloatArray:
        """World points (N, 3) -> pixels (N, 2), orthographic (weak perspective)."""
        return self.principal + points_world @ self._matrix().T

    def projection_jacobian(self, point_world: FloatArray) -> FloatArray:
        """d(pixel)/d(world point), (2, 3): constant for an orthographic camera."""
        return self._matrix().copy()

    def in_image(self, pixels: FloatArray, margin: float = 0.0) -> bool:
        return inside_image(pixels, self.width, self.height, margin)

    def _quat(self) -> FloatArray:
        quat = np.zeros(4)
        mujoco.mju_mat2Quat(quat, (self.R.T @ _CV_FROM_MJ).ravel())  # MuJoCo camera -> world
        return quat

    def add_to(self, spec: mujoco.MjSpec) -> None:
        """Add the camera (orthographic; fovy is then the view height in metres)."""
        cam = spec.worldbody.add_camera(
            name=self.name, pos=[0.0, 0.0, self.height_m], quat=self._quat()
        )
        cam.proj = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
        cam.fovy = self.height * self.pixel_size
        cam.resolution = [self.width, self.height]

    def apply(self, model: mujoco.MjModel) -> None:
        """Write the current zoom and angle into ``model`` (the renderer reads them there)."""
        cam = model.camera(self.name).id
        model.cam_fovy[cam] = self.height * self.pixel_size
        model.cam_quat[cam] = self._quat()


class CameraRenderer:
    """Renders one named camera of a model (RGB or depth), created lazily and closable."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int, height: int) -> None:
        self._model = model
        self._camera = camera
        self._size = (height, width)
        self._renderer: mujoco.Renderer | None = None
        self._depth: mujoco.Renderer | None = None

    def rgb(self, data: mujoco.MjData) -> NDArray[np.uint8]:
        """The camera image, (H, W, 3) uint8, of ``data`` whose kinematics are current."""
        if self._renderer is None:
            self._renderer = new_renderer(self._model, *self._size)
        mujoco.mj_camlight(self._model, data)  # camera and light poses (zero after a reset)
        self._renderer.update_scene(data, self._camera)
        return self._renderer.render()

    def depth(self, data: mujoco.MjData) -> NDArray[np.float32]:
        """Depth along the optical axis in metres, (H, W) float32."""
        if self._depth is None:
            self._depth = new_renderer(self._model, *self._size)
            self._depth.enable_depth_rendering()
        mujoco.mj_camlight(self._model, data)
        self._depth.update_scene(data, self._camera)
        return self._depth.render()

    def close(self) -> None:
        for r in (self._renderer, self._depth):
            if r is not None:
                r.close()
        self._renderer = self._depth = None
