"""``agents.make(name, env, **params)``: an agent for an env, configured from the env itself.

The factory reads only what a user of the env could, and never ``env.spec`` (which an env
built without ``gym.make``, or unpickled, does not have): the env's servoing profile
(``uvs_gym.servoing_profile(env)``: platform, task kind, axes, camera period, latency, zoom),
``env.action_space`` (bounds, probe speed) and, for IBVS only, ``env.unwrapped.calibration``.
Where one of them is missing it raises; it never falls back to generic gains.

Names map to recipes in :data:`REGISTRY`: (controller class, estimator class, parameters the
name fixes). The parameters a name takes are those of its constructors' signatures, checked
when the recipe is made; the defaults per platform are in :func:`task_defaults`.

Gain mapping. Every gain is a rate in 1/s on a velocity command, ``theta_dot = -Kp J^+ e``:
the thesis writes eq. 3.39 for ``u = theta_dot`` and eq. 3.26 from ``e_dot = -Lambda e``, and
a per-frame reading (``theta_dot = -Kp J^+ e / T``) is impossible for the micro gains
(Kp = 4 per frame overshoots 3x each frame) and measured unstable for the PA10's Kp = 0.6
with the env's one frame of latency (2 of 5 seeds lost the shape). Read as 1/s, the micro
settling times follow: ln(33) / 4 = 0.9 s plus probing vs 1.6 s in Table 5.3. IBVS takes the
thesis's Lambda = 0.3/s on the PA10 (about 16 s from a 66 px error to 0.5 px, so the study's
alignment episodes last 20 s).
The optimal controller's Q and L are weights, not rates: per direction of J with singular
value sigma eq. 3.42 moves a fraction ``T^2 sigma^2 Q / (T^2 sigma^2 Q + L)`` of the error per
frame; on the PA10 (sigma = 90-770 px/rad) the thesis-like small L is near dead-beat and
oscillates with one frame of latency, so the factory takes Q = 1, L = 400 (rad/s)^-2 px^2;
in six DOF L = 4, or the plate's tilts (sigma = 2-12 px/rad) would barely move.

Micro stage: the thesis's gains by the profile's zoom (the nearest of 1X and 4X on a log
scale): Gauss-Newton Kp = 4/s at 1X and 2/s at 4X (Table 5.3), optimal Q = 0.9, L = 0.05 at 1X
and Q = 0.6, L = 0.4 at 4X (Table 5.4), IBVS (no thesis value) the Gauss-Newton rate. L needs
a unit mapping (:func:`micro_l`): u^T L u compares a velocity with the pixel error, and with
our m/s and J ~ 1.6e5 px/m the thesis's L is 1e-9 of ``T^2 J^T Q J`` (eq. 3.42 dead-beat,
unstable with one frame of latency). Read in the thesis's stage units, um per camera frame
(J in px/um: 0.16 at 1X, 0.65 at 4X), L is comparable to ``J^T Q J`` (0.024 at 1X, 0.25 at
4X): each frame removes ``J^T Q J / (J^T Q J + L)`` = 32 % (1X) and 38 % (4X) of the error,
nearly the same at both zooms, as the equal 1.6 s settling times of Table 5.4 say (L grows
8x for a 16x larger J^T J). So ``L_ours = L (T / 1 um)^2``.

Probing and excitation come from the image, not from a calibration: each probe move must
shift the features by ``probe_px`` (5 px on the stage, 3 px on the PA10; a smaller one is
repeated faster), starting at a fraction of the speed bound (a third on the stage, 5 px at 1X;
10 % on the PA10, 4-7 px), and the estimator's ``min_step`` is the joint step that moves the
features ``min_step_px`` along J0's most sensitive axis (3 px on the stage, 7 px on the PA10:
about 0.01 rad). The probe waits ``latency + 2`` frames after each move, so the latency and
the servo lag have passed before it reads the change. Zoom changes: ``agents.controllers``.

Moving targets (PA10Trajectory, MicroTrajectory): Gauss-Newton feeds the target's velocity
(dynamic term of eq. 3.56 from consecutive desired features) forward in full
(``feedforward=True``: ``theta_dot = -J^+ (Kp e + de/dt)``), forgetting 0.96; with eq. 3.39
read literally and Kp in 1/s only 2 % of the target velocity is fed forward and the PA10 lags
the 30 px/s circle by 30 px. IBVS gets the calibrated feed-forward of the target's motion.
``feature_delay`` is the profile's ``latency_frames``, and the model-free laws predict the
features over it (``predictor``) and take the tracking schedule below.

The ``-thesis`` names run eq. 3.39 (``rls-gauss-newton-thesis``: the dynamic term scaled by
``Kp h_t``) and eq. 3.42 (``rls-optimal-thesis``) with the RLS of eq. 3.54-3.55 as printed, at
the thesis's gains (Kp = 0.6/s on the PA10, thesis 5.1.2): no prediction over the latency, no
integral, no target-jump detector, no covariance clip, condition or excitation guard. What
they keep, because the simulation needs it to run at all, is :data:`THESIS_KEEPS`: the probe
for J0 and P0; secants aligned with the camera latency and spanning dropped frames; a
non-finite update refused; commands clipped to the speed limits; and for eq. 3.42 the next
target predicted from the last two.

Beyond the thesis, ``screw-gauss-newton`` is the Gauss-Newton law on the Jacobian of a
fitted plate model (``agents.screw``) with the 6-DOF settings below; it takes no
``planar_points`` (its model follows the points itself), and the study runs it only where
the features are the points of one plate (:data:`PLATE_ONLY`).

Agents from outside the project: :func:`register` adds a name whose factory
``factory(env, **params)`` returns an :class:`~agents.base.Agent`; installed packages add
names through the entry-point group ``uvs_gym.agents`` (each entry point a factory); and a
name ``"package.module:callable"`` imports that factory. :func:`check_agent` takes one step
with an agent, so a bad one fails, naming itself, before a study starts.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from agents.base import Agent
from agents.controllers import GaussNewtonAgent, ModelFreeAgent, OptimalAgent
from agents.estimators import (
    BroydenEstimator,
    JacobianEstimator,
    KalmanEstimator,
    RLSEstimator,
)
from agents.ibvs import IBVSAgent
from agents.probing import SETTLE_FRAMES
from agents.screw import ScrewEstimator
from uvs_gym.profile import ServoingProfile, servoing_profile

# Constructor arguments the factory fills itself, never a user parameter.
_BUILT = frozenset({"self", "estimator", "calibration", "action_space", "dt"})


@functools.cache
def _signature(cls: type) -> frozenset[str]:
    """The keyword parameters of ``cls(...)``, following ``**kwargs`` up the base classes."""
    names: set[str] = set()
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        names |= {p.name for p in params if p.kind not in (p.VAR_KEYWORD, p.VAR_POSITIONAL)}
        if not any(p.kind is p.VAR_KEYWORD for p in params):
            break
    return frozenset(names - _BUILT)


@dataclass(frozen=True)
class Recipe:
    """How a name builds an agent: its controller, its estimator and the parameters it fixes.

    The parameters it takes (:attr:`parameters`) are those of the two constructors; a fixed
    parameter that neither constructor has, or a name both have, is refused when the recipe
    is made.
    """

    controller: type[Agent]
    estimator: type[JacobianEstimator] | None = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    thesis: bool = False  # the thesis's gains everywhere (no tracking schedule)

    @property
    def _estimator_params(self) -> frozenset[str]:
        return _signature(self.estimator) if self.estimator is not None else frozenset()

    def __post_init__(self) -> None:
        est = self._estimator_params
        both = est & _signature(self.controller)
        if both:
            raise ValueError(f"{self} has parameters in both constructors: {sorted(both)}")
        unknown = set(self.fixed) - est - _signature(self.controller)
        if unknown:
            raise ValueError(f"{self} fixes parameter(s) no constructor takes: {sorted(unknown)}")

    @property
    def parameters(self) -> tuple[str, ...]:
        """The parameters a user may pass for this name."""
        every = self._estimator_params | _signature(self.controller)
        return tuple(sorted(every - set(self.fixed)))

    def split(self, params: Mapping[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
        """(estimator kwargs, controller kwargs) of ``params``."""
        est = self._estimator_params
        return (
            {k: v for k, v in params.items() if k in est},
            {k: v for k, v in params.items() if k not in est},
        )


# The laws and RLS as printed (eq. 3.39, 3.42, 3.54-3.55): no prediction over the latency, no
# integral, no target-jump detector or estimator restart, no turn-limited sub-goal or tilt
# sweep, the estimate not carried by the points' homography, RLS without its guards; and for
# eq. 3.39 the dynamic term scaled by Kp h_t, not fed forward in full.
_THESIS_LAW: dict[str, Any] = {
    "predictor": False,
    "ki": 0.0,
    "jump_px": None,
    "max_turn_deg": None,
    "flip_px": None,
    "planar_points": False,
    "guards": False,
}
# What the -thesis agents keep beyond the printed equations, one "kept: reason" line each
# (the report prints them in its header).
_KEEPS_BOTH = (
    "J0 by probing each axis in turn (thesis 5.2.1), P0 = (DQ^T DQ)^-1 of the probe moves: "
    "the laws need a first estimate, and the thesis gives no P0",
    "secants paired by camera frame over the latency, h_theta = theta_{k-d} - theta_{k-1-d}: "
    "the features show the arm d frames late (the thesis's cameras had no latency), and "
    "paired with the newest joint step RLS would learn a wrong J",
    "a secant across dropped frames spans them (at most 30): the thesis's cameras drop none",
    "an RLS update that makes J non-finite is rejected: a NaN would end the episode",
    "commands clipped into the action space: the arm's and stages' speed limits",
)
THESIS_KEEPS: dict[str, tuple[str, ...]] = {
    "rls-gauss-newton-thesis": _KEEPS_BOTH,
    "rls-optimal-thesis": (
        *_KEEPS_BOTH,
        "s*_{k+1} of eq. 3.42 predicted as 2 s*_k - s*_{k-1}: the agent sees only the current "
        "target (the prediction is exact at constant velocity)",
    ),
}
REGISTRY: dict[str, Recipe] = {
    "rls-gauss-newton": Recipe(GaussNewtonAgent, RLSEstimator),
    "rls-optimal": Recipe(OptimalAgent, RLSEstimator),
    "broyden-gauss-newton": Recipe(GaussNewtonAgent, BroydenEstimator),
    "kalman-gauss-newton": Recipe(GaussNewtonAgent, KalmanEstimator),
    "ibvs": Recipe(IBVSAgent),
    "screw-gauss-newton": Recipe(GaussNewtonAgent, ScrewEstimator, {"planar_points": False}),
    "rls-gauss-newton-thesis": Recipe(
        GaussNewtonAgent, RLSEstimator, {**_THESIS_LAW, "feedforward": False}, thesis=True
    ),
    "rls-optimal-thesis": Recipe(OptimalAgent, RLSEstimator, _THESIS_LAW, thesis=True),
}
# The thesis-literal variant of each default law (the study runs it beside it on trajectories).
THESIS_VARIANTS: dict[str, str] = {
    "rls-gauss-newton": "rls-gauss-newton-thesis",
    "rls-optimal": "rls-optimal-thesis",
}
CLASSICAL_AGENTS: tuple[str, ...] = tuple(REGISTRY)
# "sb3": a trained Stable-Baselines3 policy (agents.sb3); without a ``path`` it loads the model
# shipped for the env (agents/baselines: one per registered ID). "sb3-residual": the
# rls-gauss-newton law plus a learned, bounded correction (agents.sb3.residual).
LEARNED_AGENTS: tuple[str, ...] = ("sb3", "sb3-residual")
AGENT_NAMES: tuple[str, ...] = (*CLASSICAL_AGENTS, *LEARNED_AGENTS)
# Agents that model the features as points of one plate (agents.screw): the study runs them
# where the task is one (the 6-DOF alignment), not by default.
PLATE_ONLY: tuple[str, ...] = ("screw-gauss-newton",)
# The agents the study runs by default (the thesis variants run beside their law on trajectories).
# sb3-residual joins them when a residual model is shipped for every ID (agents/baselines).
STUDY_AGENTS: tuple[str, ...] = tuple(
    a
    for a in AGENT_NAMES
    if a not in THESIS_VARIANTS.values() and a not in PLATE_ONLY and a != "sb3-residual"
)
PARAMS: dict[str, tuple[str, ...]] = {name: r.parameters for name, r in REGISTRY.items()}

_PA10 = {
    "forgetting": 0.96,  # thesis 5.1.1
    "kp": 0.6,  # thesis 5.1.1, 1/s
    "q": 1.0,  # our choice (no thesis value on the PA10), see the module docstring
    "l": 400.0,
    "gain": 0.3,  # IBVS, thesis 5.1.1, 1/s
    "probe_fraction": 0.1,
    "probe_px": None,  # a joint may barely move a feature (W1 turns the marker in place)
    "min_step_px": 5.0,
}
# Six joints (PA10ShapeAlign6D): IBVS takes the interaction matrix at the mean of s and s*
# (Malis's choice): with J_I at the current s the points head straight for their goals under
# a large in-plane turn, the plate's image shrinks and leaves the view (3 of seeds 100-119
# lost, measured; the mean: none). The model-free laws servo on a turn-limited sub-goal
# (``agents.subgoal``, at most 20 deg of the turn left to the law: with the true Jacobian at
# every frame the straight feature paths tilted the plate by up to 84 deg under a 90 deg
# turn and it ended at the mirrored tilt or lost the shape, 12 of seeds 0-19 aligned; with the
# sub-goal 18), at Kp = 1.5/s (the weak tilt directions converge at Kp times the ratio of the
# true to the estimated singular value, often below 1/2), RLS forgetting 0.98 and Broyden
# alpha 0.5 (the 12 x 6 estimate drifts in the weakly excited tilts at 0.96 and at alpha = 1).
# Measured on tuning seeds, before the sweep below: RLS below 1 px on 23 of seeds 0-39,
# Broyden on 9 of 0-19.
# The mirrored tilt (``agents.flip``): every agent sweeps the tilt once to the other side when
# the error's non-affine part stays above 1.5 px and half the error, and IBVS takes 0.6/s so
# that the sweep and the convergence after it fit in the 20 s (tuning seeds 0-79, model mode,
# below 1 px: RLS 47 -> 58 of 80, IBVS 66 -> 79 of 80).
# Tried for the model-free laws and not kept: a stall trigger (the error's mean over 1 s no
# lower than 0.9 of the second before, the non-affine part of the mean error above 0.6 px)
# with a probed escape (each tilt probed by 0.2 rad and held 40 frames, its non-affine
# response averaged, then the Newton step that cancels the non-affine error). The probed
# response matched the true one (cosine 0.95-0.99; the RLS estimate's singular values were
# 1.6-27x the true ones, on 4 seeds), but below 1 px: RLS 32 against 30 of seeds 40-79,
# Broyden 7 against 9 of seeds 60-79 (model mode). Nor an earlier sweep (``flip_px`` 1.0, a
# non-affine share of 0.3 instead of 1.5 and 0.5): RLS 66 against 60 of seeds 40-119 and
# Broyden 22 against 18 of 40-79, but on seeds 200-219 RLS 16 against 14, Broyden and IBVS
# unchanged at 8 and 20 (model mode, below 1 px at the end of 20 s).
# What limits the model-free laws here is the estimate, not the law: fed the true Jacobian at
# every frame (``scripts/held_out_6dof.py --reference``) the same law, probe and thresholds end
# below 1 px on 39 of seeds 40-79 and 19 of 200-219 (RLS: 30 and 14). The per-joint probe
# cannot resolve the two tilts (singular values 2-12 px/rad against 1100): its J0's weakest
# are 2-6x too large and J0^+ J has a negative eigenvalue on 5 of seeds 40-45, and near the goal
# the law barely moves along them, so RLS learns little there. Tried and not kept (model mode;
# seeds 40-119, RLS baseline 60 of 80): a dither along the estimate's two weakest directions
# while the planar part of the error lies outside its range (0.05-0.2 rad/s: 58-66), forgetting
# per distance moved (42-56), the sweep's trigger on the mean error vector (56-62); seeds 40-79
# (baseline 30 of 40): the estimate projected onto the 8 point motions of a homography (33;
# Broyden 16), ``min_step_px`` 10 and 20 (32 and 32), and re-probing the three weakest
# directions, modelled as 1 s still and 20 % error each (26-27; exact, free re-estimates of the
# whole Jacobian at most once a second would give 38). Re-estimating cannot reach 95 % on its
# own: the true Jacobian put in once after the probe gives 31 of 40; put in at a stall (the
# error's mean over 1 s above 1.2 px and no lower than 0.9 of the second before, after 5 s, at
# most twice) 36 free and 34 with 1 s held still each. A real re-estimate at those stalls, a
# 1.5 s multi-sine along J's singular directions (odd harmonics of 2/3 Hz, least squares on
# the levels, +-0.05 rad at most), measured the weakest direction 3-17 px/rad off (true
# 4.6-13 px/rad, on 4 readings) and gave 29 (+-0.15 rad: 2-31 px/rad off, 28); nor did
# smoothing the estimator's e and q (29-31), restarting RLS's covariance at the stalls (29-30),
# directional forgetting (Kulhavy's, only along h_theta, 0.8-0.98: 26) or the Kalman estimator
# (28).
# The six tangent points lie on one plane, so every estimate is carried along as they move by
# the plane's homography fields (``planar_points``, ``agents.planar``): under the 90 deg turn
# the points, and so J, rotate, and the per-point estimate had to re-learn its weak tilts on
# the way. Measured on seeds 300-459 (model mode, none used before; below 1 px at 20 s), with
# it against without: RLS 140 against 116 of 160 (McNemar p = 0.0005), Broyden 92 against 61
# (p = 0.0004), Kalman 141 against 123 (p = 0.008); the optimal law 9 and 9. The prototype
# that chose it (the estimate as B(s) M with M learnt) was tried on seeds 40-199: RLS 140
# against 124 of 160. With it, ``flip_px`` 1.0 changes one of the 160 episodes and Broyden's
# alpha = 1 gives 97 (p = 0.57 against 0.5). Nor kept: the Gauss-Newton step damped (J^+ as
# J^T (J J^T + mu^2 I)^-1, mu = 2 px/rad) and scaled as a whole into the speed bounds, for
# RLS's sudden large steps where its weakest singular value fell to 1-1.6 px/rad (true 3-5):
# 134 against 132 of the fresh seeds 460-619 (p = 0.86). What is left is mostly the sweep's
# direction: fed the true Jacobian in the sweep alone (the estimate everywhere else) RLS ends
# below 1 px on 76 of seeds 300-379 against 68. Of the 14 sweeps on seeds 300-339, the 7 that
# aligned started within 42 deg of the true Jacobian's direction; 5 of the 7 that failed, 50-105.
# Measuring it instead (each tilt moved 0.1 rad and back, the non-affine response averaged
# over 5 frames, then the gradient of the non-affine error): 69 against 68; moved 0.2 rad and
# averaged over 8 frames, the measured direction was within 35 deg of the true one on 12 of
# the 14 sweeps, but the 4 s it takes left 69 again. Not kept; nor the sweep's constants
# (``agents.flip``: 0.9 or 1.6 rad at most, 0.6 rad/s, the sign checked after 0.25 rad):
# 66-69 against 68.
# Where the estimate goes wrong is the first seconds, while the plate moves fast from its start
# towards the taught pose (seeds 300-379, model mode, RLS 68 of 80 as above): fed the true Jacobian
# for the first 3 s only and then left to RLS, the law aligns 74, for the first 8 s 79 (for 3 s
# along its four strongest right singular directions only, 71; along its two weakest only, 66);
# started from the true Jacobian after the probe instead of J0, 66 (J0 is not what is wrong); the
# true start frozen for 3 s, 54, and for the whole episode (still transported), 36. The plate's
# normal is 19-24 deg off the taught one at the start and, on the failures, 32-49 deg off (the
# mirror) after 3 s. Of RLS's 20 failures on seeds 300-459, 2 lost the shape before any sweep and 18
# swept once; 12 of those settled 1.2-3.5 px off (on 9 most of the error outside the true Jacobian's
# range: a local minimum), 6 4-39 px. Not kept: a second sweep once the trigger fires again (along
# the estimate's direction, or orthogonal to the first in the tilts): 141 against 140 of 160;
# carrying each joint's homography rate by the motion of the joints before it (exact for a serial
# arm's wrist joints, J's columns 4 and 6 after 1 s 0.3 and 0.1 % off the truth against 5 and 15 %;
# joints 1 and 3, whose change comes from the plane's, 20 % either way): 66 against 68; Kp 1.0 (138
# against 140 of 160), 0.75 and 1.25 (64 and 70 of 80); forgetting 0.96 (140 of 160), 0.94 and 0.99
# (66 and 65).
# On the failures the law tilts the plate the wrong way within its first 0.2 s (seed 335: 18
# deg from the frontal start, to 42 deg off the goal; the true Jacobian turns it 7 deg the
# right way). Slowing that down did not help (seeds 300-379, against 68): the step damped as
# J^T (J J^T + mu^2 I)^-1 with mu = 10, 20, 40 px/rad, 59, 42, 19; its norm clipped to 0.2
# and 0.4 rad/s, 47 and 66; the similarity part of the error servoed alone (tilts held) until
# it is below 1 or 3 times the rest, 62 and 69; the two affine-but-not-similar directions of
# e and J weighted by 0 or 0.3 (so that the foreshortening, even in the tilt, drives no
# step), 63 and 67. Nor the estimate carried to the (sub-)goal's points for the step, as
# IBVS takes its matrix at the goal side (J at the goal: 139 against 140 of 160; the mean of
# the two: 69 of 80), nor a return to the start pose (encoders only) and a second try of the
# law, instead of the sweep (56 of 80) or once the sweep has failed (68). Broyden's secants
# over at least 20 px (``min_step_px``; 10 and 40: 49 and 45 of seeds 300-379 against 45):
# 104 against 92 of seeds 300-459, and on the fresh seeds 460-619 93 against 85 (McNemar
# p = 0.28, no difference shown), not kept; for RLS 69 against 68 of 300-379. How exact the
# estimate must be: the law on the true Jacobian plus a fixed random error of 0.5 % of its
# norm (5.5 px/rad, about the tilts' singular values) aligns 78 of seeds 300-379, of 2 % 61
# (without: 80); a tilt measured exactly once the similarity has converged (the true
# Jacobian put in then, the similarity servoed alone before) 66. What makes it inexact is the
# pixel noise in the secants: without noise (``noise_px=0``) RLS aligns 77 of 80, at 0.05 px
# 73, at 0.2 px 68; noise-free features with 0.2 px of noise added to the estimator's secants
# alone, 64. Nor did a Kalman filter in levels help (the features in its state, so the
# differenced noise is not taken as white): 66-71 of 80 for a model error of 0.03-0.3 sigma;
# nor directional forgetting with the transport (0.8, 0.9, 0.95: 61, 57, 58): the weak
# directions change with the tilt too and must be tracked, not kept.
# The optimal law's L (eq. 3.41-3.42) is 4 in six DOF, not the planar arm's 400: per frame it
# closes T^2 s^2 / (T^2 s^2 + L) of the error along a direction of singular value s, and for
# the tilts (s = 2-12 px/rad, T^2 s^2 = 0.004-0.16) L = 400 left them all but still (0 of
# seeds 0-39 aligned; L = 0.4, 1, 2, 4, 10, 40: 28, 27, 32, 34, 21, 7; on seeds 40-119
# L = 2, 4, 6: 47, 50, 47 of 80). On the fresh seeds 620-779: 94 of 160 against 9 at 400.
# The limit above is the secant estimate's, so ``screw-gauss-newton`` (agents.screw) fits the
# geometry instead: the plate's points, plane and pinhole and the joints' screws, to the feature
# levels of every frame, so the noise averages over the whole episode while J follows the tilt
# exactly. Built on tuning seeds 300-379 (model mode, below 1 px at 20 s; RLS 68 of 80): a
# prototype (principal point fixed at the image centre) aligned the 35 it ran of them; this
# estimator with the principal point free 39 of 300-339, with a prior at the image centre
# (10 px: a shift of it is nearly a turn of the camera, which the plane and the screws absorb,
# and it wandered by 1000 px on seed 331) 70 of 80. Its failures, one fix each: J taken at the
# encoders now, not at the frame the features show (seed 371); a fitted J worse conditioned
# than 2e3 not used (after the probe a tilt can be unresolved, singular value 0.0 against the
# true 3, and the law's first step saturated: seed 304); every focal start followed for 3 s
# with 5 iterations a frame (the best one ran off to the affine limit, f -> 1e6, on seeds 329
# and 373; with 2 iterations 373 still did): 79 of 80. Its misses stall 1-3 px off with the
# error non-affine (seed 334: 1.02 px, the mirror below the sweep's trigger), but a lower
# trigger for it (``flip_px`` 0.6) did worse: 60 against 62 of seeds 220-283 (not kept).
# Those stalls are the mirror, and the model sees it: on seeds 782 and 837 (stalled at 1.04 and
# 2.62 px, 0.41 and 1.7 rad from the taught joints) the fitted model's minimum from the stall
# was 1.05 and 2.64 px, and the other plate pose that shows s* (IPPE), reached by the fitted
# screws, 0.09 px, 0.06 and 0.015 rad from the taught joints. So the agent asks every 0.5 s for
# that joint goal (``ScrewEstimator.joint_goal``) and moves there first: 160 of 160 of seeds
# 780-939 (tuning, model mode) against 151. On the fresh seeds 1020-1179 that gave 156 of 160
# against 149; the four misses lost the plate in the first 2-5 s with or without it (RLS and
# IBVS kept it): the fit's f ran from 1100 to 180000 px within 0.5 s (seed 1152) and its rms
# residual rose to 1-3 px while the plate moved fast. Held within 4x the guesses' range, one of
# the four aligned; with a fit that starts afresh from every guess when its rms stays above 3x
# the noise (at most every 10 frames), all four.
_PA10_6DOF = {
    "planar_points": True,
    "l": 4.0,
    "interaction": "mean",
    "max_turn_deg": 20.0,
    "kp": 1.5,
    "forgetting": 0.98,
    "alpha": 0.5,
    "flip_px": 1.5,
    "gain": 0.6,
}
_MICRO = {  # thesis Tables 5.3-5.4 (l in the thesis's units, mapped by micro_l)
    1: {"kp": 4.0, "q": 0.9, "l": 0.05, "gain": 4.0},
    4: {"kp": 2.0, "q": 0.6, "l": 0.4, "gain": 2.0},
}
# The tracking schedule, for moving targets (the -thesis variants keep the thesis's gains).
# With the features predicted over the latency the loop takes a higher rate. On the arm:
# Kp = 8/s with integral action at Kp / 4 (a critically damped PI, eq. 3.39 on e + ki int e dt;
# it absorbs the feed-forward's error from a J that changes along the path), the optimal law
# L = 10 and IBVS the same rate. On the stage, Kp = 4/s (the thesis's 1X rate) at every zoom:
# at 4X the thesis's 2/s takes 1.5 s to recover the probe's displacement and leaves 0.55 px on
# the sine (measured).
_TRACKING = {
    "pa10": {"kp": 8.0, "ki": 2.0, "l": 10.0, "gain": 8.0},
    "micro-stage": {"kp": 4.0, "gain": 4.0},
}
_MICRO_COMMON = {"forgetting": 0.96, "probe_fraction": 1 / 3, "probe_px": 3.0, "min_step_px": 3.0}
MICRO_UNIT_M = 1e-6  # the thesis's stage command unit for L: um per camera frame


def micro_l(l_thesis: float, dt: float) -> float:
    """The thesis's L (Table 5.4) in our units, (m/s)^-2 px^2: ``L (T / 1 um)^2``.

    The thesis commands the stage in um per camera frame with J in px/um (its T = 1 frame);
    ours are m/s and px/m, so ``u_thesis = u T / 1 um`` and ``J_thesis = J x 1 um``, and the
    cost ``u^T L u`` of eq. 3.41 is the same number when L is multiplied by ``(T / 1 um)^2``.
    """
    return float(l_thesis) * (dt / MICRO_UNIT_M) ** 2


def task_defaults(
    profile: ServoingProfile, action_space: spaces.Box, thesis: bool = False
) -> dict[str, Any]:
    """Every default parameter for an env with ``profile`` and ``action_space`` (a recipe
    takes those its constructors have): gains per platform (and zoom; on the arm, a tracking
    schedule for moving targets unless ``thesis``), the probe, the latency
    (``feature_delay``, ``settle_frames``) and the feed-forward of moving targets."""
    if profile.platform == "pa10":
        table: dict[str, Any] = dict(_PA10)
    else:
        zoom = profile.zoom
        assert zoom is not None  # ServoingProfile guarantees it on the stage
        nearest = min(_MICRO, key=lambda z: abs(np.log(zoom / z)))
        table = {**_MICRO_COMMON, **_MICRO[nearest]}
        table["l"] = micro_l(table["l"], profile.camera_period_s)
    if profile.platform == "pa10" and len(profile.axes) == 6:
        table.update(_PA10_6DOF)
    if profile.moving_target and not thesis:
        table.update(_TRACKING[profile.platform])
    high = np.abs(np.asarray(action_space.high, dtype=float))
    return {
        **table,
        "probe_speed": table.pop("probe_fraction") * high,
        "feature_delay": profile.latency_frames,
        "settle_frames": max(SETTLE_FRAMES, profile.latency_frames + 2),
        "feedforward": profile.moving_target,
    }


class _SubEnvView:
    """A vector env seen as one of its sub-envs (which must share one servoing profile): the
    spaces, profile, spec and calibration ``make`` reads."""

    def __init__(self, venv: Any) -> None:  # Sync or AsyncVectorEnv: both have get_attr
        profiles = venv.get_attr("servoing_profile")
        if any(p != profiles[0] for p in profiles):
            raise ValueError(f"the sub-envs of {venv} have different servoing profiles")
        self.servoing_profile = profiles[0]
        self.action_space = venv.single_action_space
        self.observation_space = venv.single_observation_space
        self.spec = venv.spec
        self.unwrapped = self
        self._venv = venv

    @property
    def calibration(self) -> Any:
        """The first sub-env's current calibration."""
        return self.calibration_of(0)

    def calibration_of(self, index: int) -> Any:
        """Sub-env ``index``'s current calibration (IBVS reads it at each episode's start)."""
        return self._venv.get_attr("calibration")[index]


