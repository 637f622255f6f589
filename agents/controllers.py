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
``Kp = 4`` at 1X, thesis Table 5.3, would overshoot by 3x each frame); the per-task gains and
their measured margins are in docs/tuning.md#gains.

Episodes start by probing the Jacobian (thesis 5.2.1, ``agents.probing``) unless ``J0`` is
given.

Latency and dropped frames. The features seen at camera frame k show the robot at frame k - d
(``feature_delay`` = the camera's latency, told; the probe measures it and, where it finds
another, the episode runs on its measurement: ``agents.latency``); a frame without valid
features holds the last valid ones. The encoders are kept per camera frame, so each secant
pairs the feature change between two valid frames j < k with the joint step of the same frames:
``h_theta = theta_{k-d} - theta_{j-d}`` (``theta_{k-d} - theta_{k-d-1}`` without dropouts).

Prediction over the delay (``predictor=True``, a Smith predictor). The encoders are current,
the features are d frames old, so the law is fed the features predicted for now,

    s_hat_k = s_k + J_k (theta_k - theta_{k-d}),    e_hat_k = s_hat_k - s*_k,

in place of e_k in eq. 3.39 and 3.42. Without it a model-free tracker lags its target by the
d frames of latency (1 px at n_p = 1 px per frame); ``predictor=False`` is the thesis's law as
printed (the thesis's cameras had no latency to compensate).

Each frame's work beyond the estimate and the law is a pipeline of stages
(``agents.pipeline``), in this order: ``PlateFit`` (the plate model's levels, the
``ScrewEstimator`` only), ``Probing``, ``PlanarCarry`` (``planar_points``), ``JumpGuard``
(``agents.jumps``: zoom changes), ``JointGoal`` (the plate model's way out of the mirror),
``Predictor`` and ``Integral`` (``agents.terms``), ``TurnLimitedGoal`` (``agents.subgoal``)
and ``TiltSweep`` (``agents.flip``). :class:`ModelFreeAgent` takes them as given;
:class:`GaussNewtonAgent` and :class:`OptimalAgent` build them from keyword settings
(:func:`standard_stages`).
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from agents.base import Agent
from agents.estimators import JacobianEstimator
from agents.flip import TiltSweep, check_flip_px
from agents.jumps import (
    JUMP_PX,
    JUMP_RATIO,
    JUMP_SNR,
    JumpGuard,
    target_jump,
    target_step_kind,
)
from agents.laws import RCOND, GaussNewtonLaw, Law, OptimalLaw
from agents.pipeline import EXCITATION_SNR, Frame, Secant, ServoState, Stage, check_count
from agents.planar import PlanarCarry
from agents.probing import MOVE_FRAMES, SETTLE_FRAMES, Probing
from agents.screw import GoalModel, JointGoal, LevelModel, PlateFit
from agents.subgoal import TurnLimitedGoal
from agents.terms import Integral, Predictor

__all__ = [
    "EXCITATION_SNR",
    "JUMP_PX",
    "JUMP_RATIO",
    "JUMP_SNR",
    "MAX_GAP",
    "RCOND",
    "GaussNewtonAgent",
    "ModelFreeAgent",
    "OptimalAgent",
    "ServoState",
    "standard_stages",
    "target_jump",
    "target_step_kind",
]

FloatArray = NDArray[np.float64]

PROBE_FRACTION = 0.1  # default probe speed: this fraction of each axis's speed bound
MAX_GAP = 30  # frames without valid features after which no secant spans the gap


class ModelFreeAgent(Agent):
    """A model-free controller: an online Jacobian estimate, a pipeline of stages and a law.

    Args:
        estimator: a ``JacobianEstimator`` used as the template of every episode's estimator
            (deep-copied per episode and env).
        law: the control law (``agents.laws``: ``GaussNewtonLaw``, eq. 3.39, or
            ``OptimalLaw``, eq. 3.42).
        stages: the pipeline (``agents.pipeline.Stage``, one per name), run in this order;
            without ``J0`` it must hold a ``Probing`` stage, which starts the estimate.
        dt: camera period T = h_t (s).
        action_space: the env's action Box (actions are clipped into it).
        J0: initial Jacobian (m x n); None = probe it at the start of every episode.
        P0: initial covariance with ``J0`` (None: the estimator's default).
        feature_delay: frames by which the features lag the encoders (0 = thesis): each secant
            pairs the feature change of two valid frames j < k with the encoders of frames
            j - d and k - d. With a probe it is the prior the probe's measurement checks
            (``agents.probing``; a measured delay replaces it for the episode, with a
            warning); None: told nothing, the probe measures it (no warning).
        min_step_px: the estimator's ``min_step`` (no update for smaller joint steps) set per
            episode to the step that moves the features by this many px along the most
            sensitive axis of J0 (None: the estimator's own ``min_step``).

    Each frame (``agents.pipeline``): the frame's context, every stage's ``before_update``,
    the estimator's update with the frame's secant, every stage's ``after_update``, the law.
    """

    def __init__(
        self,
        estimator: JacobianEstimator,
        law: Law,
        stages: Sequence[Stage] = (),
        *,
        dt: float = 1.0 / 30.0,
        action_space: spaces.Box | None = None,
        J0: ArrayLike | None = None,
        P0: ArrayLike | None = None,
        feature_delay: int | None = 0,
        min_step_px: float | None = None,
    ) -> None:
        super().__init__(action_space)
        if not isinstance(estimator, JacobianEstimator):
            raise ValueError(f"estimator must be a JacobianEstimator, got {estimator!r}")
        if not (callable(getattr(law, "command", None)) and callable(getattr(law, "rate", None))):
            raise ValueError(f"law must have command(J, frame) and rate(n), got {law!r}")
        if not (np.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be a finite period > 0, got {dt!r}")
        check_count("feature_delay", feature_delay, 0, none=True)
        if min_step_px is not None and (
            isinstance(min_step_px, bool) or not np.isfinite(min_step_px) or min_step_px < 0
        ):
            raise ValueError(f"min_step_px must be a finite number >= 0, got {min_step_px!r}")
        self.stages = tuple(stages)
        names = [getattr(stage, "name", None) for stage in self.stages]
        if not all(isinstance(stage, Stage) for stage in self.stages):
            raise ValueError(f"stages must be agents.pipeline.Stage objects, got {names}")
        if len(set(names)) != len(names):
            raise ValueError(f"stages must have distinct names, got {names}")
        self.estimator_template = estimator
        self.law = law
        self.action_space = action_space
        self.dt = float(dt)
        self.J0 = None if J0 is None else np.array(J0, dtype=np.float64)
        self.P0 = None if P0 is None else np.array(P0, dtype=np.float64)
        probes = any(isinstance(stage, Probing) for stage in self.stages)
        if self.J0 is not None:
            copy.deepcopy(estimator).reset(self.J0, self.P0)  # validate now
            self._n_features, self._n_actions = self.J0.shape
            if probes:
                raise ValueError("J0 is given: the pipeline must not probe (drop its Probing)")
        elif not probes:
            raise ValueError("give J0, or a Probing stage (to probe the Jacobian)")
        if feature_delay is None and not probes:
            raise ValueError(
                "feature_delay must be an integer >= 0, got None: with J0 given there is no "
                "probe to measure it"
            )
        self.feature_delay = None if feature_delay is None else int(feature_delay)
        self.min_step_px = None if min_step_px is None else float(min_step_px)

    def with_stages(self, stages: Sequence[Stage]) -> ModelFreeAgent:
        """A model-free agent with this one's estimator, law, J0 and timing, and ``stages``
        (e.g. ``(*agent.stages, MyStage())``) as its pipeline."""
        return ModelFreeAgent(
            self.estimator_template,
            self.law,
            stages,
            dt=self.dt,
            action_space=self.action_space,
            J0=self.J0,
            P0=self.P0,
            feature_delay=self.feature_delay,
            min_step_px=self.min_step_px,
        )

    @property
    def estimator(self) -> JacobianEstimator:
        """The estimator of the current episode (the template before the first reset)."""
        return self._state.estimator if self._state is not None else self.estimator_template

    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        n = obs["observation"].size
        delay = self.feature_delay or 0  # told nothing: 0 until the probe measures it
        ep = ServoState(
            copy.deepcopy(self.estimator_template),
            deque(maxlen=delay + MAX_GAP + 1),
            self.law.rate(n),
            self.dt,
            self.min_step_px,
            delay=delay,
        )
        if self.J0 is not None:
            ep.estimator.reset(self.J0, self.P0)
            ep.started = True
            ep.excitation(self.J0)
        ep.memory = {stage.name: stage.new_state(obs, ep) for stage in self.stages}
        return ep

    def compute_action(
        self, state: ServoState, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        f = self._frame(state, obs, info)
        for stage in self.stages:
            u = stage.before_update(f, state, state.memory[stage.name])
            if u is not None:
                return u
        self._update(f, state)
        for stage in self.stages:
            u = stage.after_update(f, state, state.memory[stage.name])
            if u is not None:
                return u
        return self.law.command(state.estimator.J, f)

    def _frame(
        self, ep: ServoState, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> Frame:
        """The frame's context: the error (eq. 3.27), the target's step and dynamic term (eq.
        3.56) and the secant over the frames the features came from (camera frames, so a
        dropped frame or the latency never pairs it with another joint step)."""
        q, s, sd = obs["observation"], obs["achieved_goal"], obs["desired_goal"]
        valid = info is None or bool(info.get("features_valid", True))
        ep.frame += 1
        ep.q_hist.append(q.copy())
        if valid:  # frames before the start show the start (the robot was at rest)
            ep.seen = max(ep.frame - ep.delay, 0)
        f = Frame(q, s, sd, s - sd, valid, self.dt, ep.t, self.dt)
        ep.t += self.dt
        if valid and ep.prev_e is not None and ep.prev_sd is not None:
            f.h_t = f.t - ep.prev_t
            step = sd - ep.prev_sd
            if np.any(step != 0):
                f.de_dt = -step / f.h_t  # eq. 3.56
            f.step = step / max(round(f.h_t / self.dt), 1)  # per frame, after dropped frames
            f.before = ep.last_step
            q_now, q_then = ep.q_at(ep.seen), ep.q_at(ep.prev_seen)
            if q_now is not None and q_then is not None:
                f.secant = Secant(q_now - q_then, f.e - ep.prev_e, f.de_dt, f.h_t)
        return f

    @staticmethod
    def _update(f: Frame, ep: ServoState) -> None:
        """The estimator's update with the frame's secant (unless a stage refused it), and
        this frame's features remembered as the next secant's start."""
        if f.secant is not None:
            sec = f.secant
            ep.estimator.update(sec.dq, sec.de, sec.de_dt, sec.h_t)
        if f.valid:
            if f.step is not None:
                ep.last_step = f.step
            ep.prev_e, ep.prev_sd, ep.prev_t = f.s - f.sd, f.sd, f.t
            ep.prev_seen = ep.seen


def standard_stages(
    estimator: JacobianEstimator,
    *,
    action_space: spaces.Box | None = None,
    J0: ArrayLike | None = None,
    probe_speed: ArrayLike | None = None,
    probe_frames: int = MOVE_FRAMES,
    settle_frames: int = SETTLE_FRAMES,
    probe_px: float | None = None,
    feature_delay: int | None = 0,
    predictor: bool = True,
    ki: float = 0.0,
    jump_px: float | None = JUMP_PX,
    jump_ratio: float = JUMP_RATIO,
    max_turn_deg: float | None = None,
    flip_px: float | None = None,
    planar_points: bool = False,
) -> tuple[Stage, ...]:
    """The pipeline from keyword settings (``GaussNewtonAgent``'s arguments), in order:
    ``PlateFit`` for an estimator that fits levels and ``JointGoal`` for one that names joint
    goals (``agents.screw``: the ``ScrewEstimator``), ``Probing`` without ``J0`` (at
    ``probe_speed``, default ``PROBE_FRACTION`` of the action bound), ``PlanarCarry`` with
    ``planar_points``, ``JumpGuard`` unless ``jump_px`` is None, ``Predictor`` with
    ``predictor``, ``Integral`` for ``ki != 0``, ``TurnLimitedGoal`` with ``max_turn_deg`` and
    ``TiltSweep`` with ``flip_px`` (those two for point features and a static target)."""
    for label, flag in (("predictor", predictor), ("planar_points", planar_points)):
        if not isinstance(flag, bool | np.bool_):
            raise ValueError(f"{label} must be True or False, got {flag!r}")
    check_count("probe_frames", probe_frames, 1)
    check_count("settle_frames", settle_frames, 0)
    check_count("feature_delay", feature_delay, 0, none=True)
    for label, w in (("probe_px", probe_px), ("jump_px", jump_px), ("jump_ratio", jump_ratio)):
        if w is not None and (isinstance(w, bool) or not np.isfinite(w) or w < 0):
            raise ValueError(f"{label} must be a finite number >= 0, got {w!r}")
    if max_turn_deg is not None and not (np.isfinite(max_turn_deg) and max_turn_deg > 0):
        raise ValueError(f"max_turn_deg must be a finite angle > 0 or None, got {max_turn_deg!r}")
    flip = check_flip_px(flip_px)
    stages: list[Stage] = [PlateFit()] if isinstance(estimator, LevelModel) else []
    if J0 is None:
        bounds = None if action_space is None else np.abs(np.asarray(action_space.high, float))
        if probe_speed is None:
            if action_space is None:
                raise ValueError("give J0, probe_speed or action_space (to probe the Jacobian)")
            probe_speed = PROBE_FRACTION * np.asarray(action_space.high, float)
        speed = np.asarray(probe_speed, float)
        stages.append(
            Probing(speed, int(probe_frames), int(settle_frames), probe_px, bounds, feature_delay)
        )
    if planar_points:
        stages.append(PlanarCarry())
    if jump_px is not None:
        stages.append(JumpGuard(jump_px, jump_ratio))  # holds for the episode's delay
    if isinstance(estimator, GoalModel):
        stages.append(JointGoal())
    if predictor:
        stages.append(Predictor())
    if ki:
        stages.append(Integral(ki))
    if max_turn_deg is not None:
        stages.append(TurnLimitedGoal(max_turn_deg))
    if flip is not None:
        stages.append(TiltSweep(flip))
    return tuple(stages)


class _FromSettings(ModelFreeAgent):
    """A model-free agent whose pipeline is built from keyword settings (:func:`standard_stages`;
    the arguments are ``ModelFreeAgent``'s and ``standard_stages``'s); the settings stay
    readable as attributes."""

    def __init__(
        self,
        estimator: JacobianEstimator,
        law: Law,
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
        feature_delay: int | None = 0,
        predictor: bool = True,
        ki: float = 0.0,
        rcond: float = RCOND,
        jump_px: float | None = JUMP_PX,
        jump_ratio: float = JUMP_RATIO,
        max_turn_deg: float | None = None,
        flip_px: float | None = None,
        planar_points: bool = False,
    ) -> None:
        if not isinstance(estimator, JacobianEstimator):
            raise ValueError(f"estimator must be a JacobianEstimator, got {estimator!r}")
        stages = standard_stages(
            estimator,
            action_space=action_space,
            J0=J0,
            probe_speed=probe_speed,
            probe_frames=probe_frames,
            settle_frames=settle_frames,
            probe_px=probe_px,
            feature_delay=feature_delay,
            predictor=predictor,
            ki=ki,
            jump_px=jump_px,
            jump_ratio=jump_ratio,
            max_turn_deg=max_turn_deg,
            flip_px=flip_px,
            planar_points=planar_points,
        )
        super().__init__(
            estimator,
            law,
            stages,
            dt=dt,
            action_space=action_space,
            J0=J0,
            P0=P0,
            feature_delay=feature_delay,
            min_step_px=min_step_px,
        )
        probe = next((stage for stage in self.stages if isinstance(stage, Probing)), None)
        self.probe_speed = None if probe is None else probe.speed
        self.probe_frames, self.settle_frames = int(probe_frames), int(settle_frames)
        self.probe_px = None if probe_px is None else float(probe_px)
        self.predictor, self.planar_points = bool(predictor), bool(planar_points)
        self.ki, self.rcond = float(ki), float(rcond)
        self.jump_px = None if jump_px is None else float(jump_px)
        self.jump_ratio = float(jump_ratio)
        self.max_turn = None if max_turn_deg is None else float(np.deg2rad(max_turn_deg))
        self.flip_px = check_flip_px(flip_px)


class GaussNewtonAgent(_FromSettings):
    """Dynamic Gauss-Newton controller, thesis eq. 3.39 (``agents.laws.GaussNewtonLaw``: ``kp``
    a rate in 1/s, ``feedforward`` how the dynamic term enters), on the pipeline of
    :func:`standard_stages`. Other arguments: ``ModelFreeAgent`` and ``standard_stages``."""

    def __init__(
        self,
        estimator: JacobianEstimator,
        kp: ArrayLike = 0.6,
        feedforward: bool = False,
        **kwargs: Any,
    ) -> None:
        law = GaussNewtonLaw(kp, feedforward, kwargs.get("rcond", RCOND))
        super().__init__(estimator, law, **kwargs)
        self.kp, self.feedforward = law.kp, law.feedforward


class OptimalAgent(_FromSettings):
    """Optimal controller, thesis eq. 3.42 (``agents.laws.OptimalLaw``: ``q`` weighs the squared
    pixel error, ``l`` the squared velocity; with the predictor L weighs the velocity beyond
    the target's feed-forward), on the pipeline of :func:`standard_stages`. Other arguments:
    ``ModelFreeAgent`` and ``standard_stages``."""

    def __init__(
        self,
        estimator: JacobianEstimator,
        q: ArrayLike = 1.0,
        l: ArrayLike = 1.0,  # noqa: E741  (the thesis's L, eq. 3.41-3.42)
        **kwargs: Any,
    ) -> None:
        predictor = kwargs.get("predictor", True)
        law = OptimalLaw(q, l, bool(predictor), kwargs.get("rcond", RCOND))
        super().__init__(estimator, law, **kwargs)
        self.q, self.l = law.q, law.l
