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
from uvs_gym.envs.bump import BumpsCamera, CameraBump, check_camera_bump
from uvs_gym.envs.checks import check_joints, check_options, check_pinhole_camera
from uvs_gym.envs.distractors import CLEARANCE_PX, Distractors, check_distractors, place
from uvs_gym.envs.docs import documented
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


class BitangentTask(BumpsCamera, Task):
    """A plate on the PA10 tool seen by its bitangents' tangent points, and a taught pose.

    What the shape tasks share: the plate's tangent points, hull and outline (found once on
    the plate's outline with ``uvs_gym.vision.bitangents``), their projection through the true
    camera, the "lost" test, the pixel pipeline up to the bitangents, the Jacobian of the
    tangent points, and the reset's start pose, ``goal_q`` and teaching by showing. A subclass
    says how features follow from the tangent points (:meth:`from_tangents`,
    :meth:`from_segments`, :meth:`from_tangent_jacobian`) and draws the default goal
    (:meth:`teach_default`).

    Model features: bitangent and tangent points are projective invariants (thesis 4.2.1): the
    tangent points of the projected outline are the projections of the outline's own tangent
    points. Each frame the plate's tangent points are projected through the true camera: the
    quantity the pixel pipeline measures on the rendering, without re-running hull extraction
    per frame (a test checks both routes agree).
    """

    platform, kind = "pa10", "align"
    features_per_bitangent: int  # 2: a midpoint; 4: both tangent points
    reset_options: tuple[str, ...] = ("start_q", "goal_q")

    def __init__(
        self,
        scene: PA10Scene,
        robot: PA10,
        plate: Plate,
        distractors: Distractors,
        bump: CameraBump | None = None,
    ) -> None:
        self.scene = scene
        self.distractors = distractors
        self.robot = robot
        self.start = robot.hold[list(robot.actuated)]  # the default start: plate centred
        self.init_bump(scene.camera, bump)
        self.front = front = plate.front
        shape = plate.shape
        # bitangents() finds concavities on integer pixels: work in 0.1 mm units. The plate is
        # the outline polygon, so its exact tangent points are outline vertices: snap to them.
        approx = (bitangents(shape.outline * 1e4) / 1e4).reshape(-1, 1, 2)
        nearest = np.argmin(np.linalg.norm(shape.outline[None] - approx, axis=2), axis=1)
        segments = shape.outline[nearest].reshape(-1, 2, 2)
        self.n_tangents = 2 * len(segments)
        self.n_features = self.features_per_bitangent * len(segments)
        lift = np.column_stack  # plate (u, v) -> 3-D points on the plate's front face
        self._tangents = lift([segments.reshape(-1, 2), np.full(2 * len(segments), front)])
        on_hull = shape.outline[_hull_indices(shape.outline)].astype(np.float32)
        hull = np.asarray(cv2.approxPolyDP(on_hull, 1e-4, closed=True), float).reshape(-1, 2)
        self._hull = lift([hull, np.full(len(hull), front)])
        self._outline = lift([shape.outline, np.full(len(shape.outline), front)])
        self._data = mujoco.MjData(scene.model)
        self._desired = np.zeros(self.n_features)
        self._true_desired = np.zeros(self.n_features)
        self.taught_q = self.start.copy()  # the actuated angles s* was taught at
        self._order_tangents_as_image()
        if not distractors.clear_of(self.outline_pixels(self._data)):
            raise ValueError(
                f"distractors={len(distractors)}: a look-alike comes within {CLEARANCE_PX:g} px "
                "of the plate's start pose in this camera's image"
            )

    # -- features from tangent points (the subclass's part) ---------------------------------
    def from_tangents(self, pixels: FloatArray) -> FloatArray:
        """Features from the tangent points' pixels (2k, 2), in the task's order."""
        raise NotImplementedError

    def from_segments(self, segments: FloatArray) -> FloatArray | None:
        """Features from the bitangents (k, 2, 2) the pipeline found on an image (in
        ``bitangents``' order), or None if they cannot be put in the task's order."""
        raise NotImplementedError

    def from_tangent_jacobian(self, jacobian: FloatArray) -> FloatArray:
        """ds/dq (m, n) from the tangent points' Jacobian (2k, 2, n)."""
        raise NotImplementedError

    def teach_default(self, ctx: TaskContext, options: dict[str, Any], start: FloatArray) -> None:
        """Teach s* when no ``goal_q`` is given."""
        raise NotImplementedError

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
        self.robot.reset(d, self.start)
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
        k = self.n_tangents
        if not self.camera.in_image(pixels[k:], LOST_MARGIN_PX):
            return None
        return self.from_tangents(pixels[:k])

    def image_features(self, image: NDArray[np.uint8]) -> FloatArray | None:
        contour = self.distractors.plate_contour(image)
        if contour is None or not self.camera.in_image(contour, LOST_MARGIN_PX):
            return None
        segments = bitangents(contour)
        if 2 * len(segments) != self.n_tangents:
            return None
        return self.from_segments(segments)

    def feature_jacobian(self, data: mujoco.MjData) -> FloatArray:
        rows = []
        for p in self._to_world(data, self._tangents):
            dp_dq = self.robot.point_jacobian(data, p, self.scene.plate_body)
            rows.append(self.camera.projection_jacobian(p) @ dp_dq)
        return self.from_tangent_jacobian(np.array(rows))  # (2k, 2, n)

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
    def check_goal_options(self, options: dict[str, Any]) -> None:
        """Refuse contradicting reset options before anything moves (none by default)."""

    def reset(self, ctx: TaskContext, options: dict[str, Any]) -> None:
        check_options(options, self.reset_options)
        self.unbump(ctx)
        self.check_goal_options(options)
        limits, joints = self.robot.limits, self.robot.axis_names
        start = self.start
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
            if not self.teach(ctx, goal):
                raise ValueError(
                    f"goal_q={goal.tolist()} does not keep the shape {TEACH_MARGIN_PX:g} px "
                    f"inside the image and {CLEARANCE_PX:g} px from the look-alikes"
                )
        else:
            self.teach_default(ctx, options, start)
        self.robot.reset(ctx.data, start)

    def teach(self, ctx: TaskContext, q: FloatArray) -> bool:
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


