"""MuJoCo scenes: the PA10 work cell (tool plates, eye-to-hand camera) and the microassembly
workstation (x-y-z stage, microgripper, microscope)."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.sim.axes import tune_servos
from uvs_gym.sim.camera import PIXEL_SIZE_1X, MicroscopeCamera, PinholeCamera
from uvs_gym.sim.pa10 import LIGHT_GREY, PA10, add_pa10
from uvs_gym.sim.shapes import PlanarShape
from uvs_gym.sim.stage import GripperPoints, add_stage

FloatArray = NDArray[np.float64]

# Thesis 5.1.1: p_cam = R p_robot + t, t = (0, 1000, 2000) mm; 320x240, f = 1000 px, c = (160, 120).
PA10_IMAGE_SIZE = (320, 240)
PA10_K = np.array([[1000.0, 0.0, 160.0], [0.0, 1000.0, 120.0], [0.0, 0.0, 1.0]])


def pa10_camera(
    image_size: tuple[int, int] = PA10_IMAGE_SIZE, K: FloatArray | None = None
) -> PinholeCamera:
    """The thesis's eye-to-hand camera (5.1.1) with a ``image_size`` = (W, H) sensor. ``K``
    defaults to the thesis's K scaled to that size, ``diag(W / 320, H / 240, 1) K``: the same
    field of view, more or fewer pixels."""
    w, h = image_size
    if K is None:
        K = np.diag([w / PA10_IMAGE_SIZE[0], h / PA10_IMAGE_SIZE[1], 1.0]) @ PA10_K
    return PinholeCamera(
        K=np.array(K, dtype=float),
        R=np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]]),
        t=np.array([0.0, 1.0, 2.0]),
        width=w,
        height=h,
    )


PA10_CAMERA = pa10_camera()

# Plate frame in the flange frame: u = -x, v = z, normal = +y (towards the camera when the
# flange points up), so the camera sees the plate's front face with u right and v up.
PLATE_AXES = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]).T
PLATE_OFFSET = np.array([0.0, 0.12, 0.0])  # flange -> plate centre, m (in front of the wrist)
PA10_CAMERA_FPS = 30.0  # camera rate (thesis 5.1)
MICRO_CAMERA_FPS = 33.0  # camera rate (thesis 5.2)
# A plate is drawn from its outline thinned to within 10 um (about 0.005 px at the PA10's
# 1.9 m): 4x fewer triangles for the software rasteriser.
DRAWN_TOLERANCE_M = 1e-5
# The look-alikes, whose outlines only recognition reads, within 0.3 mm (0.1 px at 3.1 m):
# 5x fewer triangles again: 0.2 ms instead of 1.1 ms per look-alike to render.
FIXED_TOLERANCE_M = 3e-4
HIDDEN_GROUP = 3  # geoms in it are simulated but not drawn (mjvOption shows groups 0-2)
VIEW_GROUP = 4  # geoms only the scene view draws (the sensor camera's housing, the microscope)
SCENE_CAMERA = "scene"  # the third-person camera of ``render_camera="scene"``
CAMERA_BLACK = [0.15, 0.15, 0.17, 1.0]
TIMESTEP = 1.0 / 1200.0  # s; 40 physics steps per 30 Hz camera frame


def _light_scene(spec: mujoco.MjSpec) -> None:
    """Bright, shadow-free lighting and a light background wall behind the robot."""
    spec.visual.quality.shadowsize = 0
    # the arm's capsules in 16 x 8 facets rather than 28 x 16: on the software rasteriser
    # this is 40 % of a frame, and no feature lies on the arm
    spec.visual.quality.numslices, spec.visual.quality.numstacks = 16, 8
    spec.visual.headlight.ambient = [0.7, 0.7, 0.7]
    spec.visual.headlight.diffuse = [0.3, 0.3, 0.3]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.visual.rgba.haze = [0.92, 0.92, 0.92, 1.0]
    # the clipping planes scale with the model's extent: pinned to the wall's, which sets it,
    # so that the geoms only the scene view draws leave the sensor's image as it was
    wall_centre, wall_size = [0.0, -1.2, 1.0], [3.0, 0.01, 2.0]
    spec.stat.center = wall_centre
    spec.stat.extent = 2.0 * float(np.linalg.norm(wall_size))
    spec.worldbody.add_geom(
        name="wall",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=wall_centre,
        size=wall_size,
        rgba=[0.93, 0.93, 0.93, 1],
        contype=0,
        conaffinity=0,
    )
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[3, 3, 0.1],
        rgba=[0.9, 0.9, 0.88, 1],
        contype=0,
        conaffinity=0,
    )


def add_view_camera(
    spec: mujoco.MjSpec, eye: FloatArray, target: FloatArray, fovy_deg: float
) -> None:
    """Add the scene view: a camera at ``eye`` looking at ``target``, world z up. A camera is
    not simulated, so it leaves the dynamics as they were."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)  # MuJoCo cameras look along -z with y up
    spec.worldbody.add_camera(
        name=SCENE_CAMERA, pos=eye.tolist(), xyaxes=[*right, *up], fovy=fovy_deg
    )
    _add_sky(spec)


