"""The residual learner ``sb3-residual``: a model-free law's action plus a learned, bounded
correction (residual policy learning: Silver et al. 2018; Johannink et al., ICRA 2019).

The law (by default ``rls-gauss-newton``, built by :func:`agents.make` from the env's
profile, as the study builds it) runs inside the agent on the observations alone, so the
learner still reads only observations. Per frame, with the law's action ``a_law`` (eq. 3.39
on the RLS estimate of eq. 3.54-3.55), the policy's ``c`` in [-1, 1] bent to
``b = sign(c) |c|^power`` and ``h = (high - low) / 2``, the correction is one of

    kind "gain" (default):  a = clip(a_law * exp(scale * b), low, high)
    kind "add":             a = clip(a_law + scale * h * b, low, high)

"gain" scales each joint's law action by a learned factor in [e^-scale, e^scale]: the
correction shrinks with the law's action, so near the goal, where the law's steps are a
thousandth of the range, it cannot jitter the hold (measured: three additive runs held the
PA10 goal in 40-80 % of their evaluations where the law holds in 100 %). "add" is bounded by
``scale`` of the range. With ``c = 0`` the action is the law's bit for bit. The policy sees the
observation with ``a_law / h`` appended (:func:`with_law_action`), then its own history
(``agents.sb3.history``). :class:`ResidualAction` is that env for training;
:class:`ResidualAgent` runs a trained model.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.base import Agent, FloatArray
from agents.sb3.agent import SB3Agent, check_params, shipped_or
from agents.sb3.files import META_ATTR, model_file, model_meta

RESIDUAL_PARAMS = ("vecnormalize", "device")  # make_residual's keyword params besides path
RESIDUAL_KINDS = ("gain", "add")


@dataclass(frozen=True)
class ResidualSpec:
    """The law under the correction, its kind (``"gain"``: a factor in [e^-scale, e^scale] on
    each joint's law action; ``"add"``: at most ``scale`` of the half-range added) and the
    bend of the policy's output (``power``: finer near zero)."""

    base: str = "rls-gauss-newton"
    scale: float = 0.7
    power: float = 1.0
    kind: str = "gain"

    def __post_init__(self) -> None:
        from agents.factory import CLASSICAL_AGENTS

        laws = tuple(a for a in CLASSICAL_AGENTS if a != "ibvs")  # IBVS reads the calibration
        if self.base not in laws:
            raise ValueError(f"residual base {self.base!r} must be a model-free law of {laws}")
        if not (np.isfinite(self.scale) and 0.0 < self.scale <= 1.0):
            raise ValueError(f"residual scale={self.scale!r} must be in (0, 1]")
        if not (np.isfinite(self.power) and self.power >= 1.0):
            raise ValueError(f"residual power={self.power!r} must be a finite number >= 1")
        if self.kind not in RESIDUAL_KINDS:
            raise ValueError(f"residual kind={self.kind!r}: choose one of {RESIDUAL_KINDS}")

    def to_meta(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> ResidualSpec:
        return cls(str(meta["base"]), float(meta["scale"]), float(meta["power"]), str(meta["kind"]))

    def combine(self, law: FloatArray, correction: Any, space: spaces.Box) -> FloatArray:
        """``a_law`` with the bent, bounded correction of this kind, clipped into ``space``."""
        low = np.asarray(space.low, dtype=np.float64)
        high = np.asarray(space.high, dtype=np.float64)
        c = np.clip(np.asarray(correction, dtype=np.float64).ravel(), -1.0, 1.0)
        bent = np.sign(c) * np.abs(c) ** self.power
        if self.kind == "gain":
            return np.asarray(np.clip(law * np.exp(self.scale * bent), low, high))
        return np.asarray(np.clip(law + self.scale * half_range(space) * bent, low, high))


def half_range(space: spaces.Box) -> FloatArray:
    return (np.asarray(space.high, dtype=np.float64) - np.asarray(space.low, dtype=np.float64)) / 2


def with_law_action(obs: Mapping[str, Any], law: FloatArray, space: spaces.Box) -> dict[str, Any]:
    """``obs`` with the law's action in half-ranges (in [-1, 1]) appended to ``observation``."""
    inner = np.asarray(obs["observation"])
    unit = np.clip(law / half_range(space), -1.0, 1.0)
    return {**obs, "observation": np.concatenate([inner, unit]).astype(inner.dtype)}


def law_observation_space(space: spaces.Dict, action: spaces.Box) -> spaces.Dict:
    """The goal Dict with ``observation`` widened by one [-1, 1] entry per joint."""
    inner = space["observation"]
    assert isinstance(inner, spaces.Box)
    n = action.shape[0]
    low = np.concatenate([inner.low, -np.ones(n)]).astype(inner.dtype)
    high = np.concatenate([inner.high, np.ones(n)]).astype(inner.dtype)
    return spaces.Dict({**space.spaces, "observation": spaces.Box(low, high, dtype=inner.dtype)})


class ResidualAction(gym.Wrapper[Any, Any, Any, Any]):
    """Training and evaluation env of a residual policy: the action is the correction in
    [-1, 1]; the law (``agents.make(residual.base, env)``, made afresh each episode from the
    episode's env, as the study makes it for each env) acts on every observation, and its
    action is in the next observation (:func:`with_law_action`)."""

    def __init__(self, env: gym.Env, spec: ResidualSpec) -> None:
        super().__init__(env)
        space, act = env.observation_space, env.action_space
        if not isinstance(space, spaces.Dict) or not isinstance(act, spaces.Box):
            raise ValueError("a residual policy needs a goal Dict observation and a Box action")
        self.residual = spec
        self.env_action_space = act
        ones = np.ones(act.shape, dtype=act.dtype)
        self.action_space = spaces.Box(-ones, ones, dtype=act.dtype)
        self.observation_space = law_observation_space(space, act)
        self._law: Agent | None = None
        self._law_action = np.zeros(act.shape)

    def _observe(self, obs: Mapping[str, Any], info: Mapping[str, Any]) -> dict[str, Any]:
        assert self._law is not None
        self._law_action = np.asarray(self._law.act(obs, info), dtype=np.float64)
        return with_law_action(obs, self._law_action, self.env_action_space)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        import agents

        obs, info = self.env.reset(seed=seed, options=options)
        self._law = agents.make(self.residual.base, self.env)
        self._law.reset(obs, info)
        return self._observe(obs, info), info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        a = self.residual.combine(self._law_action, action, self.env_action_space)
        obs, reward, terminated, truncated, info = self.env.step(
            a.astype(self.env_action_space.dtype)
        )
        if terminated or truncated:  # no law step on an episode's last observation
            seen = with_law_action(obs, self._law_action, self.env_action_space)
        else:
            seen = self._observe(obs, info)
        return seen, reward, terminated, truncated, info


class ResidualAgent(SB3Agent):
    """A trained residual policy (``agents.make("sb3-residual", env)``): the law's action
    with the model's correction, the law's state kept per episode beside the policy's.

    Args as :class:`SB3Agent`; ``env`` is required (the law is made for it)."""

    def __init__(self, model_or_path: Any, env: gym.Env, **kwargs: Any) -> None:
        if isinstance(model_or_path, str | Path):
            saved = model_meta(model_file(model_or_path)).get("residual")
        else:
            saved = dict(getattr(model_or_path, META_ATTR, None) or {}).get("residual")
        if not isinstance(saved, Mapping):
            raise ValueError(f"{model_or_path} is not a residual model (no 'residual' metadata)")
        self.residual = ResidualSpec.from_meta(saved)
        super().__init__(model_or_path, env, **kwargs)
        import agents

        self.law = agents.make(self.residual.base, env)

    def extra_inputs(self, n_actions: int) -> int:
        return n_actions  # the law's action

    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        law = self.law.check_observation(obs)
        return _ResidualEpisode(self.law.new_state(law, info), super().new_state(obs, info))

    def compute_action(
        self, state: Any, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        law = np.asarray(
            self.law._finish(self.law.compute_action(state.law, obs, info)), np.float64
        )
        seen = with_law_action(obs, law, self.action_space)
        return self.residual.combine(law, self.policy_unit(state.policy, seen), self.action_space)


@dataclass
class _ResidualEpisode:
    law: Any
    policy: Any


def make_residual(env: gym.Env, path: str | Path | None = None, **params: Any) -> ResidualAgent:
    """``agents.make("sb3-residual", env, path=...)``: without ``path`` the residual model
    shipped for the env's ID (:func:`agents.sb3.agent.shipped_or`)."""
    check_params("sb3-residual", params, RESIDUAL_PARAMS)
    return ResidualAgent(shipped_or(env, path, residual=True), env, **params)


def start_at_the_law(model: Any, std: float = 0.1) -> None:
    """A new SAC residual policy starts as the law (Johannink et al. start the residual at
    zero): the actor's mean layer zeroed, so its deterministic correction is 0, and its
    log-std layer made constant at ``log(std)``, so exploration moves the policy's ``c`` by
    about ``std`` instead of SAC's initial std of 1."""
    import torch

    actor = model.actor
    with torch.no_grad():
        for layer, bias in ((actor.mu, 0.0), (actor.log_std, float(np.log(std)))):
            layer.weight.zero_()
            layer.bias.fill_(bias)


def load_agent(path: str | Path, env: gym.Env, **kwargs: Any) -> SB3Agent:
    """The agent of a model file: :class:`ResidualAgent` for a residual model, else
    :class:`SB3Agent`."""
    cls = ResidualAgent if model_meta(path).get("residual") else SB3Agent
    return cls(path, env, **kwargs)