class ShapeAlignTask(BitangentTask):
    """Bitangent-midpoint features of a plate on the PA10 tool (thesis 4.4, 5.1.1): the
    midpoints of the projected tangent points, in ``bitangents``' order (deepest concavity
    first), and a goal taught by a planar motion."""

    features_per_bitangent = 2
    features = "pair-midpoints"
    reset_options = RESET_OPTIONS

    def from_tangents(self, pixels: FloatArray) -> FloatArray:
        return 0.5 * (pixels[0::2] + pixels[1::2]).ravel()

    def from_segments(self, segments: FloatArray) -> FloatArray | None:
        return midpoints(segments)

    def from_tangent_jacobian(self, jacobian: FloatArray) -> FloatArray:
        return (0.5 * (jacobian[0::2] + jacobian[1::2])).reshape(self.n_features, -1)

    def check_goal_options(self, options: dict[str, Any]) -> None:
        if "goal_q" in options and "teach_motion" in options:
            raise ValueError("reset options goal_q and teach_motion both set the goal: give one")

    def taught_pose(self, motion: FloatArray, start: FloatArray | None = None) -> FloatArray:
        """Actuated joint angles after moving the plate from the start pose (``start``, default
        the centred one) with the screw (V_x, V_z, Omega_y) = motion[:3] in the robot frame for
        motion[3] seconds (thesis 5.1.1): the plate centre moves by V t and turns by Omega_y t
        about the robot y axis."""
        start = self.start if start is None else start
        body = self.scene.plate_body
        target = self.robot.planar_pose(start, body) + motion[:3] * motion[3]
        return self.robot.planar_ik(target, body, start)

    def teach_default(self, ctx: TaskContext, options: dict[str, Any], start: FloatArray) -> None:
        self._teach_by_motion(ctx, options.get("teach_motion"), start)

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
            if self.teach(ctx, self.taught_pose(motion, start)):
                return
            if given is not None:
                raise ValueError(
                    f"teach_motion {motion.tolist()} takes the shape out of view (or within "
                    f"{CLEARANCE_PX:g} px of a look-alike)"
                )
        raise RuntimeError("no taught pose keeps the shape in view")


def _hull_indices(points: FloatArray) -> NDArray[np.intp]:
    hull = cv2.convexHull(points.astype(np.float32), returnPoints=False)
    return np.asarray(hull, dtype=np.intp).ravel()


class ShapeEnv(ServoEnv, EzPickle):
    """What the PA10 shape-alignment IDs share: a dark three-concavity plate on the tool, the
    thesis's camera (``image_size``, ``K``, ``camera_bump``), look-alike plates in view
    (``distractors``), and a task of ``task_class``
    on the joints ``actuated`` (0-based); each ID's docstring is on its class."""

    actuated: tuple[int, ...]
    task_class: type[BitangentTask]

    def __init__(
        self,
        image_size: tuple[int, int] = PA10_IMAGE_SIZE,
        K: ArrayLike | None = None,
        camera_bump: tuple[float, float, float] | None = None,
        distractors: int = 0,
        **kwargs: Any,
    ) -> None:
        extra = ("image_size", "K", "camera_bump", "distractors")
        check_kwargs(type(self).__name__, kwargs, extra=extra)
        EzPickle.__init__(
            self,
            image_size=image_size,
            K=K,
            camera_bump=camera_bump,
            distractors=distractors,
            **kwargs,
        )
        plate = Plate(three_concavity_shape(), DARK)
        camera = check_pinhole_camera(image_size, K)
        fixed = place(check_distractors(distractors), camera)
        scene = build_pa10_scene((plate,), self.actuated, START_Q, camera, fixed)
        robot = PA10(scene.model, self.actuated, START_Q)
        bump = check_camera_bump(camera_bump)
        task = self.task_class(scene, robot, plate, Distractors(fixed, camera), bump)
        super().__init__(scene.model, robot, task, scene.camera, scene.camera_fps, **kwargs)


