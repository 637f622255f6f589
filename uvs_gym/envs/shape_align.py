"""PA10ShapeAlign-v0: align a free-form plate by its bitangent midpoints (thesis 4.4, 5.1.1)."""

from __future__ import annotations

from typing import Any

import cv2
import mujoco
import numpy as np
from gymnasium.utils import EzPickle
from numpy.typing import ArrayLike, NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.envs.base import ServoEnv, check_kwargs
from uvs_gym.envs.checks import check_joints, check_options, check_pinhole_camera
from uvs_gym.envs.distractors import CLEARANCE_PX, Distractors, check_distractors, place
from uvs_gym.envs.task import Task, TaskContext
from uvs_gym.sim.pa10 import PA10, XZ_JOINTS, XZ_START_Q
from uvs_gym.sim.scene import DARK, PA10_IMAGE_SIZE, PA10Scene, Plate, build_pa10_scene
from uvs_gym.sim.shapes import three_concavity_shape
from uvs_gym.vision import bitangents, midpoints

FloatArray = NDArray[np.float64]

ACTUATED = XZ_JOINTS  # joints 2, 4, 6: the pitch joints that move the tool in the xz-plane
START_Q = XZ_START_Q  # plate centred in the image
TEACH_V_MAX = np.array([0.06, 0.05, 0.25])  # |V_x| m/s, |V_z| m/s, |Omega_y| rad/s
TEACH_DURATION_S = (0.5, 1.5)
TEACH_MARGIN_PX = 8.0  # the taught pose keeps the whole shape this far inside the image
# s* is the mean of 1 s of frames at the taught pose, as a teach-by-showing system records it:
# one noisy frame would leave its noise in the goal (0.9 px off the true pose, median, at 0.5 px
# of noise: the noise of 6 features seen through 3 joints), which no controller can remove.
TEACH_FRAMES = 30
LOST_MARGIN_PX = 1.0  # features are lost once the outline comes this close to the border
RESET_OPTIONS = ("start_q", "goal_q", "teach_motion")


