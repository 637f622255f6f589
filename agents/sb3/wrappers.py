"""Training-side wrappers of a learned baseline's env, and the action rescaling SB3Agent undoes.

Only the rescaling (:func:`rescale_wrapper`) and the history (:mod:`agents.sb3.history`)
change what the policy sees or sends; :class:`agents.sb3.SB3Agent` applies their inverse.
The others change only rewards and episode ends during training: :class:`LostAsTimeout`,
:class:`ActionPenalty`, :class:`RandomStep` and the per-episode conditions
(:class:`agents.sb3.conditions.RandomConditions`).
"""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from dataclasses import replace
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import ArrayLike, NDArray

from agents.sb3.conditions import Conditions, RandomConditions
from agents.sb3.history import HistoryObservation, HistorySpec

if TYPE_CHECKING:
    from agents.sb3.residual import ResidualSpec


def ensure_registered(env_id: str) -> None:
    """Import the namespace module of ``env_id`` (``uvs_gym`` for ``uvs_gym/...``) if the id
    is not registered yet: worker processes of a ``SubprocVecEnv`` start without it."""
    if env_id not in gym.registry and "/" in env_id:
        try:
            importlib.import_module(env_id.split("/", 1)[0])
        except ImportError:
            pass


class LostAsTimeout(gym.Wrapper[Any, Any, Any, Any]):
    """Training only: an episode that ends because the features left the image
    (``info["features_lost"]``) is reported as truncated, not terminated.

    Every reward of these envs is <= 0 (dense ``-px``, sparse ``-1`` per step away from the
    goal), so a terminal state is worth 0, the best value there is: an agent that may end its
    episode by driving the features out of the image learns to do so (measured: SAC + HER on
    MicroPosition, sparse reward, left the image within 16 steps). As a time-out the value is
    bootstrapped from the state where the features were lost, which is as far from the goal as
    it looks. Observations and actions are unchanged, so ``SB3Agent`` needs no inverse.
    """

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated and info.get("features_lost", False):
            terminated, truncated = False, True
        return obs, reward, terminated, truncated, info


class ActionPenalty(gym.Wrapper[Any, Any, Any, Any]):
    """Training only: the reward less ``coef * ||a||^2`` of the policy's action ``a`` in [-1, 1]
    (apply it outside the rescaling); ``info["action_cost"]`` carries the term, so
    :meth:`compute_reward` (HER's relabelling; needs ``copy_info_dict=True``) subtracts it too.

    Why: on the dense ``-px`` reward alone SAC learns bang-bang control (+-0.8 of the range),
    and with a frame of latency and the servo lag it circles the goal at 0.5-2.5 px (measured:
    the shipped MicroPosition policy, 11-frame period); a cost on the action makes a small
    correction near the goal worth more than a saturated one.
    """

    def __init__(self, env: gym.Env, coef: float) -> None:
        super().__init__(env)
        if not (np.isfinite(coef) and coef > 0.0):
            raise ValueError(f"action_penalty={coef!r} must be a finite number > 0")
        self.coef = float(coef)
        self._inner_reward = env.get_wrapper_attr("compute_reward")

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        a = np.asarray(action, dtype=np.float64)
        cost = self.coef * float(np.dot(a.ravel(), a.ravel()))
        return obs, float(reward) - cost, terminated, truncated, {**info, "action_cost": cost}

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        reward = self._inner_reward(achieved_goal, desired_goal, info)
        if isinstance(info, Mapping):
            return reward - info.get("action_cost", 0.0)
        return reward - np.array([i.get("action_cost", 0.0) for i in info], dtype=np.float64)