AgentFactory = Callable[..., Agent]  # factory(env, **params) -> Agent
ENTRY_POINT_GROUP = "uvs_gym.agents"
_REGISTERED: dict[str, AgentFactory] = {}


def register(name: str, factory: AgentFactory) -> None:
    """Let ``make(name, env, **params)`` return ``factory(env, **params)`` (an
    :class:`~agents.base.Agent` for ``env``). The built-in names cannot be replaced; a name
    registered again is replaced, with a warning."""
    if not isinstance(name, str) or not name.strip() or ":" in name:
        raise ValueError(f"agent name {name!r} must be a non-empty string without ':'")
    if name in AGENT_NAMES:
        raise ValueError(f"agent {name!r} is built in; register a factory under another name")
    if not callable(factory):
        raise TypeError(f"the factory of agent {name!r} must be callable, got {factory!r}")
    if name in _REGISTERED and _REGISTERED[name] is not factory:
        warnings.warn(f"agent {name!r} was registered already; replacing it", stacklevel=2)
    _REGISTERED[name] = factory


def registered() -> dict[str, AgentFactory]:
    """The agents added by :func:`register` in this process, name -> factory (a copy)."""
    return dict(_REGISTERED)


def _entry_points() -> dict[str, metadata.EntryPoint]:
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def agent_names() -> tuple[str, ...]:
    """Every name :func:`make` knows: the built-in ``AGENT_NAMES``, then those added by
    :func:`register` and by installed packages' ``uvs_gym.agents`` entry points."""
    added = [*_REGISTERED, *_entry_points()]
    return tuple(dict.fromkeys([*AGENT_NAMES, *added]))


