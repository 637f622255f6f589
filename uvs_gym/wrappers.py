"""Observation wrappers of the uvs_gym envs for learning from images (docs/images.md).

:class:`ImageObservation` adds the raw camera view, without the overlay, at a small size, to
the goal Dict: ``{"observation", "achieved_goal", "desired_goal", "image"}``. The goal stays
as features (s* in px): the reward (``compute_reward``, of the error e = s - s*, eq. 3.25)
and hindsight relabelling keep working, and SB3's ``check_env`` finds the goal Dict it
expects of an env with ``compute_reward``.
"""

from __future__ import annotations

from collections import deque
from typing import Any, SupportsFloat

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import AddRenderObservation
from numpy.typing import NDArray

IMAGE_KEY = "image"  # the key of the camera view in the observation Dict
GOAL_KEYS = ("achieved_goal", "desired_goal")


def check_image_size(value: Any) -> tuple[int, int]:
    """``image_size=(W, H)``: two positive integers (numpy ones too); a ValueError naming the
    argument otherwise."""
    pair = not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and len(value) == 2
    if (
        not pair
        or not all(
            isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in value
        )
        or min(value) < 1
    ):
        raise ValueError(f"image_size={value!r} must be a (width, height) pair of positive ints")
    return int(value[0]), int(value[1])


class ImageObservation(gym.Wrapper[dict[str, Any], Any, dict[str, Any], Any]):
    """The env's goal Dict plus ``"image"``: its ``render()`` view, resized to ``image_size``
    (W, H) with OpenCV's area interpolation, as (H, W, 3) uint8 channel-last (SB3 transposes
    it for its CNN itself).

    The view comes through Gymnasium's ``AddRenderObservation``, so the env must be made with
    ``render_mode="rgb_array"`` and, so that s and s* are not drawn into the image,
    ``render_overlay=False``; ``render_camera`` chooses the sensor camera (default) or the
    scene view. Features, rewards, ``info`` and episode ends are the env's own;
    :meth:`compute_reward` is the env's (the image changes no reward).

    ``delayed`` (default True): the image reaches the policy as the features do, the frame of
    ``latency_frames`` steps ago, and a dropped frame (``info["features_valid"]`` False) holds
    the last valid one, so ``image`` is the frame ``achieved_goal`` was measured on. False
    gives the current view at every step.

    A policy that should learn from the image must not read ``achieved_goal`` (the measured
    features s): with SB3, ``agents.sb3.image_features.ImageGoalExtractor`` reads only the
    image and the goal.
    """

    def __init__(
        self, env: gym.Env[Any, Any], image_size: Any = (84, 84), delayed: bool = True
    ) -> None:
        self.image_size = check_image_size(image_size)
        if not isinstance(delayed, (bool, np.bool_)):
            raise ValueError(f"delayed={delayed!r} must be True or False")
        space = env.observation_space
        if not (isinstance(space, spaces.Dict) and all(k in space.spaces for k in GOAL_KEYS)):
            raise ValueError(
                f"ImageObservation needs a goal Dict observation space with {list(GOAL_KEYS)} "
                f"(a uvs_gym env), got {space}"
            )
        if env.render_mode != "rgb_array":
            raise ValueError(
                f"ImageObservation needs an env made with render_mode='rgb_array', got "
                f"render_mode={env.render_mode!r}"
            )
        if getattr(env.unwrapped, "render_overlay", False):
            raise ValueError(
                "ImageObservation needs the raw camera view: make the env with "
                "render_overlay=False (render_overlay=True draws s and s* into the image)"
            )
        super().__init__(AddRenderObservation(env, render_only=False, render_key=IMAGE_KEY))
        width, height = self.image_size
        self.observation_space = spaces.Dict(
            {
                **space.spaces,
                IMAGE_KEY: spaces.Box(0, 255, (height, width, 3), dtype=np.uint8),
            }
        )
        self.delayed = bool(delayed)
        self._frames: deque[NDArray[np.uint8]] = deque(maxlen=1)  # oldest first
        self._held: NDArray[np.uint8] | None = None  # the image last given

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._held = self.resize(obs[IMAGE_KEY])
        # read at each reset: a wrapper may draw the latency per episode
        latency = int(getattr(self.env.unwrapped, "latency_frames", 0)) if self.delayed else 0
        self._frames = deque([self._held] * (latency + 1), maxlen=latency + 1)
        return {**obs, IMAGE_KEY: self._held}, info

    def step(self, action: Any) -> tuple[dict[str, Any], SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._frames.append(self.resize(obs[IMAGE_KEY]))
        if not self.delayed or info.get("features_valid", True) or self._held is None:
            self._held = self._frames[0]  # the frame of latency_frames steps ago
        return {**obs, IMAGE_KEY: self._held}, reward, terminated, truncated, info

    def resize(self, view: NDArray[np.uint8]) -> NDArray[np.uint8]:
        """``view`` (H, W, 3) at ``image_size``: itself where the sizes agree, otherwise
        OpenCV's area interpolation (Gymnasium's ``ResizeObservation`` uses the same)."""
        width, height = self.image_size
        if view.shape[:2] == (height, width):
            return view
        return np.asarray(cv2.resize(view, (width, height), interpolation=cv2.INTER_AREA), np.uint8)

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        """The env's reward of the goals (of e = s - s*, eq. 3.25), for HER and SB3's checks."""
        env: Any = self.env.unwrapped
        return env.compute_reward(achieved_goal, desired_goal, info)