def _add_sky(spec: mujoco.MjSpec) -> None:
    """A pale sky behind the scene view (the sensor cameras see only the scene)."""
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.95, 0.96, 0.98],
        rgb2=[0.75, 0.78, 0.82],
        width=64,
        height=64,
    )


def _add_view_geom(spec: mujoco.MjSpec, **geom: object) -> None:
    """A static geom only the scene view draws: massless, never in contact."""
    spec.worldbody.add_geom(contype=0, conaffinity=0, group=VIEW_GROUP, **geom)


def _add_camera_housing(spec: mujoco.MjSpec, camera: PinholeCamera) -> None:
    """The eye-to-hand camera as the scene view shows it: a body behind the optical centre,
    a lens in front of it and a post down to the floor."""
    centre = camera.position
    axis = camera.R[2]  # the optical axis in the world frame
    body = centre - 0.09 * axis
    _add_view_geom(
        spec,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=body.tolist(),
        quat=camera.quat.tolist(),
        size=[0.06, 0.05, 0.08],
        rgba=CAMERA_BLACK,
    )
    _add_view_geom(
        spec,
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        fromto=[*(centre - 0.02 * axis), *(centre + 0.03 * axis)],
        size=[0.035, 0, 0],
        rgba=[0.05, 0.05, 0.06, 1.0],
    )
    _add_view_geom(
        spec,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=[*(body - [0, 0, 0.05]), body[0], body[1], 0.0],
        size=[0.015, 0, 0],
        rgba=[0.55, 0.55, 0.55, 1.0],
    )


@dataclass(frozen=True)
class Plate:
    """A flat plate on the PA10's tool: its shape, colour and lift along the tool normal (m,
    towards the camera); its front face is at lift + thickness / 2."""

    shape: PlanarShape
    rgba: tuple[float, float, float, float]
    lift: float = 0.0

    @property
    def front(self) -> float:
        return self.lift + 0.5 * self.shape.thickness


@dataclass(frozen=True)
class FixedPlate:
    """A flat plate fixed in the cell (not on the arm): its centre ``pos`` (m) and the world
    rotation ``axes`` (3x3) whose columns are its frame's u, v and normal; massless, drawn only
    (a look-alike beside the tool plate)."""

    plate: Plate
    pos: FloatArray
    axes: FloatArray

    def outline_world(self) -> FloatArray:
        """The plate's outline on its front face, in world coordinates (N, 3)."""
        shape = self.plate.shape
        local = np.column_stack([shape.outline, np.full(len(shape.outline), self.plate.front)])
        return np.asarray(self.pos + local @ self.axes.T)


DARK = (0.12, 0.12, 0.13, 1.0)
WHITE = (0.98, 0.98, 0.98, 1.0)


NOMINAL_DEPTH_M = 2.0  # thesis 5.1.1: the coarse calibration's Z = 2000 mm