def is_factory_spec(name: str) -> bool:
    """Whether ``name`` reads as ``"module:callable"`` (imported by :func:`factory_of`)."""
    module, sep, attr = name.partition(":")
    return bool(sep and module and attr)


def _import(spec: str) -> Any:
    module_name, _, attr = spec.partition(":")
    try:
        target: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"agent {spec!r}: cannot import {module_name!r}: {error}") from None
    for part in attr.split("."):
        try:
            target = getattr(target, part)
        except AttributeError:
            raise ValueError(f"agent {spec!r}: {module_name!r} has no {attr!r}") from None
    return target


def factory_of(name: str) -> AgentFactory:
    """The factory of an agent that is not built in: registered with :func:`register`, an
    installed ``uvs_gym.agents`` entry point, or ``"module:callable"`` (imported). ValueError
    naming the agent when there is none, or it is not callable."""
    if name in _REGISTERED:
        return _REGISTERED[name]
    entry = _entry_points().get(name)
    if entry is not None:
        try:
            factory = entry.load()
        except Exception as error:
            raise ValueError(
                f"agent {name!r}: entry point {entry.value!r} of {ENTRY_POINT_GROUP!r} does not "
                f"load: {type(error).__name__}: {error}"
            ) from None
    elif is_factory_spec(name):
        factory = _import(name)
    else:
        raise ValueError(
            f"unknown agent {name!r}; valid names: {list(agent_names())}, or module:callable"
        )
    if not callable(factory):
        raise ValueError(f"agent {name!r}: {factory!r} is not callable")
    return factory


