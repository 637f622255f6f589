"""What the microassembly tasks share: the stage, the zoomable microscope, the tracked tip."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.envs.checks import check_image_size, check_number, check_options, check_vector
from uvs_gym.envs.point import WINDOW_PX, TrackedPoint
from uvs_gym.envs.task import Task, TaskContext
from uvs_gym.sim.camera import MicroscopeCamera
from uvs_gym.sim.scene import MICRO_IMAGE_SIZE, MicroScene, build_micro_scene
from uvs_gym.sim.stage import Stage

FloatArray = NDArray[np.float64]

XY_AXES = (0, 1)  # x and y actuated, z held (thesis 5.2.2)
STAGE_ANGLE_MAX_DEG = 20.0  # the stage axes are turned by U(-20, 20) deg against the image's
TRACKER_SEARCH_PX = 30  # +-30 px per frame: the stage's 1.5 mm/s is 32 px/frame at 4X


def check_zoom(zoom: object, name: str = "zoom") -> float:
    """``zoom`` as a float: TypeError unless a number, ValueError unless in the microscope's
    range."""
    check_number(name, zoom, 0.0, strict=True)  # a real number from here on
    return MicroscopeCamera.check_zoom(float(zoom), name)  # type: ignore[arg-type]


def check_zoom_schedule(schedule: object) -> tuple[tuple[float, float], ...]:
    """``[(time_s, zoom), ...]`` (or a (k, 2) array) with increasing times > 0 and zooms in
    range: TypeError for what is not a list of pairs of numbers, ValueError otherwise."""
    if schedule is None:
        return ()
    if isinstance(schedule, np.ndarray):
        schedule = schedule.tolist()
    if not isinstance(schedule, Sequence) or isinstance(schedule, str):
        raise TypeError(f"zoom_schedule must be a list of (time_s, zoom) pairs, got {schedule!r}")
    out: list[tuple[float, float]] = []
    for entry in schedule:
        if not isinstance(entry, Sequence) or isinstance(entry, str):
            raise TypeError(f"zoom_schedule entries must be (time_s, zoom) pairs, got {entry!r}")
        if len(entry) != 2:
            raise ValueError(f"zoom_schedule entries must be (time_s, zoom) pairs, got {entry!r}")
        time_s, zoom = entry
        check_number("zoom_schedule time", time_s, 0.0, strict=True)
        zoom = check_zoom(zoom, "zoom_schedule zoom")
        if out and time_s <= out[-1][0]:
            raise ValueError(f"zoom_schedule times must increase, got {time_s} after {out[-1][0]}")
        out.append((float(time_s), zoom))
    return tuple(out)


class MicroTask(Task):
    """The gripper tip seen through the microscope at zoom ``zoom`` (thesis 5.2).

    Each episode turns the stage axes against the image axes by an angle drawn uniformly in
    +-20 deg (unknown to the agents: the nominal calibration assumes aligned axes), and starts
    at the initial zoom; ``zoom_schedule`` changes the zoom during the episode while the
    :class:`Calibration` stays that of the initial zoom, as a calibrated system's would.
    In pixel mode a zoom change rescales the tracker: its template, scaled by the zoom ratio, is
    matched near the last position scaled about the image centre (the optics change, not the
    scene), and a new template is taken where it matched.
    """

    n_features = 2
    platform, features = "micro-stage", "marker"
    reset_options: tuple[str, ...] = ()

    def __init__(
        self, zoom: float, zoom_schedule: object, image_size: object = MICRO_IMAGE_SIZE
    ) -> None:
        self.zoom0 = self.zoom = check_zoom(zoom)
        self.zooms = check_zoom_schedule(zoom_schedule)
        size = check_image_size(image_size)
        self.scene: MicroScene = build_micro_scene(XY_AXES, np.zeros(3), size)
        self.stage = Stage(self.scene.model, XY_AXES, np.zeros(3))
        self.camera = self.scene.camera
        self.camera.zoom = self.zoom0
        self.point = TrackedPoint(
            self.camera, self.scene.gripper_body, self.scene.points.tip, search=TRACKER_SEARCH_PX
        )
        self._nominal = self._calibration()

    # -- camera state ----------------------------------------------------------------------
    def zoom_at(self, time_s: float) -> float:
        zoom = self.zoom0
        for start, z in self.zooms:
            if time_s >= start - 1e-9:
                zoom = z
        return zoom

    def _set_camera(self, model: mujoco.MjModel, zoom: float, angle: float) -> None:
        self.camera.zoom, self.camera.angle = zoom, angle
        self.camera.apply(model)

    def on_frame(self, ctx: TaskContext) -> float | None:
        zoom = self.zoom_at(float(ctx.data.time))
        if zoom == self.camera.zoom:
            return None
        ratio = zoom / self.camera.zoom
        self._set_camera(ctx.model, zoom, self.camera.angle)
        return ratio

    def rescale_tracking(self, ctx: TaskContext, ratio: float) -> None:
        centre = self.camera.principal
        guess = centre + (self.point.tracker.center - centre) * ratio
        self.point.rescale_tracking(ctx.image(), guess, ratio)

    def start_tracking(self, ctx: TaskContext) -> None:
        self.point.start_tracking(ctx.image(), ctx.data)

    def place_tip(self, ctx: TaskContext, pixel: FloatArray) -> None:
        """Put the stage at rest where the tip images onto ``pixel``."""
        self.stage.reset(ctx.data, np.zeros(2))
        ctx.kinematics()
        target = self.pixel_to_plane(pixel)
        tip = self.point.world(ctx.data)
        self.stage.reset(ctx.data, target[:2] - tip[:2])

    def pixel_to_plane(self, pixel: FloatArray) -> FloatArray:
        """The point of the tip's plane (z = 0 of the stage frame) imaged at ``pixel``."""
        r2 = self.camera.R[:2, :2]
        xy = np.linalg.solve(
            r2, (np.asarray(pixel) - self.camera.principal) * self.camera.pixel_size
        )
        return np.array([xy[0], xy[1], 0.0])

    def pixel_option(self, name: str, value: object, every_zoom: bool = False) -> FloatArray:
        """A pixel (x, y) reset option, checked to be in view: at least half a tracking window
        (25 px) inside the image at the initial zoom and, with ``every_zoom``, at each zoom of
        the schedule too (a zoom scales offsets from the image centre). The view lies well
        within the stage's travel, so a pixel in view is reachable."""
        pixel = check_vector(name, value, 2)
        centre = self.camera.principal
        zooms = (self.zoom0, *(z for _, z in self.zooms)) if every_zoom else (self.zoom0,)
        for zoom in zooms:
            seen = centre + (pixel - centre) * (zoom / self.zoom0)
            if not self.camera.in_image(seen[None], WINDOW_PX / 2):
                at = (
                    f" at zoom {zoom:g}X (pixel {seen.round(1).tolist()})" if len(zooms) > 1 else ""
                )
                raise ValueError(
                    f"{name}={pixel.tolist()} is out of view{at}: it must stay "
                    f"{WINDOW_PX // 2} px inside the {self.camera.width}x{self.camera.height} image"
                )
        return pixel

    def start(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        """Check the reset options (``reset_options``), draw the episode's stage angle and set
        the initial zoom."""
        check_options(options, self.reset_options)
        angle = np.deg2rad(ctx.rng.uniform(-STAGE_ANGLE_MAX_DEG, STAGE_ANGLE_MAX_DEG))
        self._set_camera(ctx.model, self.zoom0, float(angle))

    # -- Task ------------------------------------------------------------------------------
    def true_features(self, data: mujoco.MjData) -> FloatArray | None:
        return self.point.true(data)

    def image_features(self, image: NDArray[np.uint8]) -> FloatArray | None:
        return self.point.measure(image)

    def feature_jacobian(self, data: mujoco.MjData) -> FloatArray:
        return self.point.jacobian(data, self.stage)

    def metres_per_pixel(self, data: mujoco.MjData) -> float:
        return self.camera.pixel_size

    def goal_points(self, data: mujoco.MjData, desired: FloatArray) -> FloatArray:
        return self.point.on_plane(data, desired)

    def info(self, time_s: float) -> dict[str, Any]:
        return {"zoom": self.camera.zoom}

    def _calibration(self) -> Calibration:
        cam = self.camera
        nominal = MicroscopeCamera(
            cam.width, cam.height, height_m=cam.height_m, pixel_size_1x=cam.pixel_size_1x
        )
        nominal.zoom = self.zoom0  # the nominal set-up: stage axes aligned with the image
        body = self.scene.gripper_body
        return Calibration(
            K=nominal.K,
            R=nominal.R,
            t=np.array([0.0, 0.0, nominal.height_m]),
            depth_m=nominal.height_m,
            pixel_size_m=nominal.pixel_size,
            robot_jacobian=lambda q: self.stage.screw_jacobian(q, body),
        )

    def calibration(self) -> Calibration:
        return self._nominal
