"""Model-free visual controllers on an online Jacobian estimate (thesis 3.2.2).

``GaussNewtonAgent`` (dynamic Gauss-Newton, eq. 3.39) and ``OptimalAgent`` (eq. 3.42) see only
observations: encoders theta_k, features s_k and desired features s*_k, plus the info flag
``features_valid`` when given. Each frame they

1. update the estimator with ``h_theta = theta_k - theta_{k-1}``, ``Delta e = e_k - e_{k-1}``
   and the dynamic term ``de/dt = -(s*_k - s*_{k-1}) / h_t`` (eq. 3.56; None when s* did not
   move), unless the features of this frame are not valid (the estimate is then held);
2. compute the joint velocity command from the current estimate.

Both output joint VELOCITIES (the env's action, axis units / s). The thesis's gains are rates
per second: eq. 3.39 is written for ``u = theta_dot`` and eq. 3.42 for ``u_k`` with the camera
period T in the model eq. 3.40, so no division by T is applied (a per-frame reading of
``Kp = 4`` at 1X, thesis Table 5.3, would overshoot by 3x each frame). See ``agents.factory``
for the per-task gains and the measured stability margin.

Episodes start by probing the Jacobian (thesis 5.2.1, ``agents.probing``) unless ``J0`` is
given.

Latency and dropped frames. The features seen at camera frame k show the robot at frame k - d
(``feature_delay`` = the camera's latency); a frame without valid features holds the last
valid ones. The encoders are kept per camera frame, so each secant pairs the feature change
between two valid frames j < k with the joint step of the same frames:
``h_theta = theta_{k-d} - theta_{j-d}`` (``theta_{k-d} - theta_{k-d-1}`` without dropouts).

Prediction over the delay (``predictor=True``, a Smith predictor). The encoders are current,
the features are d frames old, so the law is fed the features predicted for now,

    s_hat_k = s_k + J_k (theta_k - theta_{k-d}),    e_hat_k = s_hat_k - s*_k,

in place of e_k in eq. 3.39 and 3.42. Without it a model-free tracker lags its target by the
d frames of latency (1 px at n_p = 1 px per frame); ``predictor=False`` is the thesis's law as
printed (the thesis's cameras had no latency to compensate).

Discontinuities (a zoom change of the microscope). A zoom change scales the image about its
centre: the desired features jump at once (the goal is a physical point) and the measured ones
``feature_delay`` frames later (camera latency). Neither is a motion of the target, so:

- *target jump*: when the target's step per frame ``s*_k - s*_{k-1}`` (divided by the frames
  elapsed, after dropped frames) differs from its last smooth step by more than ``jump_px``
  (default 5 px) plus twice that step's length (a turn of the motion, a polyline's corner
  included, stays within it), the step is a candidate jump (``target_step_kind``): no
  dynamic term in the control law (and s*_{k+1} = s*_k for the optimal law) on that frame,
  and, for the ``feature_delay`` frames in which the error mixes old-zoom features with the
  new-zoom target, the agent holds the stage (zero velocity) instead of servoing on an error
  that is not there. The next step decides: nearer the candidate than the motion before it,
  the target has taken a new velocity (it started, or sped up; the hold ends and the
  detector re-anchors on it); nearer the motion before, the candidate was an isolated
  discontinuity and stays a jump. The estimator still gets the exact dynamic term (it
  removes the target's step from ``Delta e``, which is right whatever its size);
- *feature jump*: an innovation ``||Delta e - (de/dt) h_t - J h_theta||`` above
  ``jump_px + jump_ratio ||J h_theta||`` (more than 5 px plus twice the predicted motion: far
  beyond pixel noise) is taken for a jump of the sensor, not information about J: that update
  is skipped and the estimator restarted (``JacobianEstimator.restart``: covariance back to
  the probe's P0, pending step dropped), so RLS re-adapts to the new optics within a few moves
  while forgetting (0.96) discards the old ones. A jump lasts one frame: the frame after one
  is always used, so a J that is merely far off (3x after a 4x zoom) is corrected at once by
  the restarted RLS instead of being refused forever.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from agents.base import Agent
from agents.estimators import JacobianEstimator
from agents.flip import TiltFlip, check_flip_px
from agents.planar import MIN_POINTS, homography_transport
from agents.probing import MOVE_FRAMES, SETTLE_FRAMES, Probe, difference_noise
from agents.subgoal import turn_limited_goal

FloatArray = NDArray[np.float64]

PROBE_FRACTION = 0.1  # default probe speed: this fraction of each axis's speed bound
RCOND = 1e-6  # pseudo-inverse: singular values below RCOND x the largest count as zero
JUMP_PX = 5.0  # a target step or innovation this far (px) off the expected one is a jump
JUMP_RATIO = 2.0  # ... plus this many times the predicted motion ||J h|| (the last target step)
MAX_GAP = 30  # frames without valid features after which no secant spans the gap
EXCITATION_SNR = 3.0  # an update's feature motion >= this x the noise of a difference
JUMP_SNR = 4.0  # a feature jump's innovation >= this x the noise of a difference
GOAL_EVERY = 15  # frames between asking the estimator for a joint goal (static targets)
GOAL_TOL_RAD = 0.02  # a joint goal is reached within this in every joint
GOAL_MAX_FRAMES = 150  # ... or given up after this many frames of moving to it
MAX_GOALS = 2  # joint goals taken per episode at most


def _weight(name: str, w: ArrayLike, size: int) -> FloatArray:
    """A scalar, diagonal (size,) or full (size, size) weight as a (size, size) matrix."""
    a = np.asarray(w, dtype=np.float64)
    if a.ndim == 0:
        a = a * np.eye(size)
    elif a.ndim == 1 and a.shape == (size,):
        a = np.diag(a)
    if a.shape != (size, size) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite scalar, ({size},) or ({size}, {size})")
    return a


def _check_weight(name: str, w: ArrayLike, allow_zero: bool = False) -> ArrayLike:
    """``w`` as given if it is a real, finite scalar, vector (a diagonal) or matrix whose
    scalar or diagonal entries are > 0 (>= 0 with ``allow_zero``); a full matrix is taken as
    given. ValueError naming ``name`` otherwise (a string or a bool is not a weight)."""
    try:
        a = np.asarray(w)
    except ValueError:  # a ragged nesting
        a = np.asarray(None)
    if a.dtype.kind not in "iuf" or a.ndim > 2 or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be a finite scalar, vector or matrix, got {w!r}")
    if a.ndim < 2 and (np.any(a < 0) or (np.any(a == 0) and not allow_zero)):
        raise ValueError(f"{name} must be {'>= 0' if allow_zero else '> 0'}, got {w!r}")
    return w


class _StepMemory(Protocol):
    prev_step: FloatArray | None
    pending_step: FloatArray | None


StepKind = Literal["smooth", "jump", "retracted"]


def target_step_kind(step: FloatArray, memory: _StepMemory, jump_px: float | None) -> StepKind:
    """Classify the target's per-frame step ``s*_k - s*_{k-1}`` (the dynamic term of eq. 3.56
    times -h_t) against its recent motion, kept in ``memory``:

    - ``"jump"``: the step differs from the last smooth one (``memory.prev_step``, zero at
      first) by more than ``jump_px + JUMP_RATIO ||prev_step||`` (a turn of the motion, even
      a reversal, stays within it). It is kept as a candidate (``memory.pending_step``) until
      the next step decides it;
    - ``"retracted"``: the step after a candidate lies nearer the candidate than the motion
      before it: the target keeps its new motion (it started, sped up or turned), so the
      candidate was a velocity, not a jump; the detector re-anchors on the new motion;
    - ``"smooth"``: otherwise; a smooth step becomes the reference. A candidate followed by a
      step nearer the motion before it was an isolated discontinuity (a zoom change; a
      reference that jumps to a new segment) and stays a jump.

    ``jump_px`` None: every step is smooth.
    """
    pending, memory.pending_step = memory.pending_step, None
    if jump_px is None:
        memory.prev_step = step
        return "smooth"
    prev = np.zeros_like(step) if memory.prev_step is None else memory.prev_step
    if pending is not None and np.linalg.norm(step - pending) < np.linalg.norm(step - prev):
        memory.prev_step = step
        return "retracted"
    if float(np.linalg.norm(step - prev)) > jump_px + JUMP_RATIO * float(np.linalg.norm(prev)):
        memory.pending_step = step
        return "jump"
    memory.prev_step = step
    return "smooth"


def target_jump(step: FloatArray, memory: _StepMemory, jump_px: float | None) -> bool:
    """True when the target's step is a jump candidate (:func:`target_step_kind`), which is
    then no velocity to feed forward."""
    return target_step_kind(step, memory, jump_px) == "jump"


@dataclass
class ServoState:
    """Per-episode memory of a model-free agent. Frames count camera frames from the episode
    start (the first ``act``); the features seen at frame k show the robot at frame k - d."""

    estimator: JacobianEstimator
    probe: Probe | None
    q_hist: deque[FloatArray]  # encoders of the last frames, newest last (every frame)
    frame: int = -1  # the current frame
    seen: int = 0  # the frame whose robot state the current features show
    prev_seen: int | None = None  # ... the same for the last valid features used, e_{k-1}
    prev_e: FloatArray | None = None  # e_{k-1} of the last valid frame
    prev_sd: FloatArray | None = None  # s*_{k-1}
    prev_t: float = 0.0
    t: float = 0.0  # time since the episode start (frames x T)
    prev_step: FloatArray | None = None  # the target's last smooth step per frame
    pending_step: FloatArray | None = None  # ... a candidate jump the next step decides
    hold: int = 0  # frames left to hold still after a target jump
    n_target_jumps: int = 0  # target jumps seen this episode
    n_feature_jumps: int = 0  # feature jumps (estimator restarts) this episode
    jumped: bool = False  # the last update was a feature jump
    integral: Any = 0.0  # the integral of the (predicted) error, px s
    jump_px: float | None = None  # the innovation's jump threshold for this episode
    flip: TiltFlip | None = None  # the mirrored tilt's escape (``flip_px``)
    model_s: FloatArray | None = None  # the features the estimate refers to (planar_points)
    goal_q: FloatArray | None = None  # the estimator's joint goal being moved to
    goal_frames: int = 0  # frames moved towards it so far
    n_goals: int = 0  # joint goals taken this episode

    def q_at(self, frame: int | None) -> FloatArray | None:
        """The encoders at ``frame``, None when it is older than the history (or None)."""
        if frame is None:
            return None
        back = self.frame - frame
        return self.q_hist[-1 - back] if 0 <= back < len(self.q_hist) else None


class ModelFreeAgent(Agent):
    """Shared loop of the model-free controllers: probing, estimation, then a control law.

    Args:
        estimator: a ``JacobianEstimator`` used as the template of every episode's estimator
            (deep-copied per episode and env).
        dt: camera period T = h_t (s).
        action_space: the env's action Box (actions are clipped into it).
        J0: initial Jacobian (m x n); None = probe it at the start of every episode.
        P0: initial covariance with ``J0`` (None: the estimator's default).
        probe_speed: initial speed per axis for probing (scalar or (n,)); None = 10 % of the
            action bound (needs ``action_space``).
        probe_frames, settle_frames: probing schedule (``agents.probing``).
        probe_px: a probe move must shift the features by this many px; a smaller one is
            repeated faster, up to the action bound (None: no check).
        min_step_px: the estimator's ``min_step`` (no update for smaller joint steps) set per
            episode to the step that moves the features by this many px along the most
            sensitive axis of J0 (None: the estimator's own ``min_step``).
        feature_delay: frames by which the features lag the encoders (0 = thesis).
        predictor: feed the law the features predicted over the delay, ``s_k + J (theta_k -
            theta_{k-d})`` (a Smith predictor, module docstring); False = the thesis's law,
            on the features as seen.
        rcond: pseudo-inverse cut-off.
        jump_px, jump_ratio: thresholds of the discontinuity handling (module docstring);
            ``jump_px=None`` turns it off.
        max_turn_deg: for point features (x, y pairs) and a static target, servo on the
            goal turned so that at most this much of the in-plane turn is left
            (``agents.subgoal``); None (default): on s* itself.
        flip_px: for point features and a static target, sweep the tilt once to the other
            side when the error's non-affine part stays above this many px and half the
            error (the mirrored tilt of a plate, ``agents.flip``); None (default): never.
        planar_points: the features are the image points (x, y pairs, at least 4) of one
            plane: the estimate is carried along as they move, by the plane's homography
            fields (``agents.planar``), to the middle of each secant before its update and
            to the features seen after it, so a turn or shift of the plane in view needs no
            re-learning; False (default): the estimate stays where it was learnt.

    For a static target the agent asks the estimator every ``GOAL_EVERY`` frames for a joint
    goal (``JacobianEstimator.joint_goal``: the secant estimators have none, the
    ``ScrewEstimator`` names one where its model sees the law heading for a local minimum,
    the mirrored tilt); it then moves there at the law's rate ``Kp (theta_goal - theta)`` until
    every joint is within ``GOAL_TOL_RAD`` (or ``GOAL_MAX_FRAMES`` have passed), at most
    ``MAX_GOALS`` times an episode, and servos on from there.
    """

    def __init__(
        self,
        estimator: JacobianEstimator,
        *,
        dt: float = 1.0 / 30.0,
        action_space: spaces.Box | None = None,
        J0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        probe_speed: ArrayLike | None = None,
        probe_frames: int = MOVE_FRAMES,
        settle_frames: int = SETTLE_FRAMES,
        probe_px: float | None = None,
        min_step_px: float | None = None,
        feature_delay: int = 0,
        predictor: bool = True,
        ki: float = 0.0,
        rcond: float = RCOND,
        jump_px: float | None = JUMP_PX,
        jump_ratio: float = JUMP_RATIO,
        max_turn_deg: float | None = None,
        flip_px: float | None = None,
        planar_points: bool = False,
    ) -> None:
        super().__init__(action_space)
        if not isinstance(estimator, JacobianEstimator):
            raise ValueError(f"estimator must be a JacobianEstimator, got {estimator!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite period > 0, got {dt!r}")
        for name, v, low in (
            ("probe_frames", probe_frames, 1),
            ("settle_frames", settle_frames, 0),
            ("feature_delay", feature_delay, 0),
        ):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {v!r}")
        for label, flag in (("predictor", predictor), ("planar_points", planar_points)):
            if not isinstance(flag, bool | np.bool_):
                raise ValueError(f"{label} must be True or False, got {flag!r}")
        self.estimator_template = estimator
        self.dt = float(dt)
        self.J0 = None if J0 is None else np.array(J0, dtype=np.float64)
        self.P0 = None if P0 is None else np.array(P0, dtype=np.float64)
        if self.J0 is not None:
            copy.deepcopy(estimator).reset(self.J0, self.P0)  # validate now
            self._n_features, self._n_actions = self.J0.shape
        if probe_speed is None and self.J0 is None:
            if self._bounds is None:
                raise ValueError("give J0, probe_speed or action_space (to probe the Jacobian)")
            probe_speed = PROBE_FRACTION * self._bounds[1]
        self.probe_speed = None if probe_speed is None else np.asarray(probe_speed, float)
        if self.probe_speed is not None and (
            not np.all(np.isfinite(self.probe_speed)) or np.any(self.probe_speed == 0)
        ):
            raise ValueError(f"probe_speed must be finite and non-zero, got {probe_speed!r}")
        self.probe_frames, self.settle_frames = int(probe_frames), int(settle_frames)
        self.feature_delay = int(feature_delay)
        self.predictor = bool(predictor)
        self.ki = float(ki)
        self.rcond = float(rcond)
        checks: tuple[tuple[str, float | None], ...] = (
            ("probe_px", probe_px),
            ("min_step_px", min_step_px),
            ("jump_px", jump_px),
            ("jump_ratio", jump_ratio),
        )
        for label, w in checks:
            if w is not None and (isinstance(w, bool) or not np.isfinite(w) or w < 0):
                raise ValueError(f"{label} must be a finite number >= 0, got {w!r}")
        self.probe_px = None if probe_px is None else float(probe_px)
        self.min_step_px = None if min_step_px is None else float(min_step_px)
        self.jump_px = None if jump_px is None else float(jump_px)
        self.jump_ratio = float(jump_ratio)
        if max_turn_deg is not None and not (np.isfinite(max_turn_deg) and max_turn_deg > 0):
            raise ValueError(
                f"max_turn_deg must be a finite angle > 0 or None, got {max_turn_deg!r}"
            )
        self.max_turn = None if max_turn_deg is None else float(np.deg2rad(max_turn_deg))
        self.flip_px = check_flip_px(flip_px)
        self.planar_points = bool(planar_points)

    @property
    def estimator(self) -> JacobianEstimator:
        """The estimator of the current episode (the template before the first reset)."""
        return self._state.estimator if self._state is not None else self.estimator_template

    # -- per-episode state -----------------------------------------------------------------
    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        m = obs["achieved_goal"].size
        if self.planar_points and (m % 2 or m < 2 * MIN_POINTS):
            raise ValueError(
                f"planar_points needs point features, (x, y) pairs of at least {MIN_POINTS} "
                f"points; this env has {m} feature values"
            )
        est = copy.deepcopy(self.estimator_template)
        probe = None
        if self.J0 is not None:
            est.reset(self.J0, self.P0)
        else:
            assert self.probe_speed is not None
            n = obs["observation"].size
            speed = np.broadcast_to(self.probe_speed, (n,)).astype(float)
            bound = None if self._bounds is None else np.abs(self._bounds[1])
            probe = Probe(
                speed,
                self.probe_frames,
                self.settle_frames,
                self.probe_px,
                bound,
                delay=self.feature_delay,
            )
        state = ServoState(est, probe, deque(maxlen=self.feature_delay + MAX_GAP + 1))
        state.jump_px = self.jump_px
        if self.flip_px is not None:
            state.flip = TiltFlip(self.flip_px, self.dt)
        if self.J0 is not None:
            self._set_thresholds(state, self.J0)
            if self.planar_points:
                state.model_s = obs["achieved_goal"].copy()
        return state

    def _set_thresholds(self, state: ServoState, J0: FloatArray, noise_px: float = 0.0) -> None:
        """Thresholds from the image: ``min_step`` = the joint step moving the features
        ``max(min_step_px, EXCITATION_SNR x sigma sqrt(2 m))`` along J0's most sensitive axis
        (its largest column norm), so an update's secant stands above the noise of a feature
        difference; the innovation's jump threshold likewise at least ``JUMP_SNR`` times it."""
        noise = difference_noise(noise_px, J0.shape[0])
        if self.jump_px is not None:
            state.jump_px = max(self.jump_px, JUMP_SNR * noise)
        if self.min_step_px is not None:
            gain = float(np.max(np.linalg.norm(J0, axis=0)))
            if gain > 0 and np.isfinite(gain):
                px = max(self.min_step_px, EXCITATION_SNR * noise)
                state.estimator.min_step = px / gain

    def compute_action(
        self, state: ServoState, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        q, s, sd = obs["observation"], obs["achieved_goal"], obs["desired_goal"]
        e = s - sd  # eq. 3.27
        valid = info is None or bool(info.get("features_valid", True))
        state.frame += 1
        state.q_hist.append(q.copy())
        if valid:  # frames before the start show the start (the robot was at rest)
            state.seen = max(state.frame - self.feature_delay, 0)
            state.estimator.observe(self._q_seen(state), s)
        t = state.t
        state.t += self.dt
        if state.probe is not None:
            u = state.probe.step(q, s, valid)
            if u is not None:
                return u
            J0, P0 = state.probe.result()
            # The estimator starts from the probe's data covariance (DQ^T DQ)^-1, in the axes'
            # units, so its gain is right on any scale (a fixed p0 = 1e4 / rad^2 would freeze
            # an RLS on a stage whose probe moves are 1e-5 m), and from the measured noise.
            moved = bool(np.isfinite(P0).all())  # False: the probe did not move the axes
            state.estimator.match_noise(state.probe.noise_px)
            state.estimator.start(J0, P0 if moved else None)
            self._set_thresholds(state, J0, state.probe.noise_px)
            state.probe = None
            state.prev_e = None
            if self.planar_points:
                state.model_s = s.copy()  # J0: the probe's moves about the features now
        de_dt = None
        jump = False
        before: FloatArray | None = None
        h_t = self.dt
        if valid:
            if state.model_s is not None:  # the secant runs from model_s to s
                self._carry(state, 0.5 * (state.model_s + s))
            if state.prev_e is not None and state.prev_sd is not None:
                h_t = t - state.prev_t
                step_sd = sd - state.prev_sd
                if np.any(step_sd != 0):
                    de_dt = -step_sd / h_t  # eq. 3.56
                # per frame: after dropped frames the step spans them all
                step_sd = step_sd / max(round(h_t / self.dt), 1)
                before, candidate = state.prev_step, state.pending_step
                kind = target_step_kind(step_sd, state, self.jump_px)
                jump = kind == "jump"
                if kind == "retracted":  # the candidate was the target's new velocity
                    before = candidate
                    state.n_target_jumps -= 1
                    state.hold = 0
                # h_theta over the frames the feature change came from (camera frames, so a
                # dropped frame or the latency never pairs it with another joint step)
                q_now, q_then = state.q_at(state.seen), state.q_at(state.prev_seen)
                if q_now is not None and q_then is not None:
                    self._estimate(state, q_now - q_then, e - state.prev_e, de_dt, h_t)
                if jump:
                    state.n_target_jumps += 1
                    state.hold = self.feature_delay
            state.prev_e, state.prev_sd, state.prev_t = e, sd, t
            state.prev_seen = state.seen
            if state.model_s is not None:
                self._carry(state, s)
        if jump:
            de_dt = None  # a jump of s* is not a target velocity (module docstring)
        if state.hold > 0:
            state.hold -= 1  # the features still show the old optics: wait for the camera
            return np.zeros(q.size)
        state.estimator.move_to(q)
        if de_dt is None and not jump:
            u = self._joint_goal(state, q, sd)
            if u is not None:
                return u
        J = state.estimator.J
        if self.predictor:
            e = e + J @ (q - self._q_seen(state))  # the features now, not d frames ago
            if de_dt is not None and before is not None:  # the target's next step, extrapolated
                de_dt = de_dt + (de_dt + before / self.dt)  # -(2 step_k - step_{k-1}) / T
        if self.ki:
            state.integral = state.integral + e * self.dt
            e = e + self.ki * state.integral
        if self.max_turn is not None and de_dt is None and e.size % 2 == 0:
            goal = turn_limited_goal(e + sd, sd, self.max_turn)  # agents.subgoal
            e, sd = e + sd - goal, goal
        if state.flip is not None and de_dt is None and e.size % 2 == 0:
            sweep = state.flip.step(q, e + sd, e, J, self._rate(q.size))  # agents.flip
            if sweep is not None:
                return sweep
        return self._law(J, e, sd, de_dt, state)

    def _joint_goal(self, state: ServoState, q: FloatArray, sd: FloatArray) -> FloatArray | None:
        """The move to the estimator's joint goal (``JacobianEstimator.joint_goal``, asked every
        ``GOAL_EVERY`` frames), at the law's rate in joint space; None for the law."""
        if state.goal_q is None and state.n_goals < MAX_GOALS and state.frame % GOAL_EVERY == 0:
            state.goal_q = state.estimator.joint_goal(q, sd)
            state.goal_frames = 0
            state.n_goals += state.goal_q is not None
        if state.goal_q is None:
            return None
        state.goal_frames += 1
        if np.max(np.abs(state.goal_q - q)) < GOAL_TOL_RAD or state.goal_frames > GOAL_MAX_FRAMES:
            state.goal_q = None
            if state.flip is not None:
                state.flip.errors.clear()  # the watch starts afresh where the move ended
                state.flip.na.clear()
            return None
        return np.asarray(self._rate(q.size) @ (state.goal_q - q))

    def _rate(self, n: int) -> FloatArray:
        """The law's joint-space rate (n x n): Kp, or 1/s for a law without one (optimal)."""
        return _weight("kp", getattr(self, "kp", 1.0), n)

    @staticmethod
    def _carry(state: ServoState, s: FloatArray) -> None:
        """Carry the estimate from the features ``state.model_s`` to ``s`` (planar_points;
        where the points lie in a line there is no transport and the estimate stays)."""
        assert state.model_s is not None
        T = homography_transport(state.model_s, s)
        if T is not None:
            state.estimator.transport(T)
        state.model_s = s.copy()

    def _q_seen(self, state: ServoState) -> FloatArray:
        """The encoders at the frame the features show (the oldest kept if beyond history)."""
        q = state.q_at(state.seen)
        return state.q_hist[0] if q is None else q

    def _estimate(
        self,
        state: ServoState,
        dq: FloatArray,
        de: FloatArray,
        de_dt: FloatArray | None,
        h_t: float,
    ) -> None:
        """One estimator update, or a restart when the innovation is a feature jump."""
        if state.jump_px is not None:
            J = state.estimator.J
            target = 0.0 if de_dt is None else de_dt * h_t
            innovation = float(np.linalg.norm(de - target - J @ dq))
            limit = state.jump_px + self.jump_ratio * float(np.linalg.norm(J @ dq))
            if innovation > limit and not state.jumped:
                state.n_feature_jumps += 1
                state.jumped = True
                state.estimator.restart()
                return
        state.jumped = False  # a jump lasts one frame: a second large innovation is data
        state.estimator.update(dq, de, de_dt, h_t)

    def _law(
        self,
        J: FloatArray,
        e: FloatArray,
        sd: FloatArray,
        de_dt: FloatArray | None,
        state: ServoState,
    ) -> FloatArray:
        raise NotImplementedError


class GaussNewtonAgent(ModelFreeAgent):
    """Dynamic Gauss-Newton controller, thesis eq. 3.39:

        u_{k+1} = theta_dot = -Kp J_k^+ (e_k + (de_k/dt) h_t)

    ``J_k^+`` is numpy.linalg.pinv of the estimate; ``de/dt`` the dynamic term of eq. 3.56.
    The output is the joint VELOCITY theta_dot (axis units / s); ``kp`` is a rate in 1/s
    (scalar or n x n matrix), the thesis's Kp (0.6 on the PA10, thesis 5.1.1).

    ``feedforward``: how the dynamic term enters. False (default) is eq. 3.39 literally: the
    error predicted one camera period ahead, scaled by Kp like the error, so with Kp in 1/s
    only ``Kp h_t`` (2 % on the PA10) of the target's velocity is fed forward and a P loop
    lags a moving target by about ``v / Kp`` (30 px/s / 0.6/s = 50 px). True predicts the
    error over the loop's own time constant 1/Kp instead of h_t (eq. 3.38 divided by h_t, the
    continuous-time form of the dynamic Newton step):

        theta_dot = -J_k^+ (Kp e_k + de_k/dt)

    i.e. the full target velocity fed forward; the two agree for a static target. Other
    arguments: ``ModelFreeAgent``.
    """

    def __init__(
        self,
        estimator: JacobianEstimator,
        kp: ArrayLike = 0.6,
        feedforward: bool = False,
        **kwargs: Any,
    ) -> None:
        super().__init__(estimator, **kwargs)
        self.kp = _check_weight("kp", kp)
        if not isinstance(feedforward, bool | np.bool_):
            raise ValueError(f"feedforward must be True or False, got {feedforward!r}")
        self.feedforward = bool(feedforward)

    def _law(
        self,
        J: FloatArray,
        e: FloatArray,
        sd: FloatArray,
        de_dt: FloatArray | None,
        state: ServoState,
    ) -> FloatArray:
        Kp = _weight("kp", self.kp, J.shape[1])
        J_pinv = np.linalg.pinv(J, rcond=self.rcond)
        if de_dt is None:
            return -Kp @ J_pinv @ e  # eq. 3.39, static target
        if self.feedforward:
            return -Kp @ J_pinv @ e - J_pinv @ de_dt  # -J^+ (Kp e_k + de_k/dt)
        return -Kp @ J_pinv @ (e + de_dt * self.dt)  # eq. 3.39: -Kp J^+ (e_k + de/dt h_t)


class OptimalAgent(ModelFreeAgent):
    """Optimal controller, thesis eq. 3.42 (minimises eq. 3.41 on the model eq. 3.40):

        u_k = -(T J^T Q T J + L)^-1 T J^T Q (s_k - s*_{k+1})

    with T the camera period and s*_{k+1} = 2 s*_k - s*_{k-1} the linearly predicted next
    target (s*_k for a static one). ``u_k`` is the joint VELOCITY (axis units / s) and the
    thesis law gives it directly (T enters through the model eq. 3.40). ``q`` (m x m) weighs
    the squared pixel error, ``l`` (n x n) the squared velocity (u^T L u); each a scalar, a
    diagonal (vector) or a full matrix. Other arguments: ``ModelFreeAgent``.
    """

    def __init__(
        self,
        estimator: JacobianEstimator,
        q: ArrayLike = 1.0,
        l: ArrayLike = 1.0,  # noqa: E741  (the thesis's L, eq. 3.41-3.42)
        **kwargs: Any,
    ) -> None:
        super().__init__(estimator, **kwargs)
        self.q = _check_weight("q", q)
        self.l = _check_weight("l", l, allow_zero=True)

    def _law(
        self,
        J: FloatArray,
        e: FloatArray,
        sd: FloatArray,
        de_dt: FloatArray | None,
        state: ServoState,
    ) -> FloatArray:
        T = self.dt
        m, n = J.shape
        Q, L = _weight("q", self.q, m), _weight("l", self.l, n)
        sd_next = sd if de_dt is None else sd - de_dt * T  # s*_{k+1} = s*_k + (s*_k - s*_{k-1})
        s = e + sd
        A = T * J.T @ Q @ (T * J) + L  # T J^T Q T J + L (eq. 3.42)
        b = T * J.T @ Q @ (sd_next - s)  # -T J^T Q (s_k - s*_{k+1})
        if self.predictor and de_dt is not None:  # L weighs u - u_ff, u_ff = -J^+ de/dt
            b = b + L @ np.linalg.pinv(J, rcond=self.rcond) @ -de_dt
        u = np.linalg.lstsq(A, b, rcond=self.rcond)[0]
        return np.asarray(u, dtype=np.float64)  # eq. 3.42