@dataclass(frozen=True)
class PA10Scene:
    """A compiled PA10 cell: the model and the names a task needs."""

    model: mujoco.MjModel
    camera: PinholeCamera
    plate_body: int  # the tool body carrying the plates (plate frame: u, v, normal)
    flange_body: int
    camera_fps: float = PA10_CAMERA_FPS

    def calibration(self, robot: PA10, face: float | None = None) -> Calibration:
        """What a coarse calibration of the cell gives (thesis 5.1.1 A): the camera's K, R
        and t, the nominal depth Z = 2 m and the tool's robot Jacobian (eq. 3.3).

        With ``face`` (the plate's front face along the tool normal, m) it also gives each
        image point's depth: the ray through the pixel from the nominal camera meets the
        plate's plane where the nominal kinematics put it at the encoder readings."""
        body = self.plate_body
        K, R, t = self.camera.K.copy(), self.camera.R.copy(), self.camera.t.copy()

        def point_depths(q: FloatArray, pixels: FloatArray) -> FloatArray:
            assert face is not None
            origin, axes = robot.pose(q, body)
            normal = axes[:, 2]
            on_face = R @ (origin + face * normal) + t  # in the camera frame
            n_cam = R @ normal
            rays = np.linalg.solve(K, np.column_stack([pixels, np.ones(len(pixels))]).T).T
            along = rays @ n_cam  # rays have z = 1: the ray parameter is the depth Z
            if np.any(np.abs(along) < 1e-9):
                raise ValueError("a pixel's ray runs along the plate's plane: no depth")
            return np.asarray((on_face @ n_cam) / along, dtype=np.float64)

        return Calibration(
            K=K,
            R=R,
            t=t,
            depth_m=NOMINAL_DEPTH_M,
            robot_jacobian=lambda q: robot.screw_jacobian(q, body),
            point_depths=point_depths if face is not None else None,
        )


def build_pa10_scene(
    plates: tuple[Plate, ...],
    actuated: tuple[int, ...],
    hold: FloatArray,
    camera: PinholeCamera = PA10_CAMERA,
    fixed: tuple[FixedPlate, ...] = (),
) -> PA10Scene:
    """Compile the cell: arm, tool plates (in front of the wrist), ``fixed`` plates in the
    cell, wall, eye-to-hand camera."""
    spec = mujoco.MjSpec()
    spec.modelname = "pa10_cell"
    spec.compiler.degree = False
    spec.option.timestep = TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    _light_scene(spec)
    flange = add_pa10(spec, actuated, hold)
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, PLATE_AXES.ravel())
    flange.add_geom(
        name="bracket",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        size=[0.015, 0, 0],
        fromto=[0, 0, 0, *(PLATE_OFFSET - [0, 0.02, 0])],
        rgba=list(LIGHT_GREY),
        mass=0.2,
    )
    tool = flange.add_body(name="plate", pos=PLATE_OFFSET, quat=quat, gravcomp=1.0)
    for plate in plates:
        name = plate.shape.name
        for mesh, tolerance in ((name, 0.0), (f"{name}_drawn", DRAWN_TOLERANCE_M)):
            verts, faces = plate.shape.mesh(tolerance)
            spec.add_mesh(
                name=mesh, uservert=verts.ravel().tolist(), userface=faces.ravel().tolist()
            )
        # the full outline gives the plate its inertia and is not drawn (group 3); the camera
        # sees the thinned copy, massless
        tool.add_geom(
            name=name,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=name,
            pos=[0, 0, plate.lift],
            rgba=list(plate.rgba),
            mass=0.4,
            contype=0,
            conaffinity=0,
            group=HIDDEN_GROUP,
        )
        tool.add_geom(
            name=f"{name}_drawn",
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=f"{name}_drawn",
            pos=[0, 0, plate.lift],
            rgba=list(plate.rgba),
            mass=0.0,
            contype=0,
            conaffinity=0,
        )
    for i, f in enumerate(fixed):
        mesh = f"fixed{i}_{f.plate.shape.name}"
        verts, faces = f.plate.shape.mesh(FIXED_TOLERANCE_M)
        spec.add_mesh(name=mesh, uservert=verts.ravel().tolist(), userface=faces.ravel().tolist())
        fixed_quat = np.zeros(4)
        mujoco.mju_mat2Quat(fixed_quat, np.ascontiguousarray(f.axes).ravel())
        spec.worldbody.add_geom(  # a world geom: static, massless, never in contact
            name=mesh,
            type=mujoco.mjtGeom.mjGEOM_MESH,
            meshname=mesh,
            pos=(f.pos + f.axes[:, 2] * f.plate.lift).tolist(),
            quat=fixed_quat.tolist(),
            rgba=list(f.plate.rgba),
            contype=0,
            conaffinity=0,
        )
    _fit_offscreen(spec, camera.width, camera.height)
    camera.add_to(spec)
    _add_camera_housing(spec, camera)
    add_view_camera(spec, np.array([2.3, 2.5, 1.6]), np.array([0.0, 0.95, 0.72]), 45.0)
    model = spec.compile()
    tune_servos(model, hold, actuated, bandwidth=100.0)
    return PA10Scene(
        model=model,
        camera=camera,
        plate_body=model.body("plate").id,
        flange_body=model.body("flange").id,
    )