class RandomStep(gym.Wrapper[Any, Any, Any, Any]):
    """Training only, MicroPosition: each episode's image step (the env's ``step_px``) gets a
    direction drawn uniformly, its length kept (70.7 px for the default (50, 50)).

    The registered task always steps by (+50, +50) px, so every start sees the same error
    direction and a policy trained on it alone corrects errors across that diagonal poorly
    (measured: SAC + HER hovered 4-7 px beside the goal in 5 of 20 episodes, moving along the
    diagonal only). Drawing the direction shows it every direction; the evaluation task is
    unchanged. Observations and actions are unchanged, so ``SB3Agent`` needs no inverse.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        step = getattr(env.unwrapped, "step_px", None)
        if step is None:
            raise ValueError(f"random_step needs MicroPosition's step_px; {env.spec} has none")
        self._length = float(np.linalg.norm(step))
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """The direction comes from ``seed`` when given, else from the env's ``np_random``;
        the step is the episode's ``step_px`` reset option."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = self._rng if self._rng is not None else self.env.unwrapped.np_random
        angle = rng.uniform(-np.pi, np.pi)
        step = self._length * np.array([np.cos(angle), np.sin(angle)])
        options = {**(options or {}), "step_px": step}
        return self.env.reset(seed=seed, options=options)


class LogReward(gym.Wrapper[Any, Any, Any, Any]):
    """Training only: the dense reward ``-d`` (feature distance, px) as ``-log(1 + d / floor)``;
    :meth:`compute_reward` (HER's relabelling) maps it the same way.

    Why: under ``-d`` the first second's errors of 10-100 px outweigh every sub-pixel one, and a
    correction that shortens the approach while it loosens the hold below 1 px scores better
    (measured: a residual policy's evaluation reward rose from the law's -1978 to -1243 while
    its hold fell from 100 % to 40 %). In log scale (floor 0.5 px) halving 0.6 px weighs 0.46 of
    halving 60 px; under ``-d`` it weighs 0.01.
    """

    def __init__(self, env: gym.Env, floor_px: float) -> None:
        super().__init__(env)
        if not (np.isfinite(floor_px) and floor_px > 0.0):
            raise ValueError(f"log_reward_px={floor_px!r} must be a finite number > 0")
        if getattr(env.unwrapped, "reward_type", "dense") != "dense":
            raise ValueError("a log reward needs the dense reward (reward_type='dense')")
        self.floor = float(floor_px)
        self._inner_reward = env.get_wrapper_attr("compute_reward")

    def _log(self, reward: Any) -> Any:
        return -np.log1p(-np.asarray(reward, dtype=np.float64) / self.floor)

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, float(self._log(reward)), terminated, truncated, info

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        return self._log(self._inner_reward(achieved_goal, desired_goal, info))


def make_env(
    env_id: str,
    env_kwargs: Mapping[str, Any] | None = None,
    rescale: bool = True,
    lost_as_timeout: bool = False,
    action_scale: float = 1.0,
    action_power: float = 1.0,
    random_step: bool = False,
    action_penalty: float = 0.0,
    history: HistorySpec | None = None,
    conditions: Conditions | None = None,
    residual: ResidualSpec | None = None,
    log_reward_px: float = 0.0,
) -> gym.Env:
    """The env a policy trains or is evaluated on, innermost first:

    ``gym.make(env_id, **env_kwargs)``, or with ``conditions`` a new env per episode with
    drawn kwargs (:class:`RandomConditions`, training; ``env_kwargs`` are its fixed ones);
    MicroPosition's step direction drawn per episode when ``random_step`` (:class:`RandomStep`,
    training); a loss of the features reported as a time-out when ``lost_as_timeout``
    (:class:`LostAsTimeout`, training); the action rescaled to [-1, 1] when ``rescale``
    (``action_scale`` times the bounds, bent by ``action_power``: :func:`rescale_wrapper`);
    the policy's recent actions and their effect in the observation (``history``,
    :class:`HistoryObservation`, training and evaluation); a cost on the rescaled action when
    ``action_penalty`` > 0 (:class:`ActionPenalty`, training). With ``residual`` the policy's
    [-1, 1] action is a correction of a law's (:class:`agents.sb3.residual.ResidualAction`, in
    place of the rescaling). ``log_reward_px`` > 0: the reward in log scale
    (:class:`LogReward`, training).

    A module-level function (picklable) for SB3's ``make_vec_env`` and ``SubprocVecEnv``.
    """
    ensure_registered(env_id)
    if conditions is not None and random_step:
        raise ValueError("random_step draws on one env; with conditions each episode has its own")
    if conditions is not None:
        env: gym.Env = RandomConditions(env_id, replace(conditions, fixed=dict(env_kwargs or {})))
    else:
        env = gym.make(env_id, **dict(env_kwargs or {}))
    if random_step:
        env = RandomStep(env)
    if lost_as_timeout:
        env = LostAsTimeout(env)
    if log_reward_px:
        env = LogReward(env, log_reward_px)
    if residual is not None:
        from agents.sb3.residual import ResidualAction  # it builds agents: imported late

        env = ResidualAction(env, residual)
    elif rescale:
        env = rescale_wrapper(env, action_scale, action_power)
    if history is not None and history.k:
        env = HistoryObservation(env, history)
    if action_penalty:
        env = ActionPenalty(env, action_penalty)
    return env


