"""Camera sensors in MuJoCo: a pinhole (eye-to-hand) camera with exact intrinsics, and an
orthographic microscope camera with zoom.

Pixel convention (shared with ``uvs_gym.vision``): OpenCV's, pixel (i, j) has its centre at
x = i, y = j, x right, y down. MuJoCo's rasteriser puts the optical axis at the centre of the
image, x = (W - 1) / 2 in that convention, so the camera's ``principal_pixel`` offset is set
to move it onto (cx, cy). A test checks that projection and rendering agree within 0.5 px.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import cv2
import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.sim.gl import new_renderer
from uvs_gym.vision import project_points

FloatArray = NDArray[np.float64]

# MuJoCo cameras look along -z with y up; OpenCV cameras along +z with y down.
_CV_FROM_MJ = np.diag([1.0, -1.0, -1.0])


def _mujoco_camera_quat(R: FloatArray) -> FloatArray:
    """The quaternion of a MuJoCo camera whose OpenCV axes are ``R`` (world -> camera)."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (R.T @ _CV_FROM_MJ).ravel())
    return quat


@dataclass(frozen=True)
class PinholeCamera:
    """A fixed pinhole camera: ``p_cam = R p_world + t`` (OpenCV camera axes), intrinsics K."""

    K: FloatArray
    R: FloatArray
    t: FloatArray
    width: int
    height: int
    name: str = "sensor"
    psf_px: float = 0.0  # no optical blur: the renderer's 4x multisampling smooths the edges

    def __post_init__(self) -> None:
        project_points(np.array([[0.0, 0.0, 1.0]]), self.K)  # validates K
        if self.K[0, 1] != 0.0:
            raise ValueError(f"K must have zero skew (K[0, 1] = {self.K[0, 1]}): MuJoCo draws none")
        cx, cy = self.K[0, 2], self.K[1, 2]
        if not (0.0 <= cx <= self.width - 1 and 0.0 <= cy <= self.height - 1):
            raise ValueError(
                f"K's principal point ({cx:g}, {cy:g}) lies outside the "
                f"{self.width}x{self.height} image"
            )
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

    @property
    def quat(self) -> FloatArray:
        """The MuJoCo camera frame's orientation in the world frame (a quaternion)."""
        return _mujoco_camera_quat(self.R)

    def backproject(self, pixels: FloatArray, through: FloatArray) -> FloatArray:
        """The world points (N, 3) imaged at ``pixels`` (N, 2) at the depth of the world point
        ``through``."""
        depth = self.R[2] @ through + self.t[2]
        rays = [np.linalg.solve(self.K, [*pixel, 1.0]) * depth for pixel in pixels]
        return np.array([self.R.T @ (ray - self.t) for ray in rays]).reshape(-1, 3)

    def add_to(self, spec: mujoco.MjSpec) -> None:
        """Add this camera to a model spec, with sensor size, focal and principal in pixels."""
        cam = spec.worldbody.add_camera(name=self.name, pos=self.position, quat=self.quat)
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

    def bumped(self, rotation_deg: float, shift_m: float) -> PinholeCamera:
        """This camera turned by ``rotation_deg`` about its optical axis (from its x axis
        towards its y axis) and shifted by ``shift_m`` along its x axis: with Rz that turn in
        the camera frame, ``R' = Rz^T R`` and ``t' = Rz^T (t - (shift_m, 0, 0))``."""
        a = np.deg2rad(rotation_deg)
        rz = np.array([[np.cos(a), -np.sin(a), 0.0], [np.sin(a), np.cos(a), 0.0], [0, 0, 1.0]])
        return replace(self, R=rz.T @ self.R, t=rz.T @ (self.t - [shift_m, 0.0, 0.0]))

    def apply(self, model: mujoco.MjModel) -> None:
        """Write this camera's pose into ``model`` (the renderer reads it there)."""
        cam = model.camera(self.name).id
        model.cam_pos[cam] = self.position
        model.cam_quat[cam] = self.quat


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


MICROSCOPE_PSF_PX = 0.8  # sigma of the microscope's point-spread function, px
PIXEL_SIZE_1X = 6.18e-6  # m per pixel at zoom 1X (thesis 5.2: 4 x 3 mm field at 640x480)
ZOOM_RANGE = (0.75, 11.25)  # Nikon SMZ1500