OBJECTIVE_GREY = [0.72, 0.73, 0.76, 1.0]
LENS_GLASS = [0.16, 0.2, 0.28, 1.0]
ARM_GREY = [0.34, 0.35, 0.38, 1.0]
STAGE_SHADES = ([0.42, 0.44, 0.48, 1.0], [0.55, 0.57, 0.61, 1.0], [0.66, 0.68, 0.72, 1.0])


def _add_objective(spec: mujoco.MjSpec, camera: MicroscopeCamera) -> None:
    """The microscope's objective over the field, as the scene view shows it: a glass front
    lens 2 mm above the focal plane, a grey barrel with a dark ring, the zoom body above."""
    for radius, low, high, rgba in (
        (1.0e-3, 2.0e-3, 2.3e-3, LENS_GLASS),
        (1.3e-3, 2.3e-3, 3.6e-3, OBJECTIVE_GREY),
        (1.4e-3, 2.9e-3, 3.1e-3, CAMERA_BLACK),
        (1.9e-3, 3.6e-3, camera.height_m + 0.4e-3, OBJECTIVE_GREY),
    ):
        _add_view_geom(
            spec,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[0.0, 0.0, low, 0.0, 0.0, high],
            size=[radius, 0, 0],
            rgba=rgba,
        )


def _add_stage_view(spec: mujoco.MjSpec) -> None:
    """The x-y-z stage as the scene view shows it (massless geoms in the view's group, on
    the stage's bodies, so they move with its axes): a base on the table beside the field,
    the x and y carriages on it, the z column and the arm that holds the gripper."""
    view = {"contype": 0, "conaffinity": 0, "group": VIEW_GROUP, "mass": 0.0}
    table = -0.49e-3  # the backlight's top face
    spec.worldbody.add_geom(
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[7.4e-3, 0.0, table + 0.3e-3],
        size=[2.0e-3, 2.2e-3, 0.3e-3],
        rgba=STAGE_SHADES[0],
        **view,
    )
    for name, z, rgba in (
        ("stage_x", 0.9e-3, STAGE_SHADES[1]),
        ("stage_y", 1.5e-3, STAGE_SHADES[2]),
    ):
        spec.body(name).add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[7.4e-3, 0.0, table + z - 0.25e-3],
            size=[1.8e-3, 2.0e-3, 0.25e-3],
            rgba=rgba,
            **view,
        )
    z_body = spec.body("stage_z")
    z_body.add_geom(  # the z axis's column, on the y carriage
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[6.0e-3, 0.0, table + 1.5e-3 + 1.6e-3],
        size=[0.35e-3, 1.4e-3, 1.6e-3],
        rgba=STAGE_SHADES[1],
        **view,
    )
    z_body.add_geom(  # the arm from the column down to the gripper's body
        type=mujoco.mjtGeom.mjGEOM_BOX,
        fromto=[1.62e-3, 0.0, 0.03e-3, 5.7e-3, 0.0, 1.4e-3],
        size=[0.12e-3, 0.05e-3, 0.0],
        rgba=ARM_GREY,
        **view,
    )


