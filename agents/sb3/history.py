"""What a learned policy sees beyond one observation: its own recent actions and their effect.

A model-free agent adapts because it estimates the Jacobian from the joint steps it took and
the feature changes they caused (thesis eq. 3.50-3.55). :class:`History` gives a policy the
same raw material: its last ``k`` actions (in [-1, 1], as the network output them) and, with
``changes``, the last ``k`` encoder changes ``q_t - q_{t-1}`` (the joint steps of eq. 3.50),
feature changes ``s_t - s_{t-1}`` and goal changes ``s*_t - s*_{t-1}`` (px per frame; the
goal's motion is the feed-forward of eq. 3.56). With a
frame of latency and the servo lag the observation alone is not a Markov state either; the
actions complete it (delayed-MDP state augmentation).

The same :class:`History` builds the vector in training (:class:`HistoryObservation`) and in
:class:`agents.sb3.SB3Agent`, so the two cannot drift apart. It never sees the zoom, the
latency or the true Jacobian.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class HistorySpec:
    """``k`` past actions, and with ``changes`` the ``k`` past encoder, feature and goal
    changes."""

    k: int = 0
    changes: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.k, bool) or not isinstance(self.k, int) or self.k < 0:
            raise ValueError(f"history k={self.k!r} must be an integer >= 0")
        if self.changes and self.k == 0:
            raise ValueError("history changes need k >= 1")

    def size(self, n_actions: int, n_features: int) -> int:
        """Entries appended to ``observation`` (encoders: one per action)."""
        return self.k * (n_actions + (n_actions + 2 * n_features if self.changes else 0))

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> HistorySpec:
        """The spec a model was trained with (none: no history)."""
        history = meta.get("history")
        if isinstance(history, Mapping):
            return cls(int(history.get("k", 0)), bool(history.get("changes", False)))
        return cls()

    def to_meta(self) -> dict[str, Any]:
        return {"k": self.k, "changes": self.changes}


class History:
    """The per-episode buffer of a :class:`HistorySpec` (newest first)."""

    def __init__(self, spec: HistorySpec, n_actions: int, n_features: int) -> None:
        self.spec = spec
        k = spec.k if spec.changes else 0
        self.actions = np.zeros((spec.k, n_actions))
        self.joint_changes = np.zeros((k, n_actions))
        self.feature_changes = np.zeros((k, n_features))
        self.goal_changes = np.zeros_like(self.feature_changes)
        self._q = np.zeros(n_actions)
        self._s = np.zeros(n_features)
        self._g = np.zeros(n_features)

    def reset(self, obs: Mapping[str, Any]) -> None:
        """A new episode starting at ``obs``: no past actions, no changes."""
        for buffer in (self.actions, self.joint_changes, self.feature_changes, self.goal_changes):
            buffer[:] = 0.0
        self._q = np.array(obs["observation"], dtype=np.float64)[: self.actions.shape[1]]
        self._s = np.array(obs["achieved_goal"], dtype=np.float64)
        self._g = np.array(obs["desired_goal"], dtype=np.float64)

    def push(self, action: Any, obs: Mapping[str, Any]) -> None:
        """The policy sent ``action`` (in [-1, 1]) and then observed ``obs``."""
        if self.spec.k == 0:
            return
        self.actions = np.roll(self.actions, 1, axis=0)
        self.actions[0] = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        if self.spec.changes:
            q = np.asarray(obs["observation"], dtype=np.float64)[: self._q.size]
            s = np.asarray(obs["achieved_goal"], dtype=np.float64)
            g = np.asarray(obs["desired_goal"], dtype=np.float64)
            self.joint_changes = np.roll(self.joint_changes, 1, axis=0)
            self.feature_changes = np.roll(self.feature_changes, 1, axis=0)
            self.goal_changes = np.roll(self.goal_changes, 1, axis=0)
            self.joint_changes[0] = q - self._q
            self.feature_changes[0] = s - self._s
            self.goal_changes[0] = g - self._g
            self._q, self._s, self._g = q.copy(), s.copy(), g.copy()

    def vector(self) -> FloatArray:
        parts = (self.actions, self.joint_changes, self.feature_changes, self.goal_changes)
        return np.concatenate([p.ravel() for p in parts])

    def augment(self, obs: Mapping[str, Any]) -> dict[str, Any]:
        """``obs`` with the history appended to ``observation`` (its dtype kept)."""
        inner = np.asarray(obs["observation"])
        joined = np.concatenate([inner, self.vector()]).astype(inner.dtype)
        return {**obs, "observation": joined}


class HistoryObservation(gym.Wrapper[Any, Any, Any, Any]):
    """Training and evaluation: :class:`History` appended to ``observation``. Apply it to the
    [-1, 1] action the policy outputs (outside the rescaling); ``SB3Agent`` rebuilds it."""

    def __init__(self, env: gym.Env, spec: HistorySpec) -> None:
        super().__init__(env)
        space, act = env.observation_space, env.action_space
        if not isinstance(space, spaces.Dict) or not isinstance(act, spaces.Box):
            raise ValueError("a history needs a goal Dict observation and a Box action")
        inner, goal = space["observation"], space["achieved_goal"]
        assert isinstance(inner, spaces.Box) and isinstance(goal, spaces.Box)
        n, m = act.shape[0], goal.shape[0]
        k = spec.k if spec.changes else 0
        reach = np.asarray(inner.high - inner.low, dtype=np.float64)[:n]  # the encoders
        span = np.asarray(goal.high - goal.low, dtype=np.float64)
        extra_high = np.concatenate([np.ones(spec.k * n), np.tile(reach, k), np.tile(span, 2 * k)])
        self.observation_space = spaces.Dict(
            {
                **space.spaces,
                "observation": spaces.Box(
                    np.concatenate([inner.low, -extra_high]).astype(inner.dtype),
                    np.concatenate([inner.high, extra_high]).astype(inner.dtype),
                    dtype=inner.dtype,
                ),
            }
        )
        self.history = History(spec, n, m)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        obs, info = self.env.reset(seed=seed, options=options)
        self.history.reset(obs)
        return self.history.augment(obs), info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.history.push(action, obs)
        return self.history.augment(obs), reward, terminated, truncated, info
