"""A features extractor for learning from images (imports torch; docs/images.md).

:class:`ImageGoalExtractor` is SB3's ``CombinedExtractor`` (NatureCNN on image keys, flatten
on vectors) on the keys named only, the vectors scaled to [-1, 1] by their Box bounds. With
``uvs_gym.wrappers.ImageObservation`` and ``MultiInputPolicy`` it keeps ``achieved_goal``
(the measured features s, kept in the observation for the reward and HER) out of the policy,
so the policy sees the scene through the image alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.preprocessing import is_image_space
from stable_baselines3.common.torch_layers import CombinedExtractor

IMAGE_GOAL_EXTRACTOR = f"{__name__}:ImageGoalExtractor"  # for policy_kwargs in JSON
IMAGE_GOAL_KEYS = ("image", "desired_goal")


class ImageGoalExtractor(CombinedExtractor):
    """``CombinedExtractor`` on ``keys`` of the observation only (default: the image and s*);
    every other key is ignored. Vector keys enter as ``(x - mid) / half_span`` of their
    finite Box bounds (s* in px spans hundreds of px; the image is scaled by SB3)."""

    def __init__(
        self,
        observation_space: spaces.Dict,
        keys: Sequence[str] = IMAGE_GOAL_KEYS,
        cnn_output_dim: int = 256,
    ) -> None:
        keys = list(keys)
        missing = [k for k in keys if k not in observation_space.spaces]
        if not keys or missing:
            raise ValueError(
                f"keys={keys!r}: each must be a key of the observation space "
                f"{list(observation_space.spaces)} (missing {missing})"
            )
        chosen = {k: observation_space.spaces[k] for k in keys}
        super().__init__(spaces.Dict(chosen), cnn_output_dim=cnn_output_dim)
        self._scaled: list[str] = []
        for key, space in chosen.items():
            if is_image_space(space) or not isinstance(space, spaces.Box):
                continue
            low, high = np.asarray(space.low, np.float64), np.asarray(space.high, np.float64)
            if not (np.isfinite(low).all() and np.isfinite(high).all() and (high > low).all()):
                raise ValueError(f"key {key!r} needs finite bounds, high > low, to be scaled")
            self.register_buffer(f"mid_{key}", th.as_tensor((low + high) / 2, dtype=th.float32))
            self.register_buffer(f"half_{key}", th.as_tensor((high - low) / 2, dtype=th.float32))
            self._scaled.append(key)

    def forward(self, observations: dict[str, Any]) -> th.Tensor:
        parts = []
        for key, extractor in self.extractors.items():
            x = observations[key]
            if key in self._scaled:
                x = (x - getattr(self, f"mid_{key}")) / getattr(self, f"half_{key}")
            parts.append(extractor(x))
        return th.cat(parts, dim=1)
