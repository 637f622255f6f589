"""The one policy interface every agent meets: ``reset``, ``act`` and SB3's ``predict``.

An :class:`Agent` is driven either step by step (``reset`` then ``act``) or through SB3's
``PolicyPredictor`` protocol (``predict``), which also accepts a batch of observations from a
vector env and keeps one internal state per env index, so that
``stable_baselines3.common.evaluation.evaluate_policy`` runs any agent unchanged.

A subclass defines :meth:`Agent.compute_action` (the raw action for an observation) and, if
it remembers anything within an episode, :meth:`Agent.new_state`: everything that changes
during an episode lives in that per-episode *state* object, never on ``self``, so that
``predict`` keeps one state per env. A subclass may instead override ``act`` and ``reset``
and keep its episode on ``self``; ``predict`` then drives it for one env at a time.
"""

from __future__ import annotations

import copy
import inspect
from abc import ABCMeta
from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]
OBS_KEYS = ("observation", "achieved_goal", "desired_goal")
NEXT_STEP = AutoresetMode.NEXT_STEP
_OWN_STATE = "kept by the agent"  # predict's state of an env whose agent overrides act


def as_bounds(
    action_space: spaces.Box | None,
) -> tuple[FloatArray, FloatArray] | None:
    """(low, high) float64 bounds of a Box action space, or None for an unbounded agent."""
    if action_space is None:
        return None
    if not isinstance(action_space, spaces.Box) or len(action_space.shape) != 1:
        raise ValueError(f"action_space must be a 1-D gymnasium Box, got {action_space!r}")
    low = np.asarray(action_space.low, dtype=np.float64)
    high = np.asarray(action_space.high, dtype=np.float64)
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low <= high)):
        raise ValueError("action_space bounds must be finite with low <= high")
    return low, high