class ShapeAlignTask(Task):
    """Bitangent-midpoint features of a plate on the PA10 tool, and a taught desired pose.

    Model features: bitangent and tangent points are projective invariants (thesis 4.2.1): the
    tangent points of the projected outline are the projections of the outline's own tangent
    points. They are found once on the plate's outline (with ``uvs_gym.vision.bitangents``),
    and each frame the six tangent points are projected through the true camera and their
    image midpoints taken — the same quantity the pixel pipeline measures on the rendering,
    without re-running hull extraction per frame (a test checks both routes agree).
    """

    platform, kind = "pa10", "align"

    def __init__(
        self, scene: PA10Scene, robot: PA10, plate: Plate, distractors: Distractors
    ) -> None:
        self.scene = scene
        self.distractors = distractors
        self.robot = robot
        self.camera = scene.camera
        front = plate.front
        shape = plate.shape
        # bitangents() finds concavities on integer pixels: work in 0.1 mm units. The plate is
        # the outline polygon, so its exact tangent points are outline vertices: snap to them.
        approx = (bitangents(shape.outline * 1e4) / 1e4).reshape(-1, 1, 2)
        nearest = np.argmin(np.linalg.norm(shape.outline[None] - approx, axis=2), axis=1)
        segments = shape.outline[nearest].reshape(-1, 2, 2)
        self.n_features = 2 * len(segments)
        lift = np.column_stack  # plate (u, v) -> 3-D points on the plate's front face
        self._tangents = lift([segments.reshape(-1, 2), np.full(2 * len(segments), front)])
        on_hull = shape.outline[_hull_indices(shape.outline)].astype(np.float32)
        hull = np.asarray(cv2.approxPolyDP(on_hull, 1e-4, closed=True), float).reshape(-1, 2)
        self._hull = lift([hull, np.full(len(hull), front)])
        self._outline = lift([shape.outline, np.full(len(shape.outline), front)])
        self._data = mujoco.MjData(scene.model)
        self._desired = np.zeros(self.n_features)
        self.taught_q = START_Q[list(ACTUATED)]  # the actuated joints at the taught pose
        self._true_desired = np.zeros(self.n_features)
        self._order_tangents_as_image()
        if not distractors.clear_of(self.outline_pixels(self._data)):
            raise ValueError(
                f"distractors={len(distractors)}: a look-alike comes within {CLEARANCE_PX:g} px "
                "of the plate's start pose in this camera's image"
            )

    # -- geometry ---------------------------------------------------------------------------
    def _to_world(self, data: mujoco.MjData, plate_points: FloatArray) -> FloatArray:
        b = self.scene.plate_body
        return data.xpos[b] + plate_points @ data.xmat[b].reshape(3, 3).T

    def outline_pixels(self, data: mujoco.MjData) -> FloatArray:
        """The plate's outline projected through the true camera, (N, 2)."""
        return self.camera.project(self._to_world(data, self._outline))

    def _order_tangents_as_image(self) -> None:
        """Order the plate's tangent points as ``bitangents`` orders them in the image at the
        start pose (deepest concavity first, counter-clockwise as displayed)."""
        d = self._data
        self.robot.reset(d, START_Q[list(ACTUATED)])
        mujoco.mj_kinematics(self.scene.model, d)
        image_segments = bitangents(self.outline_pixels(d))
        projected = self.camera.project(self._to_world(d, self._tangents))
        order = [
            int(np.argmin(np.linalg.norm(projected - p, axis=1)))
            for p in image_segments.reshape(-1, 2)
        ]
        if sorted(order) != list(range(len(projected))):
            raise RuntimeError("could not match plate tangent points to the image's")
        self._tangents = self._tangents[order]
        self._probe = np.vstack([self._tangents, self._hull])  # projected together each frame

    def true_features(self, data: mujoco.MjData) -> FloatArray | None:
        pixels = self.camera.project(self._to_world(data, self._probe))
        k = self.n_features
        if not self.camera.in_image(pixels[k:], LOST_MARGIN_PX):
            return None
        return 0.5 * (pixels[0:k:2] + pixels[1:k:2]).ravel()

    def image_features(self, image: NDArray[np.uint8]) -> FloatArray | None:
        contour = self.distractors.plate_contour(image)
        if contour is None or not self.camera.in_image(contour, LOST_MARGIN_PX):
            return None
        segments = bitangents(contour)
        if 2 * len(segments) != self.n_features:
            return None
        return midpoints(segments)

    def feature_jacobian(self, data: mujoco.MjData) -> FloatArray:
        rows = []
        for p in self._to_world(data, self._tangents):
            dp_dq = self.robot.point_jacobian(data, p, self.scene.plate_body)
            rows.append(self.camera.projection_jacobian(p) @ dp_dq)
        tangent_jac = np.array(rows)  # (2k, 2, n)
        return (0.5 * (tangent_jac[0::2] + tangent_jac[1::2])).reshape(self.n_features, -1)

    def segments(self, data: mujoco.MjData) -> FloatArray:
        """The bitangents of the plate's true pose: its tangent points projected, paired."""
        return self.camera.project(self._to_world(data, self._tangents)).reshape(-1, 2, 2)

    def goal_points(self, data: mujoco.MjData, desired: FloatArray) -> FloatArray:
        front = self._to_world(data, self._tangents[:1])[0]  # a point of the plate's face
        return self.camera.backproject(desired.reshape(-1, 2), front)

    def metres_per_pixel(self, data: mujoco.MjData) -> float:
        depth = self.camera.R[2] @ data.xpos[self.scene.plate_body] + self.camera.t[2]
        return float(depth / self.camera.K[0, 0])

    def calibration(self) -> Calibration:
        return self.scene.calibration(self.robot)

    def desired(self, time_s: float) -> tuple[FloatArray, FloatArray]:
        return self._desired, self._true_desired

    # -- reset: teach by showing ------------------------------------------------------------
    def taught_pose(self, motion: FloatArray, start: FloatArray | None = None) -> FloatArray:
        """Actuated joint angles after moving the plate from the start pose (``start``, default
        the centred one) with the screw (V_x, V_z, Omega_y) = motion[:3] in the robot frame for
        motion[3] seconds (thesis 5.1.1): the plate centre moves by V t and turns by Omega_y t
        about the robot y axis."""
        start = START_Q[list(ACTUATED)] if start is None else start
        body = self.scene.plate_body
        target = self.robot.planar_pose(start, body) + motion[:3] * motion[3]
        return self.robot.planar_ik(target, body, start)

    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        check_options(options, RESET_OPTIONS)
        if "goal_q" in options and "teach_motion" in options:
            raise ValueError("reset options goal_q and teach_motion both set the goal: give one")
        limits, joints = self.robot.limits, self.robot.axis_names
        start = START_Q[list(ACTUATED)]
        if "start_q" in options:
            start = check_joints("start_q", options["start_q"], limits, joints)
            self.robot.reset(ctx.data, start)
            ctx.kinematics()
            if self.true_features(ctx.data) is None:
                raise ValueError(f"start_q={start.tolist()} takes the shape out of view")
            if not self.distractors.clear_of(self.outline_pixels(ctx.data)):
                raise ValueError(
                    f"start_q={start.tolist()} brings the plate within {CLEARANCE_PX:g} px of "
                    "a look-alike (distractors)"
                )
        if "goal_q" in options:
            goal = check_joints("goal_q", options["goal_q"], limits, joints)
            if not self._teach(ctx, goal):
                raise ValueError(
                    f"goal_q={goal.tolist()} does not keep the shape {TEACH_MARGIN_PX:g} px "
                    f"inside the image and {CLEARANCE_PX:g} px from the look-alikes"
                )
        else:
            self._teach_by_motion(ctx, options.get("teach_motion"), start)
        self.robot.reset(ctx.data, start)

    def _teach_by_motion(self, ctx: TaskContext, given: object, start: FloatArray) -> None:
        """Teach s* at the pose a motion from ``start`` reaches: ``given`` (V_x, V_z, Omega_y,
        seconds) or, if None, random ones until a pose keeps the shape in view."""
        for _ in range(100):
            if given is None:
                v = ctx.rng.uniform(-TEACH_V_MAX, TEACH_V_MAX)
                motion = np.append(v, ctx.rng.uniform(*TEACH_DURATION_S))
            else:
                motion = np.asarray(given, dtype=float)
                if motion.shape != (4,) or not np.all(np.isfinite(motion)) or motion[3] <= 0:
                    raise ValueError("teach_motion must be finite (V_x, V_z, Omega_y, seconds > 0)")
            if self._teach(ctx, self.taught_pose(motion, start)):
                return
            if given is not None:
                raise ValueError(
                    f"teach_motion {motion.tolist()} takes the shape out of view (or within "
                    f"{CLEARANCE_PX:g} px of a look-alike)"
                )
        raise RuntimeError("no taught pose keeps the shape in view")

    def _teach(self, ctx: TaskContext, q: FloatArray) -> bool:
        """Move to the taught pose ``q``, record s* there (the mean of ``TEACH_FRAMES`` noisy
        measurements, 1 s of camera frames); False if it is not a valid pose (the shape not
        well inside the image, or near a look-alike). Among look-alikes the shape is taught
        there too (pixel mode: the first reading teaches it)."""
        if np.any(np.abs(q) > self.robot.limits):
            return False
        self.robot.reset(ctx.data, q)
        ctx.kinematics()
        pixels = self.camera.project(self._to_world(ctx.data, self._hull))
        if not self.camera.in_image(pixels, TEACH_MARGIN_PX):
            return False
        if self.distractors and not self.distractors.begin_teaching(self.outline_pixels(ctx.data)):
            return False
        measured, true = ctx.read(TEACH_FRAMES)
        if measured is None or true is None:
            return False
        self._desired, self._true_desired = measured, true.copy()
        self.taught_q = q.copy()
        return True


