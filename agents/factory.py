"""``agents.make(name, env, **params)``: an agent for an env, with per-task defaults.

The factory reads only what a user of the env could: ``env.spec.id`` and ``env.spec.kwargs``
(for the task table, e.g. the micro envs' ``zoom``), ``env.unwrapped.dt`` (camera period T),
``env.action_space`` (bounds, probe speed) and, for IBVS, ``env.unwrapped.calibration``.

Gain mapping. Every gain is a rate in 1/s on a velocity command, ``theta_dot = -Kp J^+ e``:
the thesis writes eq. 3.39 for ``u = theta_dot`` and eq. 3.26 from ``e_dot = -Lambda e``, and
a per-frame reading (``theta_dot = -Kp J^+ e / T``) is impossible for the micro gains
(Kp = 4 per frame overshoots 3x each frame) and measured unstable for the PA10's Kp = 0.6
with the env's one frame of latency (2 of 5 seeds lost the shape). Read as 1/s, the micro
settling times follow: ln(33) / 4 = 0.9 s plus probing vs 1.6 s in Table 5.3. One exception,
IBVS on the PA10: Lambda = 0.3/s takes about 16 s to bring a 66 px error under 0.5 px and the
PA10 episodes last 10 s (measured: 2.8 px left on seed 1), so the factory uses 1/s there.
The optimal controller's Q and L are weights, not rates: per direction of J with singular
value sigma eq. 3.42 moves a fraction ``T^2 sigma^2 Q / (T^2 sigma^2 Q + L)`` of the error per
frame; on the PA10 (sigma = 90-770 px/rad) the thesis-like small L is near dead-beat and
oscillates with one frame of latency, so the factory takes Q = 1, L = 400 (rad/s)^-2 px^2.

Micro envs: the thesis's gains by the env's ``zoom`` kwarg (the nearest of 1X and 4X on a log
scale): Gauss-Newton Kp = 4/s at 1X and 2/s at 4X (Table 5.3), optimal Q = 0.9, L = 0.05 at 1X
and Q = 0.6, L = 0.4 at 4X (Table 5.4), IBVS (no thesis value) the Gauss-Newton rate. L needs
a unit mapping (:func:`micro_l`): u^T L u compares a velocity with the pixel error, and with
our m/s and J ~ 1.6e5 px/m the thesis's L is 1e-9 of ``T^2 J^T Q J`` (eq. 3.42 dead-beat,
unstable with one frame of latency). Read in the thesis's stage units, um per camera frame
(J in px/um: 0.16 at 1X, 0.65 at 4X), L is comparable to ``J^T Q J`` (0.024 at 1X, 0.25 at
4X): each frame removes ``J^T Q J / (J^T Q J + L)`` = 32 % (1X) and 38 % (4X) of the error,
nearly the same at both zooms, as the equal 1.6 s settling times of Table 5.4 say (L grows
8x for a 16x larger J^T J). So ``L_ours = L (T / 1 um)^2``. Probing moves each stage 5 px at
the calibration's pixel size (31 um at 1X, 8 um at 4X; 10 % of the speed bound would be 1.5 px
at 1X, a 20 % noisy J0), min_step is 3 px of motion, and the RLS starts from the probe's
covariance (DQ^T DQ)^-1 (~1e9 m^-2), not a fixed p0. Zoom changes: ``agents.controllers``
(target and feature jumps).

Moving targets (PA10Trajectory, MicroTrajectory): Gauss-Newton feeds the target's velocity
(dynamic term of eq. 3.56 from consecutive desired features) forward in full
(``feedforward=True``: ``theta_dot = -J^+ (Kp e + de/dt)``), forgetting 0.96 and Kp = 0.6/s as
in thesis 5.1.2; with eq. 3.39 read literally and Kp in 1/s only 2 % of the target velocity
is fed forward and the PA10 lags the 30 px/s circle by 30 px (measured, vs 7.65 px in
Table 5.1); with the feed-forward the lap's mean error is about 2 px. For a static target
both readings are the same. ``feature_delay`` is the env's ``latency_frames``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from agents.base import Agent
from agents.controllers import PROBE_FRACTION, GaussNewtonAgent, ModelFreeAgent, OptimalAgent
from agents.estimators import BroydenEstimator, JacobianEstimator, RLSEstimator
from agents.ibvs import IBVSAgent
from agents.probing import MOVE_FRAMES

CLASSICAL_AGENTS: tuple[str, ...] = (
    "rls-gauss-newton",
    "rls-optimal",
    "broyden-gauss-newton",
    "ibvs",
)
# "sb3": a trained Stable-Baselines3 policy (agents.sb3); without a ``path`` it loads the model
# shipped for the env's ID (agents/baselines: one per registered ID).
AGENT_NAMES: tuple[str, ...] = (*CLASSICAL_AGENTS, "sb3")

_PA10 = {
    "forgetting": 0.96,  # thesis 5.1.1
    "kp": 0.6,  # thesis 5.1.1, 1/s
    "q": 1.0,  # our choice (no thesis value on the PA10), see the module docstring
    "l": 400.0,
    "gain": 1.0,  # IBVS, 1/s: the thesis's 0.3/s is too slow for a 10 s episode
    "min_step": 0.01,  # rad: 1-7 px of feature motion, >> the 0.3 px noise of a difference
}
_MICRO = {  # thesis Tables 5.3-5.4 (l in the thesis's units, mapped by MICRO_L_SCALE)
    1: {"kp": 4.0, "q": 0.9, "l": 0.05, "gain": 4.0},
    4: {"kp": 2.0, "q": 0.6, "l": 0.4, "gain": 2.0},
}
TASK_DEFAULTS: dict[str, Any] = {
    "uvs_gym/PA10ShapeAlign-v0": _PA10,
    "uvs_gym/PA10Trajectory-v0": _PA10,
    "uvs_gym/MicroPosition-v0": _MICRO,
    "uvs_gym/MicroTrajectory-v0": _MICRO,
}
# Where a task has no value: the thesis's PA10 gains, and min_step = half the smallest probe
# move (PROBE_FRACTION x speed bound x MOVE_FRAMES x T), which is well above pixel noise.
GENERIC = {"forgetting": 0.96, "kp": 0.6, "q": 1.0, "l": 400.0, "gain": 0.3, "feedforward": True}
MICRO_UNIT_M = 1e-6  # the thesis's stage command unit for L: um per camera frame
MICRO_MIN_STEP_PX = 3.0  # micro min_step: 3 px of motion (pixel_size_m of the calibration)
MICRO_PROBE_PX = 5.0  # micro probe move: 5 px at the calibration's pixel size


def micro_l(l_thesis: float, dt: float) -> float:
    """The thesis's L (Table 5.4) in our units, (m/s)^-2 px^2: ``L (T / 1 um)^2``.

    The thesis commands the stage in um per camera frame with J in px/um (its T = 1 frame);
    ours are m/s and px/m, so ``u_thesis = u T / 1 um`` and ``J_thesis = J x 1 um``, and the
    cost ``u^T L u`` of eq. 3.41 is the same number when L is multiplied by ``(T / 1 um)^2``.
    """
    return float(l_thesis) * (dt / MICRO_UNIT_M) ** 2


_SERVO = (
    "J0",
    "P0",
    "probe_speed",
    "probe_frames",
    "settle_frames",
    "feature_delay",
    "rcond",
    "jump_px",
    "jump_ratio",
)
_GUARDS = ("min_step", "max_cond")
PARAMS: dict[str, tuple[str, ...]] = {
    "rls-gauss-newton": ("forgetting", "p0", *_GUARDS, "p_max", "kp", "feedforward", *_SERVO),
    "rls-optimal": ("forgetting", "p0", *_GUARDS, "p_max", "q", "l", *_SERVO),
    "broyden-gauss-newton": ("alpha", *_GUARDS, "kp", "feedforward", *_SERVO),
    "ibvs": ("gain", "interaction", "rcond"),
}


def task_defaults(env: Any) -> dict[str, Any]:
    """The default parameters for ``env`` (by id, and ``zoom`` for the micro envs).

    Besides the gains: ``feature_delay`` = the env's ``latency_frames`` (the camera's
    latency, a property of the sensor); on the micro envs ``l`` mapped to our units
    (:func:`micro_l`), ``min_step`` (3 px) and ``probe_speed`` (5 px per probe move) from the
    calibration's pixel size at the initial zoom.
    """
    spec = getattr(env, "spec", None)
    env_id = getattr(spec, "id", None)
    kwargs = dict(getattr(spec, "kwargs", None) or {})
    table = TASK_DEFAULTS.get(env_id) if env_id is not None else None
    unwrapped = getattr(env, "unwrapped", env)
    out = dict(GENERIC)
    latency = getattr(unwrapped, "latency_frames", 0)
    if isinstance(latency, int) and latency >= 0:
        out["feature_delay"] = latency
    if table is _MICRO:
        zoom = kwargs.get("zoom", 1)
        nearest = min(_MICRO, key=lambda z: abs(np.log(float(zoom) / z)))
        out.update(_MICRO[nearest])
        dt = float(getattr(unwrapped, "dt", 1.0 / 33.0))
        out["l"] = micro_l(out["l"], dt)
        calibration = getattr(unwrapped, "calibration", None)
        pixel = getattr(calibration, "pixel_size_m", None)
        if pixel is not None:
            out["min_step"] = MICRO_MIN_STEP_PX * pixel
            speed = MICRO_PROBE_PX * pixel / (MOVE_FRAMES * dt)
            high = np.abs(np.asarray(env.action_space.high, dtype=float))
            out["probe_speed"] = np.minimum(speed, high)
    elif table is not None:
        out.update(table)
    return out


def make(name: str, env: Any, **params: Any) -> Agent:
    """An agent ``name`` (one of ``AGENT_NAMES``) for ``env``, defaults from the task table.

    ``params`` override the defaults; valid ones per agent are listed in ``PARAMS``.
    """
    if name == "sb3":  # SB3 and torch load only when a learned baseline is asked for
        from agents.sb3 import make_sb3

        return make_sb3(env, **params)
    if name not in PARAMS:
        raise ValueError(f"unknown agent {name!r}; valid names: {list(AGENT_NAMES)}")
    unknown = sorted(set(params) - set(PARAMS[name]))
    if unknown:
        raise ValueError(
            f"agent {name!r} got unknown parameter(s) {unknown}; valid: {list(PARAMS[name])}"
        )
    space = env.action_space
    if not isinstance(space, spaces.Box):
        raise ValueError(f"{name} needs a Box action space, got {space!r}")
    d = task_defaults(env)
    if name == "ibvs":
        return IBVSAgent(
            env.unwrapped.calibration,
            params.get("gain", d["gain"]),
            params.get("interaction", "current"),
            action_space=space,
            rcond=params.get("rcond", 1e-6),
        )
    dt = float(env.unwrapped.dt)
    if "min_step" not in d:
        probe_move = PROBE_FRACTION * np.asarray(space.high, float) * MOVE_FRAMES * dt
        d["min_step"] = 0.5 * float(np.min(np.abs(probe_move)))
    guards: dict[str, Any] = {k: params.get(k, d.get(k)) for k in _GUARDS if k in params or k in d}
    servo = {k: params.get(k, d.get(k)) for k in _SERVO if k in params or k in d}
    estimator: JacobianEstimator
    if name.startswith("rls"):
        extra = {k: params[k] for k in ("p0", "p_max") if k in params}
        estimator = RLSEstimator(params.get("forgetting", d["forgetting"]), **extra, **guards)
    else:
        estimator = BroydenEstimator(params.get("alpha", 1.0), **guards)
    agent: ModelFreeAgent
    if name.endswith("optimal"):
        agent = OptimalAgent(
            estimator,
            params.get("q", d["q"]),
            params.get("l", d["l"]),
            dt=dt,
            action_space=space,
            **servo,
        )
    else:
        agent = GaussNewtonAgent(
            estimator,
            params.get("kp", d["kp"]),
            params.get("feedforward", d["feedforward"]),
            dt=dt,
            action_space=space,
            **servo,
        )
    return agent
