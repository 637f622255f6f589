"""rl-baselines3-zoo's side of the learned baseline (imports SB3): what its YAML names.

``agents/hyperparams/sac.yml`` (:data:`HYPERPARAMS`) is rl-zoo's hyperparameter file for every
registered ID; this module exposes it as ``hyperparams``, so ``--conf-file agents.sb3.zoo``
finds it wherever the package is installed. Its entries name:

- :class:`ZooEnv` (``env_wrapper``): the env rl-zoo made becomes the training env of
  :func:`agents.sb3.wrappers.make_env` for the same ID and kwargs (conditions, time-outs, the
  action rescaling, the history), as ``scripts/train_baseline.py`` builds it;
- :class:`ZooMeta` (``callback``): the training metadata saved in the model, so
  :class:`agents.sb3.SB3Agent` (and :func:`zoo_agent` for a run folder) loads an rl-zoo model.
"""

from __future__ import annotations

from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import yaml
from gymnasium.envs.registration import EnvSpec
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.monitor import Monitor

from agents.jsonio import strict
from agents.sb3.agent import SB3Agent
from agents.sb3.config import TrainConfig
from agents.sb3.files import META_ATTR, space_to_dict
from agents.sb3.wrappers import make_env

HYPERPARAMS = Path(__file__).resolve().parent.parent / "hyperparams" / "sac.yml"
hyperparams: dict[str, Any] = yaml.safe_load(HYPERPARAMS.read_text())  # rl-zoo's --conf-file
META_KEY = "zoo_meta"  # the attribute of ZooEnv that ZooMeta reads


def made_kwargs(spec: EnvSpec) -> dict[str, Any]:
    """The kwargs ``gym.make`` was given beyond the ID's registered ones (and
    ``max_episode_steps`` when it is not the registered limit)."""
    registered = gym.spec(spec.id)
    out = {
        k: v
        for k, v in spec.kwargs.items()
        if k not in registered.kwargs or not np.array_equal(registered.kwargs[k], v)
    }
    if spec.max_episode_steps != registered.max_episode_steps:
        out["max_episode_steps"] = spec.max_episode_steps
    return out


class ZooEnv(gym.Wrapper[Any, Any, Any, Any]):
    """rl-zoo's ``env_wrapper`` (the first of the list): the training env of
    :func:`agents.sb3.wrappers.make_env` in place of the env rl-zoo made.

    rl-zoo makes ``gym.make(id, **env_kwargs)`` and wraps it in SB3's ``Monitor``; the ID and
    kwargs are read back from its spec (:func:`made_kwargs`), and the new env goes under the
    ``Monitor``, which logs its episodes. The arguments are :class:`TrainConfig`'s:
    ``conditions`` None (every episode has the given kwargs), ``{}`` (the study's, drawn per
    episode: :class:`agents.sb3.conditions.RandomConditions`) or overrides of them. rl-zoo wraps
    its evaluation env the same way, so its evaluations draw the conditions too.
    ``zoo_meta`` holds what :class:`ZooMeta` saves with the model.
    """

    def __init__(
        self,
        env: gym.Env,
        action_scale: float = 1.0,
        action_power: float = 1.0,
        history: int = 0,
        history_changes: bool = False,
        conditions: dict[str, Any] | None = None,
        lost_as_timeout: bool = True,
    ) -> None:
        if env.spec is None:
            raise ValueError(f"ZooEnv needs an env made by gym.make (it reads env.spec), got {env}")
        cfg = TrainConfig(
            env_id=env.spec.id,
            env_kwargs=made_kwargs(env.spec),
            action_scale=action_scale,
            action_power=action_power,
            history=history,
            history_changes=history_changes,
            conditions=conditions,
            lost_as_timeout=lost_as_timeout,
        )
        drawn = cfg.training_conditions()
        raw = (env.observation_space, env.action_space)
        training = make_env(
            cfg.env_id,
            cfg.env_kwargs,
            lost_as_timeout=cfg.lost_as_timeout,
            action_scale=cfg.action_scale,
            action_power=cfg.action_power,
            history=cfg.history_spec,
            conditions=drawn,
        )
        super().__init__(_reseat(env, training))
        keys = ("env_id", "env_kwargs", "action_scale", "action_power", "history")
        self.zoo_meta: dict[str, Any] = strict(
            {
                "config": {
                    **{k: getattr(cfg, k) for k in keys},
                    "history_changes": cfg.history_changes,
                    "conditions": conditions,
                    "lost_as_timeout": cfg.lost_as_timeout,
                },
                "rescale_action": True,
                "action_scale": cfg.action_scale,
                "action_power": cfg.action_power,
                "history": cfg.history_spec.to_meta(),
                "conditions": None if drawn is None else drawn.to_meta(),
                "env_observation_space": space_to_dict(raw[0]),
                "env_action_space": space_to_dict(raw[1]),
            }
        )


def _reseat(made: gym.Env, training: gym.Env) -> gym.Env:
    """``training`` in place of the env rl-zoo ``made``: under its ``Monitor`` if it has one."""
    if isinstance(made, Monitor):
        inner, made.env = made.env, training
        inner.close()
        return made
    made.close()
    return training


class ZooMeta(BaseCallback):
    """rl-zoo's ``callback``: at the start of training, the model gets the training metadata
    (:data:`agents.sb3.files.META_ATTR`, saved in its zip) of its :class:`ZooEnv`, its
    algorithm, whether its observations are normalised, and the versions that trained it."""

    def _on_training_start(self) -> None:
        from agents.sb3.trainer import versions

        try:
            meta = dict(self.training_env.get_attr(META_KEY, [0])[0])
        except AttributeError:
            raise ValueError(
                "agents.sb3.zoo.ZooMeta needs agents.sb3.zoo.ZooEnv first in env_wrapper"
            ) from None
        meta.update(
            algo=type(self.model).__name__.lower(),
            normalize_obs=self.model.get_vec_normalize_env() is not None,
            versions={**versions(), "rl_zoo3": metadata.version("rl_zoo3")},
            trainer="rl_zoo3",
        )
        setattr(self.model, META_ATTR, meta)

    def _on_step(self) -> bool:
        return True


def zoo_agent(run: str | Path, env: gym.Env | None = None, best: bool = False) -> SB3Agent:
    """The :class:`SB3Agent` of an rl-zoo run folder (``logs/sac/<env name>_<N>``): its final
    model ``<env name>.zip`` (``best``: ``best_model.zip``, rl-zoo's best evaluation) with the
    ``VecNormalize`` statistics rl-zoo saved in ``<env name>/vecnormalize.pkl``."""
    run = Path(run)
    configs = sorted(run.glob("*/config.yml"))  # rl-zoo's <env name>/config.yml
    if not configs:
        raise FileNotFoundError(f"{run} is not an rl-zoo run folder (no <env name>/config.yml)")
    folder = configs[0].parent
    model = run / ("best_model.zip" if best else f"{folder.name}.zip")
    if not model.is_file():
        raise FileNotFoundError(f"no rl-zoo model {model}")
    stats = folder / "vecnormalize.pkl"
    return SB3Agent(model, env, vecnormalize=stats if stats.is_file() else None)
