"""PA10ShapeAlign6D-v0: align a free-form plate in six degrees of freedom by its bitangent
points, put in correspondence through the canonical frame (thesis 4.3.2, 4.4)."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from uvs_gym.calibration import Calibration
from uvs_gym.envs.docs import documented
from uvs_gym.envs.shape_align import BitangentTask, ShapeEnv
from uvs_gym.envs.task import TaskContext
from uvs_gym.vision import order_by_canonical_frame

FloatArray = NDArray[np.float64]

ACTUATED = (0, 1, 2, 3, 4, 5)  # joints 1-6 (S1 to W1); W2 is held
TURN_MAX_DEG = 90.0  # in-plane turn of the taught pose about the plate's normal
TILT_MAX_DEG = 25.0  # tilt of the taught pose out of the image plane
SHIFT_MAX_M = np.array([0.06, 0.05, 0.05])  # |x|, |y| (towards the camera), |z| in the robot frame
# The canonical-frame mismatch (``vision.canonical_mismatch``) above which the bitangents found
# on an image are not the plate's in any order: a wrong cyclic order of the plate scores about
# 0.09, the right one 1e-8 on the exact outline and below 1e-3 on rendered images (measured).
MAX_MISMATCH = 0.02


def _rotation(axis: FloatArray, angle: float) -> FloatArray:
    """Rotation matrix of ``angle`` rad about the unit ``axis`` (Rodrigues)."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    return np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k)


class ShapeAlign6DTask(BitangentTask):
    """The six tangent points of a plate's three bitangents as features (12 values), and a
    taught pose displaced in all six degrees of freedom.

    Model features: the plate's tangent points projected through the true camera (projective
    invariants, thesis 4.2.1), in a fixed order: the order ``bitangents`` gives at the start
    pose. Pixel features: ``shape_contour`` and ``bitangents`` on the rendering, then put in
    that order by ``order_by_canonical_frame`` against the plate's own tangent points (a
    homography maps those to the image, so their canonical-frame configuration, eq. 4.10-4.11,
    is the one every view shows): the order survives perspective and any in-plane turn.
    """

    features_per_bitangent = 4
    features = "plane-points"

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._reference = self._tangents[:, :2].copy()  # plate (u, v), in the task's order

    def from_tangents(self, pixels: FloatArray) -> FloatArray:
        return pixels.ravel()

    def from_segments(self, segments: FloatArray) -> FloatArray | None:
        ordered, mismatch = order_by_canonical_frame(segments, self._reference)
        return ordered.ravel() if mismatch <= MAX_MISMATCH else None

    def from_tangent_jacobian(self, jacobian: FloatArray) -> FloatArray:
        return jacobian.reshape(self.n_features, -1)

    def calibration(self) -> Calibration:
        """The coarse calibration with each point's depth on the plate's nominal plane."""
        return self.scene.calibration(self.robot, face=self.front)

    def taught_pose(
        self, start: FloatArray, shift: FloatArray, turn: float, tilt: float, tilt_axis: float
    ) -> FloatArray | None:
        """Joint angles of joints 1-6 that move the plate from its pose at ``start``: its
        centre by ``shift`` (m, robot frame), turned by ``turn`` rad about its normal, then
        tilted by ``tilt`` rad about the axis in its plane at ``tilt_axis`` rad from its u
        axis. None where the pose is out of reach."""
        body = self.scene.plate_body
        centre, axes = self.robot.pose(start, body)
        u, v, normal = axes.T
        across = np.cos(tilt_axis) * u + np.sin(tilt_axis) * v
        rotation = _rotation(across, tilt) @ _rotation(normal, turn) @ axes
        return self.robot.pose_ik(centre + shift, rotation, body, start)

    def teach_default(self, ctx: TaskContext, options: dict[str, Any], start: FloatArray) -> None:
        """Teach s* at a random pose: a shift within ``SHIFT_MAX_M``, an in-plane turn within
        +-``TURN_MAX_DEG`` and a tilt up to ``TILT_MAX_DEG`` about a random in-plane axis;
        redrawn until it is reachable and keeps the shape in view."""
        for _ in range(100):
            shift = ctx.rng.uniform(-SHIFT_MAX_M, SHIFT_MAX_M)
            turn = np.deg2rad(ctx.rng.uniform(-TURN_MAX_DEG, TURN_MAX_DEG))
            tilt = np.deg2rad(ctx.rng.uniform(0.0, TILT_MAX_DEG))
            q = self.taught_pose(start, shift, turn, tilt, ctx.rng.uniform(0.0, 2 * np.pi))
            if q is not None and self.teach(ctx, q):
                return
        raise RuntimeError("no taught pose is reachable and keeps the shape in view")