@documented(error_m="in m on the plate (about 1.9 mm per px)")
class PA10ShapeAlignEnv(ShapeEnv):
    """Align a planar free-form shape on a PA10's tool to a taught pose (thesis 4.4, 5.1.1).

    ## Description
    A Mitsubishi PA10-7C holds a dark plate with three concavities of different depths in front
    of its wrist; a fixed camera (eye-to-hand, the pose of thesis 5.1.1) sees it. Joints 2, 4
    and 6 (S2, E1, W1, the pitch joints) are actuated and move the plate in the robot xz-plane;
    the others are locked. The features s are the midpoints of the plate's three bitangents
    (thesis 4.4), ordered from the deepest concavity counter-clockwise; the goal s* is taught by
    showing (Starting State).

    $pa10_camera

    ```python
    import gymnasium as gym
    import uvs_gym

    env = gym.make("uvs_gym/PA10ShapeAlign-v0", features="pixels")
    obs, info = env.reset(seed=0, options={"teach_motion": (0.03, 0.0, 0.1, 1.0)})
    ```

    ## Action Space
    $pa10_xz_actions

    ## Observation Space
    $goal_layout

    $pa10_xz_encoders

    ``achieved_goal``: ``Box((6,), float64)``, the measured midpoints s (noisy in model mode,
    ``latency_frames`` old).
    $pa10_pixels

    | Num | Observation                                      | Unit |
    |-----|--------------------------------------------------|------|
    | 0   | x of bitangent 1's midpoint (deepest concavity)  | px   |
    | 1   | y of bitangent 1's midpoint                      | px   |
    | 2   | x of bitangent 2's midpoint (counter-clockwise)  | px   |
    | 3   | y of bitangent 2's midpoint                      | px   |
    | 4   | x of bitangent 3's midpoint                      | px   |
    | 5   | y of bitangent 3's midpoint                      | px   |

    ``desired_goal``: ``Box((6,), float64)``, the taught midpoints s*, in the same order and
    with the same bounds; constant over the episode.

    ## Rewards
    $rewards

    ## Starting State
    The arm starts at rest at joints (0, -50.9, 0, 97.6, 0, -46.7, 0) deg, the plate centred in
    the image. The goal is taught by showing (thesis 5.1.1): from the start pose the plate moves
    with random V_x in +-0.06 m/s, V_z in +-0.05 m/s and Omega_y in +-0.25 rad/s for 0.5-1.5 s
    (poses that leave the shape less than 8 px inside the image are redrawn); s* is measured
    there by the env's own feature route (the camera pipeline in pixel mode; in model mode the
    mean of 30 noisy frames, 1 s of teaching), and the arm returns to the start. The draws use
    the env's random generator (``reset(seed=...)``).

    ## Reset Options
    ``env.reset(options={...})`` takes:

    | Option         | Type     | Default       | Description                                  |
    |----------------|----------|---------------|----------------------------------------------|
    | `start_q`      | (3,) rad | plate centred | start at rest at these joint 2, 4, 6 angles  |
    | `goal_q`       | (3,) rad | taught        | teach s* at these joint 2, 4, 6 angles       |
    | `teach_motion` | (4,)     | random        | teach s* after (V_x, V_z, Omega_y, seconds)  |

    ``start_q`` must be within the joint limits and keep the shape in view; ``goal_q`` within
    the joint limits and keep the shape 8 px inside the image; ``teach_motion`` is finite, with
    seconds > 0, and moves from the start (``start_q`` if given) to such a pose. ``goal_q`` and
    ``teach_motion`` both set the goal: give one. Otherwise, or for an unknown option,
    ValueError.

    ## Episode End
    ### Termination
    - The features are lost (``info["features_lost"]``): the shape's outline comes within 1 px
      of the image border or, in pixel mode, the pipeline does not find three bitangents.
    $success_ends

    ### Truncation
    After 600 steps (20 s), by the registered time limit.

    ## Arguments
    ``gym.make("uvs_gym/PA10ShapeAlign-v0", **kwargs)`` takes:

    $arguments

    $pa10_camera_note
    $camera_bump_note
    $distractors_note
    - ``features="model"`` projects the plate's tangent points through the true camera, takes
      their midpoints and adds Gaussian noise of std ``noise_px`` (any finite value >= 0),
      clipped to the sensor (-0.5 to W - 0.5 px, likewise in y), so ``achieved_goal`` stays in
      the observation space. ``"pixels"`` extracts the outline from the rendered image and
      computes its bitangents; ``noise_px`` has no effect there.
    $pa10_calibration_note
    $common_notes

    ## Info Keys
    $info_keys

    ## Version History
    * v0: initial release: model and pixel features, noise, latency, dropouts, calibration
      error, dense and sparse rewards, own cameras (``image_size``, ``K``), the reset options
      ``start_q``, ``goal_q`` and ``teach_motion``, and the sensor and scene views.
    """

    actuated = ACTUATED
    task_class = ShapeAlignTask