class MicroscopeCamera:
    """A microscope camera looking down the world -z axis with orthographic projection.

    Weak perspective (thesis 5.2): a world point p maps to ``c + (R p)[:2] / pixel_size`` with
    pixel_size = 6.18 um / zoom (1.55 um at 4X) and c the image centre; ``R`` rotates the stage
    frame into the camera frame (OpenCV axes: x right, y down, z along the optical axis) by
    ``angle`` about the optical axis. ``zoom`` and ``angle`` may change between frames;
    :meth:`apply` writes them into the model for rendering.

    The optics blur the image with a Gaussian point-spread function of ``psf_px`` (sigma,
    pixels; 0.8 px is 5 um on the object at 1X): the scene is drawn without multisampling and
    the blur gives the edges the grey levels the window tracker refines to sub-pixel.
    """

    psf_px = MICROSCOPE_PSF_PX

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        name: str = "microscope",
        height_m: float = 0.005,
        pixel_size_1x: float = PIXEL_SIZE_1X,
    ) -> None:
        self.width, self.height, self.name = width, height, name
        self.height_m = height_m  # camera above the stage origin (orthographic: only clipping)
        self.pixel_size_1x = pixel_size_1x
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
        return self.pixel_size_1x / self.zoom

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
        return _mujoco_camera_quat(self.R)

    def backproject(self, pixels: FloatArray, through: FloatArray) -> FloatArray:
        """The world points (N, 3) imaged at ``pixels`` (N, 2) on the plane through the world
        point ``through`` square to the optical axis (orthographic: depth only clips)."""
        xy = (pixels - self.principal) * self.pixel_size
        depth = self.R[2] @ through
        return np.column_stack([xy, np.full(len(xy), depth)]) @ self.R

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


MARKER_RGBA = np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32)
MARKER_VIEW_FRACTION = 0.03  # a marker's radius over half the view's height at its depth


FIELD_RGBA = np.array([0.25, 0.55, 1.0, 0.22], dtype=np.float32)  # a field's patch
FIELD_EDGE_RGBA = np.array([0.1, 0.35, 0.95, 1.0], dtype=np.float32)  # and its outline
FIELD_RAY_RGBA = np.array([0.1, 0.35, 0.95, 0.45], dtype=np.float32)  # up to the camera
FIELD_LINE_PX = 2.5  # the outline's width in the view, px (the rays': half)
_CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])


