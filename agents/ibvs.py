"""Calibrated image-based visual servoing (thesis 3.1, eq. 3.14-3.26).

The only model-based agent: besides observations it reads the env's ``uvs_gym.Calibration``
at each reset (so ``calibration_error`` degrades it, as a coarse calibration does on a real
set-up).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from agents.base import Agent
from agents.controllers import JUMP_PX, target_jump
from agents.flip import TiltFlip, check_flip_px
from uvs_gym.calibration import Calibration
from uvs_gym.vision import point_interaction_matrix, velocity_transform

FloatArray = NDArray[np.float64]

INTERACTIONS = ("current", "desired", "mean")
RCOND = 1e-6  # pseudo-inverse cut-off relative to the largest singular value


class IBVSAgent(Agent):
    """IBVS, eq. 3.26 mapped to the actuated joints through the calibrated robot Jacobian:

        J = J_I T J_R,   theta_dot = -gain J^+ (s - s*)

    - J_I (2N x 6): ``point_interaction_matrix`` at the features (eq. 3.19, 3.24), each point
      at its depth from the calibration (``calibration.depths``: per point where the
      calibration models the features' plane, from the nominal camera and the nominal
      kinematics at the encoder readings; else the nominal depth ``depth_m``); evaluated at
      the current features s, at the desired s*, or the mean of both (``interaction``). The
      goal pose's depths are unknown (its joint angles are): s* takes the depths of its rays
      on the current plane;
    - T (6 x 6): robot-to-camera screw transform of eq. 3.22 from the calibration's R, t;
    - J_R (6 x n): ``calibration.jacobian(q)``, the robot screw of the actuated axes (eq. 3.3).

    Orthographic microscope (``calibration.pixel_size_m`` set): a point moving with V (robot
    frame) moves in the image by ``s_dot = (1 / pixel_size) [R_x; R_y] V`` (rows x, y of R),
    the same 2 x 3 block for every point; rotations are not modelled (the stages translate
    only), so J = blocks x the translational rows of J_R.

    ``gain`` (1/s, scalar or n x n) is the thesis's Lambda (0.3, thesis 5.1.1); the output is
    the joint VELOCITY theta_dot.

    Moving targets (``feedforward=True``, needs ``dt``): the tracking form of eq. 3.26,
    ``e_dot = -Lambda e`` with ``e_dot = J theta_dot + de/dt``, gives

        theta_dot = -J^+ (Lambda e + de/dt),   de/dt = -(s*_k - s*_{k-1}) / T,

    the calibrated feed-forward of the target's motion. A target step that differs from the
    last smooth one by more than ``jump_px`` (a zoom change, ``agents.controllers``) is not
    fed forward.

    ``calibration``: a ``Calibration``, or a function of the env's index (``env_index``: 0 for
    a single env, the sub-env's in a batch ``predict`` drives) returning its current one,
    called at each episode's start (``agents.make`` passes the env's: ``calibration_error``
    draws a new one at every reset, and each episode is servoed with its own).

    ``flip_px``: for a static target, sweep the tilt once to the other side when the error
    is mostly non-affine above this many px (the mirrored tilt of a plate, ``agents.flip``);
    None (default): never.
    """

    def __init__(
        self,
        calibration: Calibration | Callable[[int], Calibration],
        gain: float | FloatArray = 0.3,
        interaction: str = "current",
        *,
        action_space: spaces.Box | None = None,
        rcond: float = RCOND,
        feedforward: bool = False,
        dt: float | None = None,
        jump_px: float | None = JUMP_PX,
        flip_px: float | None = None,
    ) -> None:
        super().__init__(action_space)
        if not isinstance(feedforward, bool | np.bool_):
            raise ValueError(f"feedforward must be True or False, got {feedforward!r}")
        needs_dt = feedforward or flip_px is not None
        if needs_dt and (dt is None or not (np.isfinite(dt) and dt > 0)):
            raise ValueError(
                f"feedforward and flip_px need the camera period dt > 0, got dt={dt!r}"
            )
        self._source = calibration if callable(calibration) else None
        if interaction not in INTERACTIONS:
            raise ValueError(
                f"interaction={interaction!r} is not valid; choose one of {INTERACTIONS}"
            )
        g = np.asarray(gain, dtype=np.float64)
        if not np.all(np.isfinite(g)) or (g.ndim == 0 and g <= 0) or g.ndim > 2:
            raise ValueError(f"gain must be a finite scalar > 0 or an n x n matrix, got {gain!r}")
        self._use(calibration(0) if callable(calibration) else calibration)
        self.gain = g
        self.interaction = interaction
        self.rcond = float(rcond)
        self.feedforward = bool(feedforward)
        self.dt = None if dt is None else float(dt)
        self.jump_px = jump_px
        self.flip_px = check_flip_px(flip_px)

    def _use(self, calibration: object) -> None:
        """Make ``calibration`` the one the next episode starts with (``self.calibration``)."""
        if not isinstance(calibration, Calibration):
            raise ValueError(
                "calibration must be a uvs_gym.Calibration or a function returning one, "
                f"got {calibration!r}"
            )
        self.calibration = calibration
        self._T = velocity_transform(calibration.R, calibration.t)  # eq. 3.22

    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        if self._source is not None:
            self._use(self._source(self.env_index))
        flip = None
        if self.flip_px is not None:
            assert self.dt is not None  # __init__ requires it with flip_px
            flip = TiltFlip(self.flip_px, self.dt)
        # the episode's calibration, and the target's last position and step (feed-forward)
        return _Target(flip=flip, calibration=self.calibration, T=self._T)

    def image_jacobian(self, q: FloatArray, s: FloatArray, s_star: FloatArray) -> FloatArray:
        """J_I T (2N x 6) at joint angles ``q``: feature motion per robot-frame screw
        (V, Omega) (eq. 3.19-3.24), with ``self.calibration``."""
        return self._image_jacobian(self.calibration, self._T, q, s, s_star)

    def _image_jacobian(
        self, c: Calibration, T: FloatArray, q: FloatArray, s: FloatArray, s_star: FloatArray
    ) -> FloatArray:
        if c.pixel_size_m is not None:  # orthographic microscope
            block = np.zeros((2, 6))
            block[:, :3] = c.R[:2] / c.pixel_size_m
            return np.tile(block, (s.size // 2, 1))

        def J_I(points: FloatArray) -> FloatArray:
            p = points.reshape(-1, 2)
            return point_interaction_matrix(p, c.depths(q, p), c.K)

        if self.interaction == "current":
            L = J_I(s)
        elif self.interaction == "desired":
            L = J_I(s_star)
        else:
            L = 0.5 * (J_I(s) + J_I(s_star))
        return L @ T  # J_I T (eq. 3.23)

    def jacobian(self, q: FloatArray, s: FloatArray, s_star: FloatArray) -> FloatArray:
        """The calibrated composite Jacobian ds/dq = J_I T J_R (m x n), with
        ``self.calibration``."""
        return self.image_jacobian(q, s, s_star) @ self.calibration.jacobian(q)

    def compute_action(
        self, state: Any, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        q, s, s_star = obs["observation"], obs["achieved_goal"], obs["desired_goal"]
        if s.size % 2:
            raise ValueError("IBVS needs point features (x1, y1, x2, y2, ...)")
        c = state.calibration  # this episode's
        J = self._image_jacobian(c, state.T, q, s, s_star) @ c.jacobian(q)
        gain = self.gain * np.eye(J.shape[1]) if self.gain.ndim == 0 else self.gain
        J_pinv = np.linalg.pinv(J, rcond=self.rcond)
        u = -gain @ J_pinv @ (s - s_star)  # eq. 3.26
        step = state.step(s_star)
        if state.flip is not None and (step is None or not np.any(step)):  # a static target
            sweep = state.flip.step(q, s, s - s_star, J, gain)  # agents.flip
            if sweep is not None:
                return sweep
        if self.feedforward and step is not None and not target_jump(step, state, self.jump_px):
            assert self.dt is not None
            u = u - J_pinv @ (-step / self.dt)  # -J^+ de/dt, de/dt = -(s*_k - s*_{k-1}) / T
        return u


@dataclass
class _Target:
    """An episode's calibration, the desired features of its last frame and their last
    smooth step."""

    calibration: Calibration
    T: FloatArray  # its robot-to-camera screw transform (eq. 3.22)
    last: FloatArray | None = None
    prev_step: FloatArray | None = None
    pending_step: FloatArray | None = None  # a candidate jump (controllers.target_step_kind)
    flip: TiltFlip | None = None  # the mirrored tilt's escape (``flip_px``, agents.flip)

    def step(self, s_star: FloatArray) -> FloatArray | None:
        """s*_k - s*_{k-1} (None on the first frame); remembers s*_k."""
        step = None if self.last is None else s_star - self.last
        self.last = s_star.copy()
        return step