def _hull_indices(points: FloatArray) -> NDArray[np.intp]:
    hull = cv2.convexHull(points.astype(np.float32), returnPoints=False)
    return np.asarray(hull, dtype=np.intp).ravel()


class PA10ShapeAlignEnv(ServoEnv, EzPickle):
    """Align a planar free-form shape on a PA10's tool to a taught pose (thesis 4.4, 5.1.1).

    A Mitsubishi PA10-7C holds a dark plate with three concavities of different depths in
    front of its wrist; a fixed camera (eye-to-hand, thesis 5.1.1 pose) sees it. Joints 2, 4
    and 6 are actuated (the others locked), moving the plate in the robot xz-plane. Features are
    the midpoints of the three bitangents, ordered from the deepest concavity counter-clockwise.

    **Action space**: ``Box(-v_max, v_max, (3,), float32)``, joint 2, 4, 6 velocities in rad/s;
    v_max = (1, 2, 2 pi), the PA10-7C speed limits. Out-of-bound actions are clipped and
    flagged (``info["action_clipped"]``); non-finite ones raise ``ValueError``.

    **Observation space**: ``Dict`` of ``observation`` (3,) joint 2, 4, 6 angles in rad;
    ``achieved_goal`` (6,) the bitangent midpoints s in px (x1, y1, x2, y2, x3, y3);
    ``desired_goal`` (6,) the taught midpoints s* in px.

    **Reward**: dense ``-||s - s*||`` (px); sparse ``-(||s - s*|| > success_px)``.

    **Start state**: joints (0, -50.9, 0, 97.6, 0, -46.7, 0) deg at rest, plate centred; reset
    option ``start_q`` (joint 2, 4, 6 angles in rad) starts there instead (within the joint
    limits, the shape in view; ValueError otherwise).

    **Goal** (teach-by-showing, thesis 5.1.1): from the start pose the plate moves with random
    V_x in +/-0.06 m/s, V_z in +/-0.05 m/s and Omega_y in +/-0.25 rad/s for 0.5-1.5 s (poses
    that leave the shape less than 8 px inside the image are redrawn); s* is measured there by
    the env's own feature route (the camera pipeline in pixel mode; in model mode the mean of
    30 noisy frames, 1 s of teaching) and the arm returns to the start. Reset options fix the
    taught pose: ``goal_q`` (joint 2, 4, 6 angles in rad; within the joint limits, the shape
    8 px inside the image) or ``teach_motion=(V_x, V_z, Omega_y, seconds)`` (from the start),
    not both.

    **Episode end**: terminated on success when ``terminate_on_success`` (true error below
    ``success_px``) or when the shape leaves the image (``info["features_lost"]``); truncated
    after 300 steps (10 s) by the registered time limit.

    **Camera**: 320x240 at 30 Hz, fx = fy = 1000 px, principal point (160, 120),
    ``p_cam = R p_robot + t`` with the thesis's R and t = (0, 1, 2) m; the plate is about
    1.88 m away, so 1 px is about 1.9 mm on it (``info["error_m"]``).

    Arguments:
    ``image_size`` ((320, 240): the sensor's (W, H) in px) and ``K`` (3x3 intrinsics; default
    the thesis's K scaled to ``image_size``, ``diag(W / 320, H / 240, 1) K``: the same field of
    view), ``features`` ("model" | "pixels"), ``noise_px`` (0.2), ``latency_frames`` (1),
    ``reward_type`` ("dense"), ``success_px`` (1.0), ``terminate_on_success`` (True),
    ``render_mode`` (None | "rgb_array" | "depth_array"), ``calibration_error`` (0.0),
    ``dropout_prob`` (0.0), ``distractors`` (0; 0-4 look-alike plates fixed in view, kept 6 px
    off the start and goal; pixel mode picks the taught plate by its canonical curve, 4.3.2).
    Reset options: ``start_q``, ``goal_q``, ``teach_motion`` (above).
    """

    def __init__(
        self,
        image_size: tuple[int, int] = PA10_IMAGE_SIZE,
        K: ArrayLike | None = None,
        distractors: int = 0,
        **kwargs: Any,
    ) -> None:
        check_kwargs(type(self).__name__, kwargs, extra=("image_size", "K", "distractors"))
        EzPickle.__init__(self, image_size=image_size, K=K, distractors=distractors, **kwargs)
        plate = Plate(three_concavity_shape(), DARK)
        camera = check_pinhole_camera(image_size, K)
        fixed = place(check_distractors(distractors), camera)
        scene = build_pa10_scene((plate,), ACTUATED, START_Q, camera, fixed)
        robot = PA10(scene.model, ACTUATED, START_Q)
        task = ShapeAlignTask(scene, robot, plate, Distractors(fixed, camera))
        super().__init__(scene.model, robot, task, scene.camera, scene.camera_fps, **kwargs)