def check_agent(name: str, agent: Any, env: Any) -> None:
    """ValueError naming agent ``name`` unless it is an :class:`~agents.base.Agent` whose
    first action for ``env`` (reset with seed 0) is finite with the action space's shape: the
    check a study makes of an agent from outside the project before any episode runs."""
    if not isinstance(agent, Agent):
        raise ValueError(
            f"agent {name!r} is a {type(agent).__name__}, not an agents.base.Agent "
            "(reset, act and predict)"
        )
    obs, info = env.reset(seed=0)
    try:
        agent.reset(obs, info)
        action = np.asarray(agent.act(obs, info))
    except Exception as error:
        raise ValueError(
            f"agent {name!r}: its first step failed: {type(error).__name__}: {error}"
        ) from error
    shape = env.action_space.shape
    if action.shape != shape or not np.issubdtype(action.dtype, np.number):
        raise ValueError(
            f"agent {name!r}: act returned an array of shape {action.shape} and dtype "
            f"{action.dtype}, the action space {env.action_space} needs shape {shape}"
        )
    if not np.all(np.isfinite(action)):
        raise ValueError(f"agent {name!r}: act returned a non-finite action {action}")


def _feature_size(env: Any) -> int | None:
    """The number of feature values of the env's observation space (None without one)."""
    space = getattr(env, "observation_space", None)
    goal = space.spaces.get("achieved_goal") if isinstance(space, spaces.Dict) else None
    return int(goal.shape[0]) if isinstance(goal, spaces.Box) and goal.shape else None