def scaled_box(space: spaces.Space[Any], scale: float = 1.0) -> spaces.Box:
    """``space`` (a Box) with its bounds multiplied by ``scale`` (in (0, 1])."""
    if not isinstance(space, spaces.Box):
        raise ValueError(f"action rescaling needs a Box action space, got {space!r}")
    if not (np.isfinite(scale) and 0.0 < scale <= 1.0):
        raise ValueError(f"action_scale={scale!r} must be in (0, 1]")
    if scale == 1.0:
        return space
    low = (np.asarray(space.low, dtype=np.float64) * scale).astype(space.dtype)
    high = (np.asarray(space.high, dtype=np.float64) * scale).astype(space.dtype)
    return spaces.Box(low, high, dtype=space.dtype)


def rescale_wrapper(env: gym.Env, scale: float = 1.0, power: float = 1.0) -> gym.Env:
    """Gymnasium's ``RescaleAction`` from [-1, 1] onto ``scale`` times the Box action bounds.

    ``scale`` < 1 narrows the policy's range to the speeds the task needs (the PA10's
    bounds, up to 2 pi rad/s, are far above them): first the action space is narrowed (an
    identity ``TransformAction``), then ``RescaleAction`` maps [-1, 1] onto it. ``power`` > 1
    first bends the policy's u in [-1, 1] to ``sign(u) |u|^power`` (:func:`bend`): the same
    top speed, finer steps near zero.
    """
    narrow = scaled_box(env.action_space, scale)
    if narrow is not env.action_space:
        env = gym.wrappers.TransformAction(env, lambda a: a, narrow)
    ones = np.ones(narrow.shape, dtype=narrow.dtype)
    env = gym.wrappers.RescaleAction(env, -ones, ones)
    check_power(power)
    if power != 1.0:
        unit = env.action_space
        env = gym.wrappers.TransformAction(env, lambda u: bend(u, power, unit.dtype), unit)
    return env


def check_power(power: float) -> None:
    if not (np.isfinite(power) and power >= 1.0):
        raise ValueError(f"action_power={power!r} must be a finite number >= 1")


def bend(u: ArrayLike, power: float, dtype: Any = np.float64) -> NDArray[Any]:
    """``sign(u) |u|^power`` of the policy's actions in [-1, 1] (``rescale_wrapper``)."""
    a = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
    return np.asarray(np.sign(a) * np.abs(a) ** power, dtype=dtype)


def unit_box(space: spaces.Box) -> spaces.Box:
    """The [-1, 1] Box that ``rescale_wrapper`` turns ``space`` into."""
    ones = np.ones(space.shape, dtype=space.dtype)
    return spaces.Box(-ones, ones, dtype=space.dtype)