def _add_view_lights(spec: mujoco.MjSpec) -> None:
    """The scene view's lights, inactive so no camera but the view uses them
    (``CameraRenderer(view=True)``): a key light from the front left, a fill from the right."""
    for direction, diffuse, ambient in (
        ([0.45, 0.6, -0.65], 0.6, 0.35),
        ([-0.6, -0.2, -0.75], 0.25, 0.0),
    ):
        spec.worldbody.add_light(
            active=False,
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            pos=[0.0, 0.0, 0.02],
            dir=direction,
            diffuse=[diffuse] * 3,
            ambient=[ambient] * 3,
            specular=[0.1] * 3,
        )


@dataclass(frozen=True)
class MicroScene:
    """A compiled microassembly workstation: the model, its microscope and the gripper."""

    model: mujoco.MjModel
    camera: MicroscopeCamera
    gripper_body: int
    points: GripperPoints
    camera_fps: float = MICRO_CAMERA_FPS


MICRO_TIMESTEP = 1.0 / 990.0  # s; 30 physics steps per 33 Hz camera frame


def _fit_offscreen(spec: mujoco.MjSpec, width: int, height: int) -> None:
    """Grow the offscreen buffer (640 x 480 by default) to hold a ``width`` x ``height`` image."""
    spec.visual.global_.offwidth = max(spec.visual.global_.offwidth, width)
    spec.visual.global_.offheight = max(spec.visual.global_.offheight, height)


MICRO_IMAGE_SIZE = (640, 480)  # thesis 5.2: the 4 x 3 mm field at 1X


def build_micro_scene(
    actuated: tuple[int, ...], hold: FloatArray, image_size: tuple[int, int] = MICRO_IMAGE_SIZE
) -> MicroScene:
    """Compile the workstation: x-y-z stage, gripper, bright-field backlight, microscope.

    The microscope's sensor has ``image_size`` = (W, H) pixels over the thesis's field width
    (4 mm at 1X): a pixel is 6.18 um x 640 / W on the object at 1X."""
    spec = mujoco.MjSpec()
    spec.modelname = "microassembly"
    spec.compiler.degree = False
    spec.option.timestep = MICRO_TIMESTEP
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    spec.stat.extent = 0.01  # the clipping planes scale with it: a 1 cm world
    spec.visual.map.znear = 0.01
    spec.visual.quality.shadowsize = 0
    # no multisampling: the microscope's point-spread function smooths the image instead
    # (MicroscopeCamera.psf_px), at less than half the cost of 4x MSAA at 640 x 480
    spec.visual.quality.offsamples = 0
    spec.visual.headlight.ambient = [0.8, 0.8, 0.8]
    spec.visual.headlight.diffuse = [0.2, 0.2, 0.2]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    spec.worldbody.add_geom(  # the bright-field backlight under the gripper
        name="backlight",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[0, 0, -0.5e-3],
        size=[0.02, 0.02, 1e-5],
        rgba=[0.86, 0.86, 0.84, 1],
        contype=0,
        conaffinity=0,
    )
    _, points = add_stage(spec, actuated)
    w, h = image_size
    camera = MicroscopeCamera(w, h, pixel_size_1x=PIXEL_SIZE_1X * (MICRO_IMAGE_SIZE[0] / w))
    _fit_offscreen(spec, w, h)
    camera.add_to(spec)
    _add_objective(spec, camera)
    _add_stage_view(spec)
    _add_view_lights(spec)
    add_view_camera(
        spec, np.array([-2.6e-3, -10.5e-3, 8e-3]), np.array([2.9e-3, 0.2e-3, 1.3e-3]), 40.0
    )
    model = spec.compile()
    tune_servos(model, hold, actuated, bandwidth=60.0)
    return MicroScene(model, camera, model.body("gripper").id, points)