def image_centre(env: Any) -> tuple[float, float] | None:
    """The middle of the first feature point's bounds in the env's observation space (the
    image centre where the bounds are symmetric about the image, as in every uvs_gym ID);
    None where the space has no finite bounds for point features."""
    space = getattr(env, "observation_space", None)
    goal = space.spaces.get("achieved_goal") if isinstance(space, spaces.Dict) else None
    if not isinstance(goal, spaces.Box) or goal.shape is None or goal.shape[0] < 2:
        return None
    middle = (np.asarray(goal.low[:2], float) + np.asarray(goal.high[:2], float)) / 2
    return (float(middle[0]), float(middle[1])) if np.all(np.isfinite(middle)) else None


def make(name: str, env: Any, **params: Any) -> Agent:
    """An agent ``name`` for ``env``: a built-in one (``AGENT_NAMES``, defaults from the
    env's profile) or one added from outside the project (:func:`factory_of`).

    ``params`` override the defaults; valid ones per built-in name are in ``PARAMS``; an added
    agent's factory gets them as keywords. ``env`` may be a Gymnasium vector env: the agent is
    made for its sub-envs, its ``predict`` drives the batch and follows the vector env's
    autoreset mode (``Agent.autoreset_mode``).
    """
    if isinstance(env, VectorEnv):
        agent = make(name, _SubEnvView(env), **params)
        agent.autoreset_mode = env.metadata.get("autoreset_mode", AutoresetMode.NEXT_STEP)
        return agent
    if name == "sb3":  # SB3 and torch load only when a learned baseline is asked for
        from agents.sb3 import make_sb3

        return make_sb3(env, **params)
    if name == "sb3-residual":
        from agents.sb3.residual import make_residual

        return make_residual(env, **params)
    recipe = REGISTRY.get(name)
    if recipe is None:
        made = factory_of(name)(env, **params)
        if not isinstance(made, Agent):
            raise ValueError(
                f"agent {name!r}: its factory returned a {type(made).__name__}, not an "
                "agents.base.Agent (reset, act and predict)"
            )
        return made
    unknown = sorted(set(params) - set(recipe.parameters))
    if unknown:
        raise ValueError(
            f"agent {name!r} got unknown parameter(s) {unknown}; valid: {list(recipe.parameters)}"
        )
    space = getattr(env, "action_space", None)
    if not isinstance(space, spaces.Box):
        raise ValueError(f"{name} needs a Box action space, got {space!r}")
    profile = servoing_profile(env)
    defaults = task_defaults(profile, space, recipe.thesis)
    chosen = {k: v for k, v in defaults.items() if k in recipe.parameters}
    if "min_step" in params and "min_step_px" not in params:
        chosen.pop("min_step_px", None)  # an explicit min_step is not overridden per episode
    chosen.update(recipe.fixed)
    if "principal_point" in recipe.parameters:
        chosen["principal_point"] = image_centre(env)
    chosen.update(params)
    est_kwargs, ctrl_kwargs = recipe.split(chosen)
    if recipe.controller is IBVSAgent:
        unwrapped = getattr(env, "unwrapped", env)
        if getattr(unwrapped, "calibration", None) is None:
            raise ValueError("ibvs needs the env's calibration (env.unwrapped.calibration)")
        # read at each episode's start (calibration_error draws each episode's), per sub-env
        calibration = getattr(unwrapped, "calibration_of", None) or (
            lambda index: unwrapped.calibration
        )
        return IBVSAgent(calibration, action_space=space, dt=profile.camera_period_s, **ctrl_kwargs)
    assert recipe.estimator is not None and issubclass(recipe.controller, ModelFreeAgent)
    if recipe.estimator is ScrewEstimator:
        size = _feature_size(env)
        if size is None or size % 2 or size < 6:
            raise ValueError(
                f"{name} models the points of one plate: it needs (x, y) pairs of at least 3 "
                f"points, and this env has {size} feature values"
            )
    estimator = recipe.estimator(**est_kwargs)
    return recipe.controller(
        estimator, dt=profile.camera_period_s, action_space=space, **ctrl_kwargs
    )