@documented(error_m="in m at the plate's depth (about 1.9 mm per px)")
class PA10ShapeAlign6DEnv(ShapeEnv):
    """Align a planar free-form shape on a PA10's tool to a taught pose in six degrees of
    freedom, by its bitangent points (thesis 3.1 eq. 3.24, 4.2.1, 4.3.2, 4.4).

    ## Description
    The cell of ``PA10ShapeAlign-v0`` (a dark plate with three concavities of different depths
    on the PA10-7C's tool, the thesis's eye-to-hand camera), with joints 1-6 (S1, S2, S3, E1,
    E2, W1) actuated and W2 held: the plate moves in all six degrees of freedom. The features s
    are the six tangent points of its three bitangents (thesis 4.4: bitangent points are
    projective invariants, exact under perspective where midpoints are not), in a fixed order
    (Observation Space); in pixel mode the points found on the image are put in that order
    through the canonical frame (eq. 4.10-4.11), so the order survives the tilt and any turn.
    The goal s* is taught by showing, at a pose tilted out of the image plane and turned in it
    (Starting State).

    $pa10_camera

    ```python
    import gymnasium as gym
    import uvs_gym

    env = gym.make("uvs_gym/PA10ShapeAlign6D-v0", features="pixels")
    obs, info = env.reset(seed=0)
    ```

    ## Action Space
    ``Box(-v_max, v_max, (6,), float32)``: velocity commands of joints 1-6, bounded by the
    PA10-7C's speed limits. Each joint is a velocity servo (a first-order lag, saturation at the
    joint's speed and torque limits).
    $action_checks

    | Num | Action                                    | Min   | Max  | Joint | Unit  |
    |-----|-------------------------------------------|-------|------|-------|-------|
    | 0   | angular velocity of joint 1 (shoulder)    | -1    | 1    | S1    | rad/s |
    | 1   | angular velocity of joint 2 (shoulder)    | -1    | 1    | S2    | rad/s |
    | 2   | angular velocity of joint 3 (upper arm)   | -2    | 2    | S3    | rad/s |
    | 3   | angular velocity of joint 4 (elbow)       | -2    | 2    | E1    | rad/s |
    | 4   | angular velocity of joint 5 (forearm)     | -2 pi | 2 pi | E2    | rad/s |
    | 5   | angular velocity of joint 6 (wrist)       | -2 pi | 2 pi | W1    | rad/s |

    ## Observation Space
    $goal_layout

    ``observation``: ``Box((6,), float64)``, the joint encoders, bounded by the joint limits
    (+-177, +-94, +-174, +-137, +-255 and +-165 deg) plus 5%, as MuJoCo's joint limits are soft.

    | Num | Observation      | Min   | Max  | Joint | Unit |
    |-----|------------------|-------|------|-------|------|
    | 0   | angle of joint 1 | -3.24 | 3.24 | S1    | rad  |
    | 1   | angle of joint 2 | -1.72 | 1.72 | S2    | rad  |
    | 2   | angle of joint 3 | -3.19 | 3.19 | S3    | rad  |
    | 3   | angle of joint 4 | -2.51 | 2.51 | E1    | rad  |
    | 4   | angle of joint 5 | -4.67 | 4.67 | E2    | rad  |
    | 5   | angle of joint 6 | -3.02 | 3.02 | W1    | rad  |

    ``achieved_goal``: ``Box((12,), float64)``, the measured tangent points s (noisy in model
    mode, ``latency_frames`` old).
    $pa10_pixels
    Bitangent 1 bridges the deepest concavity, 2 and 3 follow counter-clockwise as
    displayed at the start pose; within a bitangent, point a is where a counter-clockwise walk
    round the outline enters the concavity, b where it leaves it. These are the plate's own
    points: the order stays theirs however the plate turns.

    | Num | Observation                               | Unit |
    |-----|-------------------------------------------|------|
    | 0   | x of bitangent 1's point a                | px   |
    | 1   | y of bitangent 1's point a                | px   |
    | 2   | x of bitangent 1's point b                | px   |
    | 3   | y of bitangent 1's point b                | px   |
    | 4   | x of bitangent 2's point a                | px   |
    | 5   | y of bitangent 2's point a                | px   |
    | 6   | x of bitangent 2's point b                | px   |
    | 7   | y of bitangent 2's point b                | px   |
    | 8   | x of bitangent 3's point a                | px   |
    | 9   | y of bitangent 3's point a                | px   |
    | 10  | x of bitangent 3's point b                | px   |
    | 11  | y of bitangent 3's point b                | px   |

    ``desired_goal``: ``Box((12,), float64)``, the taught points s*, in the same order and
    with the same bounds; constant over the episode.

    ## Rewards
    $rewards

    ## Starting State
    The arm starts at rest at joints (0, -50.9, 0, 97.6, 0, -46.7, 0) deg, the plate centred in
    the image and facing the camera. The goal is taught by showing: the plate is moved from the
    start by a random shift of its centre (x within +-6 cm, y, towards the camera, within
    +-5 cm, z within +-5 cm, robot frame), a turn about its normal (in the image plane) within
    +-90 deg and a tilt out of the image plane of 0-25 deg about a random axis in its plane
    (poses out of reach or that leave the shape less than 8 px inside the image are redrawn);
    s* is measured there by the env's own feature route (the camera pipeline in pixel mode; in
    model mode the mean of 30 noisy frames, 1 s of teaching), and the arm returns to the start.
    The draws use the env's random generator (``reset(seed=...)``).

    ## Reset Options
    ``env.reset(options={...})`` takes:

    | Option    | Type     | Default       | Description                                   |
    |-----------|----------|---------------|-----------------------------------------------|
    | `start_q` | (6,) rad | plate centred | start at rest at these joint 1-6 angles       |
    | `goal_q`  | (6,) rad | taught        | teach s* at these joint 1-6 angles            |

    ``start_q`` must be within the joint limits and keep the shape in view; ``goal_q`` within
    the joint limits and keep the shape 8 px inside the image. Otherwise, or for an unknown
    option, ValueError.

    ## Episode End
    ### Termination
    - The features are lost (``info["features_lost"]``): the shape's outline comes within 1 px
      of the image border or, in pixel mode, the pipeline does not find three bitangents that
      match the plate's in some cyclic order (canonical-frame mismatch above 0.02).
    $success_ends

    ### Truncation
    After 1800 steps (60 s), by the registered time limit.

    ## Arguments
    ``gym.make("uvs_gym/PA10ShapeAlign6D-v0", **kwargs)`` takes:

    $arguments

    $pa10_camera_note
    $camera_bump_note
    $distractors_note
    - ``features="model"`` projects the plate's tangent points through the true camera and adds
      Gaussian noise of std ``noise_px`` (any finite value >= 0), clipped to the sensor (-0.5 to
      W - 0.5 px, likewise in y), so ``achieved_goal`` stays in the observation space.
      ``"pixels"`` extracts the outline from the rendered image, computes its bitangents and
      orders their points through the canonical frame; ``noise_px`` has no effect there.
    - ``calibration_error`` (>= 0): at each reset, ``env.unwrapped.calibration`` (the coarse
      calibration handed to model-based agents) has fx, fy, the depths, |t| and the robot
      Jacobian's translational rows each scaled by 1 +/- the error (random signs). Its robot
      Jacobian is the 6 x 6 screw Jacobian of joints 1-6 (eq. 3.3), and
      ``calibration.depths(q, pixels)`` gives each image point's depth: its ray from the
      nominal camera meets the plate's plane where the nominal kinematics put it at the
      encoders ``q`` (IBVS builds the 12 x 6 interaction matrix of eq. 3.24 with them).
    $common_notes

    ## Info Keys
    $info_keys

    ## Version History
    * v0: initial release: six joints, the six bitangent points as features, ordered through
      the canonical frame in pixel mode, a taught pose tilted and turned, per-point depths in
      the calibration; the arguments and views of ``PA10ShapeAlign-v0``.
    """

    actuated = ACTUATED
    task_class = ShapeAlign6DTask