class CameraRenderer:
    """Renders one named camera of a model (RGB or depth), created lazily and closable.

    ``groups``: the geom groups drawn (MuJoCo's default, 0-2, when None); ``rgb`` can add
    marker spheres (drawn, not simulated) at world points. ``psf_px`` > 0 blurs the RGB image
    with a Gaussian of that sigma (the camera optics' point-spread function). ``skybox=False``
    does not draw the sky (for a camera whose view a wall fills: the software rasteriser would
    still fill every pixel with it).

    ``view=True`` makes it a third-person view of the set-up: the lights the model keeps
    inactive (no other camera sees them) replace the headlight, where the model has any, and
    the field of every other orthographic camera (the microscope's) is drawn where it meets
    the world's z = 0 plane (the stage's focal plane), as a tinted patch with its outline.
    Both are drawn, not simulated, and follow the cameras' current zoom and angle.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str,
        width: int,
        height: int,
        groups: tuple[int, ...] | None = None,
        psf_px: float = 0.0,
        skybox: bool = True,
        view: bool = False,
    ) -> None:
        self._model = model
        self._camera = camera
        self._size = (height, width)
        self._psf_px = psf_px
        self._skybox = skybox
        self._view_lights = np.flatnonzero(model.light_active == 0) if view else np.zeros(0, int)
        ortho = mujoco.mjtProjection.mjPROJ_ORTHOGRAPHIC
        self._fields = [
            c
            for c in range(model.ncam)
            if view and model.cam_projection[c] == ortho and model.camera(c).name != camera
        ]
        self._renderer: mujoco.Renderer | None = None
        self._depth: mujoco.Renderer | None = None
        self._option = mujoco.MjvOption()
        if groups is not None:
            shown = [int(g in groups) for g in range(len(self._option.geomgroup))]
            self._option.geomgroup[:] = shown

    def _update(self, renderer: mujoco.Renderer, data: mujoco.MjData) -> None:
        mujoco.mj_camlight(self._model, data)  # camera and light poses (zero after a reset)
        renderer.update_scene(data, self._camera, scene_option=self._option)
        if len(self._view_lights):
            self._light(renderer.scene, data)
        for cam in self._fields:
            self._add_field(renderer.scene, data, cam)

    def _light(self, scene: mujoco.MjvScene, data: mujoco.MjData) -> None:
        """The model's inactive lights in place of the headlight (``view``)."""
        m = self._model
        scene.nlight = 0
        for i in self._view_lights[: len(scene.lights)]:
            light = scene.lights[scene.nlight]
            light.pos, light.dir = data.light_xpos[i], data.light_xdir[i]
            light.type, light.texid = m.light_type[i], m.light_texid[i]
            light.ambient, light.diffuse = m.light_ambient[i], m.light_diffuse[i]
            light.specular, light.attenuation = m.light_specular[i], m.light_attenuation[i]
            light.cutoff, light.exponent = m.light_cutoff[i], m.light_exponent[i]
            light.intensity, light.range = m.light_intensity[i], m.light_range[i]
            light.bulbradius, light.headlight, light.castshadow = m.light_bulbradius[i], 0, 0
            scene.nlight += 1

    def _add_field(self, scene: mujoco.MjvScene, data: mujoco.MjData, cam: int) -> None:
        """Orthographic camera ``cam``'s field on the z = 0 plane: a patch, its four edges
        and lines from its corners up to the camera."""
        m = self._model
        axes = data.cam_xmat[cam].reshape(3, 3)  # columns: the camera's x, y, z in the world
        if abs(axes[2, 2]) < 1e-9 or scene.ngeom + 9 > scene.maxgeom:
            return  # a camera looking along the plane has no field on it
        half_h = 0.5 * float(m.cam_fovy[cam])  # orthographic: fovy is the view's height (m)
        width, height = m.cam_resolution[cam]
        half_w = half_h * (width / height if height > 0 else 1.0)
        eye = data.cam_xpos[cam]
        depth = eye[2] / axes[2, 2]
        centre = eye - axes[:, 2] * depth  # along the optical axis down to z = 0
        offsets = [axes[:, 0] * a + axes[:, 1] * b for a, b in _CORNERS * (half_w, half_h)]
        corners = [centre + offset for offset in offsets]
        self._add_geom(scene, mujoco.mjtGeom.mjGEOM_BOX, [half_w, half_h, 0.0], centre, axes)
        # lines FIELD_LINE_PX wide in this view whatever the zoom: the size of a view pixel
        # on the field, from the view camera's distance and field of view
        view = self._model.camera(self._camera)
        distance = float(np.linalg.norm(data.cam_xpos[view.id] - centre))
        pixel = 2.0 * distance * np.tan(np.deg2rad(view.fovy[0]) / 2.0) / self._size[0]
        radius = 0.5 * FIELD_LINE_PX * pixel
        for a, b in zip(corners, corners[1:] + corners[:1], strict=True):
            self._add_line(scene, a, b, radius, FIELD_EDGE_RGBA)
        for corner in corners:
            self._add_line(scene, corner, eye, 0.5 * radius, FIELD_RAY_RGBA)

    @staticmethod
    def _add_geom(
        scene: mujoco.MjvScene, kind: int, size: list[float], pos: FloatArray, mat: FloatArray
    ) -> None:
        mujoco.mjv_initGeom(
            scene.geoms[scene.ngeom], kind, np.array(size), pos, mat.ravel(), FIELD_RGBA
        )
        scene.ngeom += 1

    @staticmethod
    def _add_line(
        scene: mujoco.MjvScene, a: FloatArray, b: FloatArray, radius: float, rgba: NDArray[Any]
    ) -> None:
        geom = scene.geoms[scene.ngeom]
        mujoco.mjv_initGeom(
            geom, mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), np.zeros(3), np.eye(3).ravel(), rgba
        )
        mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_CAPSULE, radius, a, b)
        scene.ngeom += 1

    def rgb(self, data: mujoco.MjData, markers: FloatArray | None = None) -> NDArray[np.uint8]:
        """The camera image, (H, W, 3) uint8, of ``data`` whose kinematics are current, with
        a red sphere at each of the world points ``markers`` (N, 3)."""
        if self._renderer is None:
            self._renderer = new_renderer(self._model, *self._size)
            self._renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = self._skybox
        self._update(self._renderer, data)
        if markers is not None:
            self._add_markers(self._renderer.scene, data, markers)
        image = self._renderer.render()
        if self._psf_px > 0.0:
            cv2.GaussianBlur(image, (0, 0), self._psf_px, dst=image)
        return image

    def _add_markers(self, scene: mujoco.MjvScene, data: mujoco.MjData, points: FloatArray) -> None:
        """Spheres the same size in the image wherever they are (perspective cameras)."""
        cam = self._model.camera(self._camera)
        eye = data.cam_xpos[cam.id]
        half_height = np.tan(np.deg2rad(cam.fovy[0]) / 2.0)
        for p in np.asarray(points, dtype=np.float64).reshape(-1, 3):
            if scene.ngeom >= scene.maxgeom:
                break
            radius = MARKER_VIEW_FRACTION * half_height * float(np.linalg.norm(p - eye))
            mujoco.mjv_initGeom(
                scene.geoms[scene.ngeom],
                mujoco.mjtGeom.mjGEOM_SPHERE,
                np.array([radius, 0.0, 0.0]),
                p,
                np.eye(3).ravel(),
                MARKER_RGBA,
            )
            scene.ngeom += 1

    def depth(self, data: mujoco.MjData) -> NDArray[np.float32]:
        """Depth along the optical axis in metres, (H, W) float32."""
        if self._depth is None:
            self._depth = new_renderer(self._model, *self._size)
            self._depth.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = self._skybox
            self._depth.enable_depth_rendering()
        self._update(self._depth, data)
        return self._depth.render()

    def close(self) -> None:
        for r in (self._renderer, self._depth):
            if r is not None:
                r.close()
        self._renderer = self._depth = None
