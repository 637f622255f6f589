"""``agents.make(name, env, **params)``: an agent for an env, configured from the env itself.

The factory reads only what a user of the env could, and never ``env.spec`` (which an env
built without ``gym.make``, or unpickled, does not have): the env's servoing profile
(``uvs_gym.servoing_profile(env)``: platform, task kind, axes, camera period, latency, zoom),
``env.action_space`` (bounds, probe speed) and, for IBVS only, ``env.unwrapped.calibration``.
Where one of them is missing it raises; it never falls back to generic gains.

Names map to recipes in :data:`REGISTRY`: (controller class, estimator class, parameters the
name fixes). The parameters a name takes are those of its constructors' signatures, checked
when the recipe is made; the defaults per platform are in :func:`task_defaults`.

The defaults per case are :class:`AgentSettings` (:func:`task_defaults`): every gain a rate in
1/s on a velocity command, ``theta_dot = -Kp J^+ e`` (eq. 3.39 for ``u = theta_dot``); the
thesis's gains on each platform (PA10 thesis 5.1.1, micro stage Tables 5.3-5.4 by zoom, the
optimal law's L mapped to our units by :func:`micro_l`), a tracking schedule for moving
targets, the probe and the excitation read from the image, the profile's latency predicted
over. ``docs/tuning.md`` gives the reason and the measurements behind every value, a section
per pipeline stage, and which seeds tuned what.

The ``-thesis`` names run eq. 3.39 (``rls-gauss-newton-thesis``: the dynamic term scaled by
``Kp h_t``) and eq. 3.42 (``rls-optimal-thesis``) with the RLS of eq. 3.54-3.55 as printed, at
the thesis's gains: no prediction over the latency, no integral, no jump guard, no covariance
clip, condition or excitation guard. What they keep, because the simulation needs it to run at
all, is :data:`THESIS_KEEPS`.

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
from dataclasses import dataclass, field, fields, replace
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

    def pick(self, defaults: Mapping[Any, Any]) -> dict[str, Any]:
        """The defaults this recipe's constructors take (``AgentSettings.parameters``: a
        parameter name, or a (class, name) pair for one class only)."""
        classes = (self.controller, self.estimator)
        out = {}
        for key, value in defaults.items():
            if isinstance(key, tuple):
                cls, name = key
                if any(c is not None and issubclass(c, cls) for c in classes):
                    out[name] = value
            elif key in self.parameters:
                out[key] = value
        return out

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
PLATE_FEATURES = ("plane-points", "pair-midpoints")  # a plate's points (ServoingProfile.features)
# The agents the study runs by default (the thesis variants run beside their law on trajectories).
# sb3-residual joins them when a residual model is shipped for every ID (agents/baselines).
STUDY_AGENTS: tuple[str, ...] = tuple(
    a
    for a in AGENT_NAMES
    if a not in THESIS_VARIANTS.values() and a not in PLATE_ONLY and a != "sb3-residual"
)
PARAMS: dict[str, tuple[str, ...]] = {name: r.parameters for name, r in REGISTRY.items()}

MICRO_UNIT_M = 1e-6  # the thesis's stage command unit for L: um per camera frame


def micro_l(l_thesis: float, dt: float) -> float:
    """The thesis's L (Table 5.4) in our units, (m/s)^-2 px^2: ``L (T / 1 um)^2``.

    The thesis commands the stage in um per camera frame with J in px/um (its T = 1 frame);
    ours are m/s and px/m, so ``u_thesis = u T / 1 um`` and ``J_thesis = J x 1 um``, and the
    cost ``u^T L u`` of eq. 3.41 is the same number when L is multiplied by ``(T / 1 um)^2``.
    """
    return float(l_thesis) * (dt / MICRO_UNIT_M) ** 2


TUNING = "docs/tuning.md"  # the reasons and measurements behind every value below


@dataclass(frozen=True)
class AgentSettings:
    """The defaults of the built-in agents for one case (platform, DOF, moving target), each
    with its reason in ``docs/tuning.md``. A field sets the constructor parameter of its own
    name, except those in :data:`ROUTES`; ``make`` passes each agent the fields its
    constructors take. ``dataclasses.replace(settings, name=value)`` refuses a misspelt name.

    The stages the model-free agents run follow from the fields (:attr:`stages`).
    """

    case: str  # which table: "pa10", "pa10-6dof", "micro-1x", "micro-4x", plus "+tracking"
    kp: float  # Gauss-Newton rate, 1/s (eq. 3.39): #rates-in-1s, #micro-stage
    gain: float  # IBVS rate, 1/s (eq. 3.26): #rates-in-1s
    q: float  # the optimal law's error weight (eq. 3.41): #the-optimal-laws-q-and-l-on-the-pa10
    l: float  # ... its velocity weight, in our units (micro_l on the stage)  # noqa: E741
    kalman_q: float  # the Kalman estimator's process noise (as measured, q's value): #gains
    forgetting: float  # RLS forgetting factor: #gains, #kp-forgetting-and-alpha
    probe_fraction: float  # the probe's first speed, a fraction of each axis's bound: #probe
    probe_px: float | None  # a probe move must shift the features this far: #probe
    min_step_px: float | None  # no update below this feature motion: #probe
    alpha: float = 1.0  # Broyden's step (1: the thesis's rule): #kp-forgetting-and-alpha
    ki: float = 0.0  # integral gain, 1/s: #integral
    interaction: str = "current"  # where IBVS takes its interaction matrix: #turn-limited-goal
    planar_points: bool = False  # the planar carry stage: #planar-carry
    max_turn_deg: float | None = None  # the turn-limited goal stage: #turn-limited-goal
    flip_px: float | None = None  # the tilt sweep stage: #tilt-sweep
    feedforward: bool = False  # the full target velocity fed forward: #tracking-schedule
    feature_delay: int = 0  # the profile's latency, predicted over: #predictor
    settle_frames: int = SETTLE_FRAMES  # the probe's wait, latency + 2 at least: #probe
    probe_speed: tuple[float, ...] = ()  # probe_fraction x the action bound (task_defaults)

    def __post_init__(self) -> None:
        for name in ("kp", "gain", "q", "kalman_q", "forgetting", "probe_fraction", "alpha"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (np.isfinite(value) and value > 0):
                raise ValueError(f"AgentSettings {name} must be a finite number > 0: {value!r}")
        if self.l < 0 or not np.isfinite(self.l):
            raise ValueError(f"AgentSettings l must be a finite number >= 0: {self.l!r}")

    @property
    def stages(self) -> tuple[str, ...]:
        """The names of the stages the model-free laws run in this case, in order (the
        ``-thesis`` names drop all but the probe; the screw estimator adds its own)."""
        names = ["probe", *(["planar carry"] if self.planar_points else []), "jump guard"]
        names += ["predictor", *(["integral"] if self.ki else [])]
        names += ["turn-limited goal"] if self.max_turn_deg is not None else []
        return (*names, *(["tilt sweep"] if self.flip_px is not None else []))

    def parameters(self) -> dict[str, Any]:
        """Every field as the parameter it sets: ``{parameter: value}`` for the fields named
        after their parameter, ``{(class, parameter): value}`` for :data:`ROUTES`."""
        out: dict[Any, Any] = {}
        for f in fields(self):
            if f.name in ("case", "probe_fraction"):
                continue
            value = getattr(self, f.name)
            out[ROUTES.get(f.name, f.name)] = np.array(value) if f.name == "probe_speed" else value
        return out


# Fields that set a parameter of another name, or of one class only: (class, parameter).
ROUTES: dict[str, tuple[type, str]] = {
    "q": (OptimalAgent, "q"),
    "kalman_q": (KalmanEstimator, "q"),
}

PA10 = AgentSettings(
    case="pa10",
    kp=0.6,  # thesis 5.1.1, a rate in 1/s (#rates-in-1s)
    gain=0.3,  # IBVS, thesis 5.1.1, 1/s: 16 s from 66 px to 0.5 px (#rates-in-1s)
    q=1.0,  # ours, no thesis value on the PA10 (#the-optimal-laws-q-and-l-on-the-pa10)
    l=400.0,  # a small L is near dead-beat and oscillates with one frame of latency (same)
    kalman_q=1.0,
    forgetting=0.96,  # thesis 5.1.1
    probe_fraction=0.1,  # 4-7 px first moves (#probe)
    probe_px=None,  # a joint may barely move a feature: W1 turns the marker in place (#probe)
    min_step_px=5.0,  # (#probe)
)
PA10_6DOF = replace(
    PA10,
    case="pa10-6dof",
    planar_points=True,  # RLS 140 vs 116 of 160 aligned, p = 0.0005 (#planar-carry)
    l=4.0,  # L = 400 holds the tilts still: 94 vs 9 of 160 (#the-optimal-laws-q-and-l-on-the-pa10)
    interaction="mean",  # at the current s the plate shrinks out of view (#turn-limited-goal)
    max_turn_deg=20.0,  # straight paths tilt the plate by up to 84 deg (#turn-limited-goal)
    kp=1.5,  # the weak tilts converge at Kp x true/estimated sigma (#kp-forgetting-and-alpha)
    forgetting=0.98,  # the 12 x 6 estimate drifts in the weak tilts at 0.96 (same)
    alpha=0.5,  # Broyden drifts at 1 (#kp-forgetting-and-alpha)
    flip_px=1.5,  # the mirrored tilt's escape: RLS 47 -> 58 of 80 (#tilt-sweep)
    gain=0.6,  # IBVS: the sweep and the convergence after it fit in 20 s (#tilt-sweep)
)
MICRO = {  # thesis Tables 5.3-5.4, by zoom; l in the thesis's units (micro_l maps it)
    1: AgentSettings(
        case="micro-1x",
        kp=4.0,
        gain=4.0,  # IBVS: no thesis value, the Gauss-Newton rate (#micro-stage)
        q=0.9,
        l=0.05,
        kalman_q=0.9,
        forgetting=0.96,
        probe_fraction=1 / 3,  # 5 px first moves at 1X (#probe)
        probe_px=3.0,
        min_step_px=3.0,
    ),
}
MICRO[4] = replace(MICRO[1], case="micro-4x", kp=2.0, gain=2.0, q=0.6, l=0.4, kalman_q=0.6)
# Moving targets: the features predicted over the latency allow a higher rate
# (#tracking-schedule); on the arm a critically damped PI, ki = Kp / 4 (#integral).
TRACKING: dict[str, dict[str, Any]] = {  # fields of AgentSettings, checked by replace
    "pa10": {"kp": 8.0, "ki": 2.0, "l": 10.0, "gain": 8.0},
    "micro-stage": {"kp": 4.0, "gain": 4.0},  # 4X at 2/s leaves 0.55 px on the sine
}


def task_defaults(
    profile: ServoingProfile, action_space: spaces.Box, thesis: bool = False
) -> AgentSettings:
    """The :class:`AgentSettings` of an env with ``profile`` and ``action_space``: the table of
    its platform (the micro stage's by the zoom nearest on a log scale, L mapped by
    :func:`micro_l`; the six-joint arm's), the tracking schedule for moving targets unless
    ``thesis``, the probe speed from the action bound, the latency (``feature_delay``,
    ``settle_frames``) and the feed-forward of moving targets."""
    if profile.platform == "pa10":
        table = PA10_6DOF if len(profile.axes) == 6 else PA10
        if profile.features != "plane-points":  # the stages that model points of one plane
            table = replace(table, planar_points=False, max_turn_deg=None, flip_px=None)
    else:
        zoom = profile.zoom
        assert zoom is not None  # ServoingProfile guarantees it on the stage
        nearest = min(MICRO, key=lambda z: abs(np.log(zoom / z)))
        table = replace(MICRO[nearest], l=micro_l(MICRO[nearest].l, profile.camera_period_s))
    if profile.moving_target and not thesis:
        table = replace(table, case=f"{table.case}+tracking", **TRACKING[profile.platform])
    high = np.abs(np.asarray(action_space.high, dtype=float))
    return replace(
        table,
        probe_speed=tuple(float(v) for v in table.probe_fraction * high),
        feature_delay=profile.latency_frames,
        settle_frames=max(SETTLE_FRAMES, profile.latency_frames + 2),
        feedforward=profile.moving_target,
    )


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
    defaults = task_defaults(profile, space, recipe.thesis).parameters()
    chosen = recipe.pick(defaults)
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
    if recipe.estimator is ScrewEstimator and profile.features not in PLATE_FEATURES:
        raise ValueError(
            f"{name} models the points of one plate: it needs features in {PLATE_FEATURES}, "
            f"and this env's profile says {profile.features!r}"
        )
    estimator = recipe.estimator(**est_kwargs)
    return recipe.controller(
        estimator, dt=profile.camera_period_s, action_space=space, **ctrl_kwargs
    )
