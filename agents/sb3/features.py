"""The goal-error features extractor of a learned baseline's networks (imports torch).

:class:`GoalErrorExtractor` is part of the policy (saved in the model); it is named in JSON
hyperparameters as :data:`GOAL_ERROR_EXTRACTOR`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

GOAL_ERROR_EXTRACTOR = f"{__name__}:GoalErrorExtractor"  # agents.sb3.GOAL_ERROR_EXTRACTOR


class GoalErrorExtractor(BaseFeaturesExtractor):
    """Policy input of a goal Dict: ``observation`` (as given, e.g. normalised, with its
    history), ``achieved_goal`` as a fraction of the feature box around its centre, and the
    goal error ``desired_goal - achieved_goal`` in units of ``error_scale_px`` (clipped to
    +-``error_clip``). Goals must reach it in pixels (``VecNormalize`` with
    ``norm_obs_keys=["observation"]``).

    Why: with both goals normalised apart (std ~100 px over the image) a 1 px error is 0.01
    of an input unit, and the first layer must cancel two large inputs to within that to see
    it: SAC + HER on MicroPosition then hovered 4-7 px off the goal. Taking the difference
    inside the network keeps HER exact (it relabels ``desired_goal`` in pixels; the error
    follows) and makes 1 px 0.1 of an input unit.
    """

    def __init__(
        self, observation_space: spaces.Dict, error_scale_px: float = 10.0, error_clip: float = 10.0
    ) -> None:
        sub: dict[str, Any] = dict(observation_space.spaces)
        n, m = sub["observation"].shape[0], sub["achieved_goal"].shape[0]
        super().__init__(observation_space, n + 2 * m)
        low = th.as_tensor(np.asarray(sub["achieved_goal"].low), dtype=th.float32)
        high = th.as_tensor(np.asarray(sub["achieved_goal"].high), dtype=th.float32)
        self.register_buffer("mid", (low + high) / 2)
        self.register_buffer("span", high - low)
        self.error_scale = float(error_scale_px)
        self.error_clip = float(error_clip)

    def forward(self, obs: dict[str, Any]) -> Any:
        a, d = obs["achieved_goal"], obs["desired_goal"]
        error = th.clamp((d - a) / self.error_scale, -self.error_clip, self.error_clip)
        return th.cat([obs["observation"], (a - self.mid) / self.span, error], dim=1)