class Agent(metaclass=ABCMeta):  # noqa: B024 (__init_subclass__ asks for compute_action or act)
    """A visual-servoing policy: ``reset(obs, info)``, ``act(obs, info)``, and SB3's ``predict``.

    Args:
        action_space: the env's action ``Box``; actions are clipped into its bounds (the bounds
            the agent was built with) and returned with its dtype. ``None``: no bounds (actions
            are still always finite).

    ``autoreset_mode`` tells ``predict`` what the observation at an ``episode_start`` is:
    ``SAME_STEP`` (SB3's vector envs, and Gymnasium's in that mode) the new episode's first;
    ``NEXT_STEP`` (Gymnasium's default) the old episode's last, whose action the vector env
    ignores while it resets: ``predict`` returns zeros there and starts the env's new state on
    the next observation. ``agents.make`` on a vector env sets it from the env's metadata.
    """

    autoreset_mode: AutoresetMode = AutoresetMode.SAME_STEP

    def __init__(self, action_space: spaces.Box | None = None) -> None:
        if type(self) is Agent:
            raise TypeError("Agent is the base of agents: subclass it (see its docstring)")
        self._bounds = as_bounds(action_space)
        self._dtype = np.dtype(action_space.dtype) if action_space is not None else np.float64
        self._n_actions: int | None = None if action_space is None else action_space.shape[0]
        self._n_features: int | None = None
        self._state: Any = None
        self._env_index = 0

    # -- what a subclass defines -------------------------------------------------------------
    def __init_subclass__(cls, **kwargs: Any) -> None:
        """A concrete agent must say how it acts: refused at its definition otherwise."""
        super().__init_subclass__(**kwargs)
        if not inspect.isabstract(cls) and cls._acts_itself() and cls.act is Agent.act:
            raise TypeError(
                f"{cls.__name__} must define compute_action(state, obs, info) -> action (and "
                "new_state(obs, info) -> state, if it keeps per-episode state), or override "
                "act(obs, info) (and reset(obs, info))"
            )

    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        """A fresh per-episode state, for an episode starting at ``obs`` (default: None, an
        agent with nothing to remember)."""
        return None

    def compute_action(
        self, state: Any, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        """The raw action for ``obs`` (updates ``state`` in place); made finite and clipped by
        the caller. An agent that overrides ``act`` instead need not define it."""
        raise NotImplementedError(
            f"{type(self).__name__} overrides act, which called Agent.act: define "
            "compute_action(state, obs, info) instead"
        )

    @classmethod
    def _acts_itself(cls) -> bool:
        """Whether the class overrides ``act`` (and maybe ``reset``) in place of
        ``compute_action``: it keeps its episode on ``self``, so ``predict`` drives one env."""
        return cls.compute_action is Agent.compute_action

    @property
    def env_index(self) -> int:
        """The env whose observation the agent is handling: its index in the batch ``predict``
        drives, 0 in ``reset`` and ``act`` (for an agent that reads its env, as IBVS reads
        each sub-env's calibration)."""
        return self._env_index

    # -- step-by-step interface ------------------------------------------------------------
    def reset(self, obs: Mapping[str, ArrayLike], info: Mapping[str, Any] | None = None) -> None:
        """Start an episode at ``obs`` (the first observation ``env.reset`` returned)."""
        o = self.check_observation(obs)
        self._env_index = 0
        self._state = self.new_state(o, info)

    def act(
        self, obs: Mapping[str, ArrayLike], info: Mapping[str, Any] | None = None
    ) -> NDArray[Any]:
        """The action (inside the action bounds, finite) for the observation ``obs``."""
        o = self.check_observation(obs)
        self._env_index = 0
        if self._state is None:
            self._state = self.new_state(o, info)
        return self._finish(self.compute_action(self._state, o, info))

    # -- SB3 PolicyPredictor protocol ------------------------------------------------------
    def predict(
        self,
        observation: Mapping[str, ArrayLike],
        state: tuple[Any, ...] | None = None,
        episode_start: ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[Any], tuple[Any, ...] | None]:
        """SB3's ``predict`` for one Dict observation or a batch (leading env axis).

        ``state`` is the tuple this method returned last time (one per-episode state per env
        index); an env's state is made afresh where ``episode_start`` is true and on first
        sight (in ``NEXT_STEP`` autoreset mode on the observation after an episode start:
        see the class docstring). Agents are deterministic, so ``deterministic`` is ignored.
        """
        if not isinstance(observation, Mapping):
            raise ValueError(f"observation must be a dict with keys {OBS_KEYS}")
        batched = np.ndim(observation.get("observation", 0.0)) == 2
        batch = {k: np.asarray(v) for k, v in observation.items()}
        n_env = batch["observation"].shape[0] if batched else 1
        starts = (
            np.zeros(n_env, dtype=bool)
            if episode_start is None
            else np.broadcast_to(np.asarray(episode_start, dtype=bool).ravel(), (n_env,))
        )
        states: list[Any] = list(state) if state is not None else []
        if len(states) != n_env:
            states = [None] * n_env
        actions = []
        for i in range(n_env):
            self._env_index = i
            one = {k: (v[i] if batched else v) for k, v in batch.items()}
            o = self.check_observation(one)
            if starts[i] and states[i] is not None and self.autoreset_mode == NEXT_STEP:
                states[i] = None  # o ended the last episode; the env resets on this step
                actions.append(self._finish(np.zeros(o["observation"].size)))
                continue
            if self._acts_itself():
                if n_env > 1:
                    raise ValueError(
                        f"{type(self).__name__} overrides act and keeps its episode on self: "
                        "predict drives one env with it; define new_state and compute_action "
                        "for a batch"
                    )
                if states[i] is None or starts[i]:
                    self.reset(one, None)
                    states[i] = _OWN_STATE
                actions.append(self._finish(self.act(one, None)))
                continue
            if states[i] is None or starts[i]:
                states[i] = self.new_state(o, None)
            actions.append(self._finish(self.compute_action(states[i], o, None)))
        out = np.stack(actions) if batched else actions[0]
        return out, tuple(states)

    # -- helpers -----------------------------------------------------------------------------
    def check_observation(self, obs: Mapping[str, ArrayLike]) -> dict[str, FloatArray]:
        """``obs`` as float64 arrays; ValueError on missing keys, wrong shapes or NaN/inf."""
        if not isinstance(obs, Mapping) or any(k not in obs for k in OBS_KEYS):
            raise ValueError(f"observation must be a dict with keys {OBS_KEYS}")
        o = {k: np.asarray(obs[k], dtype=np.float64) for k in OBS_KEYS}
        for k, v in o.items():
            if v.ndim != 1 or v.size == 0:
                raise ValueError(f"observation[{k!r}] must be a non-empty 1-D array, got {v.shape}")
            if not np.all(np.isfinite(v)):
                raise ValueError(f"observation[{k!r}] must be finite, got {v}")
        n, m = o["observation"].size, o["achieved_goal"].size
        if o["desired_goal"].size != m:
            raise ValueError(
                f"desired_goal has {o['desired_goal'].size} features, achieved_goal has {m}"
            )
        if self._n_actions is None:
            self._n_actions = n
        elif n != self._n_actions:
            raise ValueError(f"observation['observation'] must have shape ({self._n_actions},)")
        if self._n_features is None:
            self._n_features = m
        elif m != self._n_features:
            raise ValueError(f"achieved_goal must have shape ({self._n_features},), got ({m},)")
        return o

    def _finish(self, action: ArrayLike) -> NDArray[Any]:
        """Finite (non-finite entries -> 0) and clipped into the bounds, in the space's dtype."""
        a = np.asarray(action, dtype=np.float64).ravel()
        a = np.where(np.isfinite(a), a, 0.0)
        if self._bounds is not None:
            a = np.clip(a, *self._bounds)
            # float32 rounding must not step outside the bounds either.
            out = a.astype(self._dtype)
            return np.clip(out, *(b.astype(self._dtype) for b in self._bounds))
        return a.astype(self._dtype)

    def copy_state(self) -> Any:
        """A deep copy of the current per-episode state (None before the first ``reset``)."""
        return copy.deepcopy(self._state)
