"""The learned baseline under the :class:`agents.base.Agent` interface: :class:`SB3Agent`.

A model trained by :class:`agents.sb3.trainer.Trainer` saw the env through
:func:`agents.sb3.wrappers.make_env`: the action rescaled to [-1, 1] (Gymnasium's
``RescaleAction``, bent by ``action_power``), its recent actions and their effect appended to
the observation (:class:`agents.sb3.history.History`) and the observation normalised by SB3's
``VecNormalize``. :class:`SB3Agent` applies the same transforms the other way, so it takes raw
env observations and returns physical velocities (rad/s, m/s):

1. the episode's :class:`History` (the same class training used) is appended;
2. the observation is normalised with the saved, frozen ``VecNormalize`` statistics;
3. the model predicts (deterministically) an action in [-1, 1];
4. the action is bent and mapped back to the env's bounds (the backward map of Gymnasium's
   ``rescale_box``), then made finite and clipped into the action space.

Batches go through the base ``Agent.predict`` (one history per env). Loading a model on an env
outside the conditions it was trained over warns, naming the difference.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers.utils import rescale_box

import uvs_gym
from agents.base import OBS_KEYS, Agent, FloatArray
from agents.sb3.conditions import Conditions, env_settings, outside
from agents.sb3.files import (
    INFERENCE_ONLY,
    META_ATTR,
    algo_class,
    algo_of,
    load_vecnormalize,
    model_file,
    shipped_baseline_path,
    shipped_env_ids,
    space_from_dict,
    space_mismatch,
    vecnormalize_path_for,
)
from agents.sb3.history import History, HistorySpec
from agents.sb3.wrappers import bend, scaled_box, unit_box

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize

SB3_PARAMS = ("vecnormalize", "algo", "device", "deterministic")  # make_sb3's keyword params


# -- the agent -------------------------------------------------------------------------------
class SB3Agent(Agent):
    """A trained Stable-Baselines3 model, run deterministically under the Agent interface.

    Args:
        model_or_path: a model zip written by ``scripts/train_baseline.py`` (or any SB3 zip),
            or an SB3 model in memory.
        env: the env it will run on (optional). Its observation and action spaces must be the
            ones the model was trained on (ValueError otherwise); its action bounds are the
            ones actions are mapped back to. Without it the spaces saved with the model are
            used.
        vecnormalize: the observation statistics: a ``VecNormalize`` (in memory, e.g. the
            training env's; used frozen), a path to its pickle, or None to look for the file
            beside the model (``NAME_vecnormalize.pkl``; none there: observations are not
            normalised). ``False``: never normalise.
        algo: the algorithm of a model path (``"sac"``, ``"td3"``, ``"ppo"``); default: read
            from the zip.
        device: torch device for loading (``"cpu"``).
        deterministic: use the policy's mean action (True, the default) in ``act``.
    """

    def __init__(
        self,
        model_or_path: BaseAlgorithm | str | Path,
        env: gym.Env | None = None,
        *,
        vecnormalize: VecNormalize | str | Path | bool | None = None,
        algo: str | None = None,
        device: str = "cpu",
        deterministic: bool = True,
    ) -> None:
        self.path: Path | None = None
        if isinstance(model_or_path, str | Path):
            path = model_file(model_or_path)
            self.path = path
            cls = algo_class(algo or algo_of(path))
            # inference only: no replay buffer (HER's would need an env at load time)
            self.model = cls.load(path, device=device, custom_objects=INFERENCE_ONLY)
        else:
            self.model = model_or_path
        meta = getattr(self.model, META_ATTR, None)
        self.meta: dict[str, Any] = dict(meta) if isinstance(meta, Mapping) else {}
        self.deterministic = bool(deterministic)

        obs_space = self.model.observation_space
        if not isinstance(obs_space, spaces.Dict) or set(obs_space.spaces) != set(OBS_KEYS):
            raise ValueError(
                f"the model was trained on {obs_space!r}; an SB3Agent needs the goal Dict "
                f"observation {OBS_KEYS}"
            )
        model_action = self.model.action_space
        if not isinstance(model_action, spaces.Box):
            raise ValueError(f"the model's action space must be a Box, got {model_action!r}")
        saved_env_action = self.meta.get("env_action_space")
        env_action = space_from_dict(saved_env_action) if saved_env_action else None
        saved_env_obs = self.meta.get("env_observation_space")
        trained_obs = space_from_dict(saved_env_obs) if saved_env_obs else obs_space
        if env is not None:
            self._check_env(env, trained_obs, model_action, env_action)
            for difference in self.differences(env):
                warnings.warn(f"{self._where()}: {difference}", UserWarning, stacklevel=2)
            action_space = env.action_space
        elif env_action is not None:
            action_space = env_action
        else:
            action_space = model_action
        assert isinstance(action_space, spaces.Box)
        self.rescaled = bool(self.meta.get("rescale_action", False)) or (
            saved_env_action is None
            and space_mismatch(action_space, model_action) is not None
            and space_mismatch(unit_box(action_space), model_action) is None
        )
        self.action_space = action_space
        self.observation_space = obs_space
        self.action_scale = float(self.meta.get("action_scale", 1.0))
        self.action_power = float(self.meta.get("action_power", 1.0))
        self.history = HistorySpec.from_meta(self.meta)
        if self.history.k and not self.rescaled:
            raise ValueError("a model with an action history must be trained on [-1, 1] actions")
        env_obs = trained_obs["observation"] if isinstance(trained_obs, spaces.Dict) else None
        goal = obs_space["achieved_goal"]
        if isinstance(env_obs, spaces.Box) and isinstance(goal, spaces.Box):
            n, m = action_space.shape[0], goal.shape[0]
            expected = env_obs.shape[0] + self.extra_inputs(n) + self.history.size(n, m)
            seen = obs_space["observation"].shape
            if seen != (expected,):
                raise ValueError(
                    f"the model{' ' + str(self.path) if self.path else ''} sees "
                    f"{seen} observation entries, but its env's "
                    f"{env_obs.shape[0]} and a {self.history} give {expected}: it was saved by "
                    f"another version of agents.sb3.history"
                )
        if self.rescaled:  # the backward map of the RescaleAction that training used
            narrow = scaled_box(action_space, self.action_scale)
            ones = np.ones(narrow.shape, dtype=narrow.dtype)
            _, _, self._to_env = rescale_box(narrow, -ones, ones)
        super().__init__(action_space)
        self.vecnormalize = self._stats(vecnormalize)

    def extra_inputs(self, n_actions: int) -> int:
        """Entries the model sees between the env's observation and the history (none)."""
        return 0

    def _where(self) -> str:
        return f"SB3 model {self.path}" if self.path else "the SB3 model"

    def differences(self, env: gym.Env) -> list[str]:
        """How ``env`` differs from what the model was trained on: another env id, or
        settings outside its training conditions (empty for a model without metadata)."""
        trained_id = self.meta.get("config", {}).get("env_id")
        env_id = env_id_of(env)
        out = []
        if trained_id and env_id and env_id != trained_id:
            out.append(f"trained on {trained_id}, running on {env_id}")
        saved = self.meta.get("conditions")
        if trained_id and env_id == trained_id:
            fixed = self.meta.get("config", {}).get("env_kwargs", {})
            conditions = (
                Conditions.from_meta(saved) if saved else Conditions(None, None, None, fixed=fixed)
            )
            out += outside(conditions, env_settings(env), uvs_gym.env_defaults(trained_id))
        return out

    def _check_env(
        self,
        env: gym.Env,
        trained_obs: spaces.Space[Any],
        model_action: spaces.Box,
        env_action: spaces.Space[Any] | None,
    ) -> None:
        """ValueError unless ``env`` has the spaces the model was trained on."""
        where = f" ({self.path})" if self.path else ""
        why = space_mismatch(trained_obs, env.observation_space)
        if why:
            raise ValueError(
                f"the model{where} was trained on a different observation space: the env's is {why}"
            )
        space = env.action_space
        if not isinstance(space, spaces.Box):
            raise ValueError(f"SB3Agent needs a Box action space, got {space!r}")
        if env_action is not None:
            why = space_mismatch(env_action, space)
        elif space_mismatch(space, model_action) is None:
            why = None
        else:  # a model without metadata: trained on the env's space or on its [-1, 1] image
            why = space_mismatch(unit_box(space), model_action)
            why = why and space_mismatch(model_action, space)
        if why:
            raise ValueError(
                f"the model{where} was trained on a different action space: the env's is {why}"
            )

    def _stats(self, vecnormalize: VecNormalize | str | Path | bool | None) -> VecNormalize | None:
        from stable_baselines3.common.vec_env import VecNormalize

        if vecnormalize is False:
            return None
        if vecnormalize is None or vecnormalize is True:
            found = self.path is not None and vecnormalize_path_for(self.path).is_file()
            if not found:
                if vecnormalize is True or self.meta.get("normalize_obs"):
                    raise FileNotFoundError(
                        f"the VecNormalize statistics of the model were not found (looked for "
                        f"{vecnormalize_path_for(self.path) if self.path else 'a model path'})"
                    )
                return None
            assert self.path is not None
            stats = load_vecnormalize(vecnormalize_path_for(self.path))
        elif isinstance(vecnormalize, VecNormalize):
            stats = vecnormalize
        else:
            stats = load_vecnormalize(vecnormalize)
        why = space_mismatch(self.observation_space, stats.observation_space)
        if why:
            raise ValueError(f"the VecNormalize statistics are for another observation: {why}")
        return stats

    # -- policy ------------------------------------------------------------------------------
    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        """The episode's :class:`History` and the action sent last (none yet)."""
        history = History(self.history, self.action_space.shape[0], obs["achieved_goal"].size)
        history.reset(obs)
        return _Episode(history)

    def policy_unit(self, state: _Episode, obs: Mapping[str, Any]) -> FloatArray:
        """The model's action in [-1, 1] for ``obs`` (history pushed, normalised)."""
        if state.last is not None:  # obs is what followed the last action
            state.history.push(state.last, obs)
        model_obs: dict[str, Any] = {k: v[None] for k, v in state.history.augment(obs).items()}
        if self.vecnormalize is not None:
            normalised = self.vecnormalize.normalize_obs(model_obs)
            assert isinstance(normalised, dict)
            model_obs = normalised
        action, _ = self.model.predict(model_obs, deterministic=self.deterministic)
        unit = np.asarray(action, dtype=np.float64).reshape(-1)
        state.last = unit
        return unit

    def compute_action(
        self, state: Any, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        a = np.asarray(self.policy_unit(state, obs), dtype=self.action_space.dtype)
        if self.rescaled:
            a = self._to_env(bend(a, self.action_power, a.dtype))  # power 1: identity
        return np.asarray(a, dtype=np.float64)


@dataclass
class _Episode:
    """What SB3Agent keeps per episode."""

    history: History
    last: FloatArray | None = None


def env_id_of(env: gym.Env) -> str | None:
    """The registered ID of ``env``: its spec's, or for an env built without ``gym.make`` (or
    unpickled) the first ID registered with its class as entry point; None if neither."""
    spec = getattr(env, "spec", None)
    if spec is not None:
        return str(spec.id)
    cls = type(env.unwrapped)
    entry = f"{cls.__module__}:{cls.__name__}"
    return next((k for k, s in gym.registry.items() if s.entry_point in (entry, cls)), None)


def shipped_or(env: gym.Env, path: str | Path | None, residual: bool = False) -> str | Path:
    """``path``, or without it the model (``residual``: the residual model) shipped for the
    env's ID (:func:`env_id_of`); ValueError naming the IDs that have one if there is none."""
    if path is not None:
        return path
    env_id = env_id_of(env)
    found = shipped_baseline_path(env_id, residual) if env_id else None
    if found is None:
        what, flag = ("residual model", " --residual") if residual else ("trained SB3 model", "")
        raise ValueError(
            f"no {what} is shipped for env {env_id!r}; shipped for: {shipped_env_ids(residual)}; "
            f"pass path= to a model trained with scripts/train_baseline.py{flag}"
        )
    return found


def check_params(name: str, params: Mapping[str, Any], valid: tuple[str, ...]) -> None:
    """ValueError naming the keyword parameters of agent ``name`` that are not ``valid``."""
    unknown = sorted(set(params) - set(valid))
    if unknown:
        raise ValueError(
            f"agent {name!r} got unknown parameter(s) {unknown}; valid: {['path', *valid]}"
        )


def make_sb3(env: gym.Env, path: str | Path | None = None, **params: Any) -> SB3Agent:
    """``agents.make("sb3", env, path=...)``: an :class:`SB3Agent` for ``env``.

    Without ``path`` the model shipped for the env's ID is loaded (:func:`shipped_or`).
    ``params``: :data:`SB3_PARAMS`.
    """
    check_params("sb3", params, SB3_PARAMS)
    return SB3Agent(shipped_or(env, path), env, **params)
