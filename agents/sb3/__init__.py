"""The learned baseline: Stable-Baselines3 policies under the :class:`agents.base.Agent`
interface, and how they are trained.

- :mod:`agents.sb3.agent`: :class:`SB3Agent` (raw observations in, physical velocities out)
  and :func:`make_sb3` (``agents.make("sb3", env)``: the model shipped for the env's ID);
- :mod:`agents.sb3.history`: what the policy sees of its own recent actions and their effect;
- :mod:`agents.sb3.conditions`: the env arguments drawn per training episode;
- :mod:`agents.sb3.wrappers`: the training env (:func:`make_env`) and the action rescaling;
- :mod:`agents.sb3.files`: the files of a model and reading them back;
- :mod:`agents.sb3.residual`: ``sb3-residual``, a model-free law's action times a learned,
  bounded gain (:class:`~agents.sb3.residual.ResidualAgent`, its training env and spec);
- :mod:`agents.sb3.features`: the goal-error features extractor (imports torch);
- :mod:`agents.sb3.image_features`: the extractor of image observations (imports torch);
- :mod:`agents.sb3.zoo`: what rl-baselines3-zoo's YAML names (imports SB3);
- :mod:`agents.sb3.config`: :class:`TrainConfig`, the algorithms' defaults and the input checks;
- :mod:`agents.sb3.trainer` and :mod:`agents.sb3.callbacks`: :class:`Trainer` (imports SB3).

Importing this package loads neither torch nor SB3; a model loads them when it is loaded.
"""

from typing import TYPE_CHECKING, Any

from agents.sb3.agent import SB3Agent, make_sb3
from agents.sb3.conditions import Conditions, RandomConditions, default_conditions
from agents.sb3.files import (
    BASELINE_DIR,
    META_ATTR,
    shipped_baseline_path,
    shipped_env_ids,
)
from agents.sb3.history import History, HistoryObservation, HistorySpec
from agents.sb3.wrappers import ActionPenalty, LostAsTimeout, RandomStep, make_env

if TYPE_CHECKING:
    from agents.sb3.config import TrainConfig
    from agents.sb3.trainer import Trainer

GOAL_ERROR_EXTRACTOR = "agents.sb3.features:GoalErrorExtractor"  # for policy_kwargs in JSON

__all__ = [
    "BASELINE_DIR",
    "GOAL_ERROR_EXTRACTOR",
    "META_ATTR",
    "ActionPenalty",
    "Conditions",
    "History",
    "HistoryObservation",
    "HistorySpec",
    "LostAsTimeout",
    "RandomConditions",
    "RandomStep",
    "SB3Agent",
    "TrainConfig",
    "Trainer",
    "default_conditions",
    "make_env",
    "make_sb3",
    "shipped_baseline_path",
    "shipped_env_ids",
]


def __getattr__(name: str) -> Any:
    """``Trainer`` and ``TrainConfig`` load SB3 on first use."""
    if name == "Trainer":
        from agents.sb3.trainer import Trainer

        return Trainer
    if name == "TrainConfig":
        from agents.sb3.config import TrainConfig

        return TrainConfig
    raise AttributeError(f"module 'agents.sb3' has no attribute {name!r}")
