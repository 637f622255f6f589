"""The conditions a learned baseline is trained over: each episode draws its own.

The comparison study runs every agent under noise, latency, dropped frames, both zooms, a zoom
change mid-episode and every reference at several speeds. A policy trained on one setting
collapses outside it (measured on the first shipped models: 0 % hold at 3 frames of latency and
after a zoom change). :class:`Conditions` says which env arguments are drawn per episode and
from what range; :class:`RandomConditions` builds the episode's env with them
(``gym.make(id, **kwargs, **drawn)``: public arguments only, never the env's internals).
The ranges are saved with the model, so :class:`agents.sb3.SB3Agent` warns when it runs
outside them (:func:`outside`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

import uvs_gym

Range = tuple[float, float]


@dataclass(frozen=True)
class Conditions:
    """Per-episode draws of env arguments (None: the argument is not drawn).

    ``noise_px``, ``dropout_prob``: uniform in the range (dropouts in ``dropout_share`` of the
    episodes, none in the others); ``latency_frames``: uniform over the integers of the range;
    ``zoom``: log-uniform, and with probability ``zoom_change_prob`` one change at a time
    uniform in ``zoom_change_s`` to the zoom times a log-uniform ratio in ``zoom_change_ratio``
    (kept in the zoom range); ``trajectory``: one of the names; ``n_p``: log-uniform (the
    log-uniform ranges need low > 0).
    """

    noise_px: Range | None = (0.0, 0.6)
    latency_frames: tuple[int, int] | None = (0, 3)
    dropout_prob: Range | None = (0.0, 0.3)
    dropout_share: float = 0.5
    zoom: Range | None = None
    zoom_change_prob: float = 0.0
    zoom_change_s: Range = (0.3, 3.0)
    zoom_change_ratio: Range = (0.25, 4.0)
    trajectory: tuple[str, ...] | None = None
    n_p: Range | None = None
    fixed: dict[str, Any] = field(default_factory=dict)  # the env kwargs every episode has

    def __post_init__(self) -> None:
        for name in ("noise_px", "dropout_prob", "zoom", "n_p", "zoom_change_s"):
            r = getattr(self, name)
            if r is not None and not (len(r) == 2 and 0 <= r[0] <= r[1]):
                raise ValueError(f"conditions {name}={r!r} must be a (low, high) range >= 0")
        for name in ("zoom", "n_p", "zoom_change_ratio"):  # drawn log-uniform
            r = getattr(self, name)
            if r is not None and not (len(r) == 2 and 0 < r[0] <= r[1]):
                raise ValueError(f"conditions {name}={r!r} must be a (low, high) range > 0")
        if self.latency_frames is not None and not (
            0 <= self.latency_frames[0] <= self.latency_frames[1]
        ):
            raise ValueError(f"conditions latency_frames={self.latency_frames!r}: 0 <= low <= high")
        for name in ("dropout_share", "zoom_change_prob"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"conditions {name}={getattr(self, name)!r} must be in [0, 1]")
        drawn = set(self.drawn())
        clash = sorted(drawn & set(self.fixed))
        if clash:
            raise ValueError(f"conditions draw {clash} and also fix them in env kwargs")

    def drawn(self) -> list[str]:
        """The env arguments drawn per episode."""
        names = ("noise_px", "latency_frames", "dropout_prob", "trajectory", "n_p")
        out = [n for n in names if getattr(self, n) is not None]
        if self.zoom is not None:
            out += ["zoom", "zoom_schedule"] if self.zoom_change_prob else ["zoom"]
        return out

    def draw(self, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's env kwargs (``fixed`` updated by the draws)."""
        out: dict[str, Any] = dict(self.fixed)
        if self.noise_px is not None:
            out["noise_px"] = float(rng.uniform(*self.noise_px))
        if self.latency_frames is not None:
            low, high = self.latency_frames
            out["latency_frames"] = int(rng.integers(low, high + 1))
        if self.dropout_prob is not None:
            dropped = rng.random() < self.dropout_share
            out["dropout_prob"] = float(rng.uniform(*self.dropout_prob)) if dropped else 0.0
        if self.trajectory is not None:
            out["trajectory"] = str(self.trajectory[rng.integers(len(self.trajectory))])
        if self.n_p is not None:
            out["n_p"] = _log_uniform(rng, self.n_p)
        if self.zoom is not None:
            zoom = _log_uniform(rng, self.zoom)
            out["zoom"] = zoom
            if self.zoom_change_prob and rng.random() < self.zoom_change_prob:
                at = float(rng.uniform(*self.zoom_change_s))
                new = float(np.clip(zoom * _log_uniform(rng, self.zoom_change_ratio), *self.zoom))
                out["zoom_schedule"] = [(at, new)]
        return out

    def to_meta(self) -> dict[str, Any]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_meta(cls, meta: Mapping[str, Any]) -> Conditions:
        kwargs: dict[str, Any] = {
            k: tuple(v) if isinstance(v, list) else v for k, v in meta.items()
        }
        return cls(**kwargs)


def _log_uniform(rng: np.random.Generator, r: Range) -> float:
    low, high = r
    return float(np.exp(rng.uniform(np.log(low), np.log(high))))


def default_conditions(env_id: str, fixed: Mapping[str, Any] | None = None) -> Conditions:
    """The study's conditions for ``env_id``: noise 0-0.6 px, latency 0-3 frames, dropouts up
    to 30 %; zooms 0.9-4.5X on the micro stage (a zoom change in half the MicroPosition
    episodes, by a factor up to 4; in 30 % of the trajectory ones, by up to 1.5 so the tip
    stays in view); every reference at 0.4-7 px per frame on the trajectory IDs. Arguments in
    ``fixed`` are never drawn."""
    args = uvs_gym.env_defaults(env_id)
    fixed = dict(fixed or {})
    kw: dict[str, Any] = {}
    trajectory = "trajectory" in args
    if trajectory:
        from uvs_gym.trajectories import REFERENCES

        kw.update(trajectory=tuple(REFERENCES), n_p=(0.4, 7.0))
    if "zoom" in args:
        kw.update(zoom=(0.9, 4.5))
        if "zoom_schedule" in args:
            kw.update(
                zoom_change_prob=0.3 if trajectory else 0.5,
                zoom_change_ratio=(1 / 1.5, 1.5) if trajectory else (0.25, 4.0),
            )
    base = Conditions(**kw)
    drop: dict[str, Any] = {
        name: None for name in base.drawn() if name in fixed and name != "zoom_schedule"
    }
    if "zoom" in fixed or "zoom_schedule" in fixed:
        drop.update(zoom=None, zoom_change_prob=0.0)
    return Conditions(**{**kw, **drop}, fixed=fixed)


class RandomConditions(gym.Wrapper[Any, Any, Any, Any]):
    """Training only: every episode is a new ``gym.make(env_id, **conditions.draw(rng))``.

    The draws come from ``reset``'s ``seed`` when given, else from the generator seeded
    before (a first reset without a seed seeds it from the current env's ``np_random``); each
    episode's env is reset with a seed from the same generator, so a run is deterministic.
    ``self.drawn`` holds the episode's kwargs. The spaces are those of the first env (every
    draw must give the same; ValueError otherwise).
    """

    def __init__(self, env_id: str, conditions: Conditions) -> None:
        self.env_id = env_id
        self.conditions = conditions
        self.drawn: dict[str, Any] = dict(conditions.fixed)
        super().__init__(gym.make(env_id, **self.drawn))
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        elif self._rng is None:
            self._rng = np.random.default_rng(int(self.env.unwrapped.np_random.integers(2**31)))
        self.drawn = self.conditions.draw(self._rng)
        env = gym.make(self.env_id, **self.drawn)
        if env.observation_space != self.observation_space or env.action_space != self.action_space:
            raise ValueError(f"{self.env_id} with {self.drawn} has other spaces than the first env")
        self.env.close()
        self.env = env
        return self.env.reset(seed=int(self._rng.integers(2**31)), options=options)


def env_settings(env: gym.Env) -> dict[str, Any]:
    """The settings of a built env that a learned policy depends on (its public attributes):
    feature mode, noise, latency, dropouts, and where the task has them the zoom, its schedule,
    the reference and ``n_p``."""
    base: Any = env.unwrapped
    names = ("features", "noise_px", "latency_frames", "dropout_prob", "trajectory", "n_p")
    out = {name: getattr(base, name) for name in names if hasattr(base, name)}
    if hasattr(base, "zoom"):
        out["zoom"] = float(base.zoom)
        out["zoom_schedule"] = [list(z) for z in base.zoom_schedule]
    return out


def outside(
    conditions: Conditions, settings: Mapping[str, Any], defaults: Mapping[str, Any]
) -> list[str]:
    """How ``settings`` (:func:`env_settings`) lie outside what ``conditions`` trained over,
    one phrase per difference (empty: inside); ``defaults``: the trained env's defaults
    (``uvs_gym.env_defaults``) for arguments neither drawn nor fixed."""
    out: list[str] = []
    drawn = set(conditions.drawn())
    for name, value in settings.items():
        if name == "zoom_schedule":
            if value and not (conditions.zoom_change_prob or conditions.fixed.get(name)):
                out.append(f"zoom_schedule={value} (trained without zoom changes)")
        elif name in drawn:
            r: Any = getattr(conditions, name)
            if name == "trajectory":
                if value not in r:
                    out.append(f"trajectory={value!r} (trained on {list(r)})")
            elif not (r[0] - 1e-9 <= value <= r[1] + 1e-9):
                out.append(f"{name}={value:g} (trained over {r[0]:g}-{r[1]:g})")
        else:
            trained = conditions.fixed.get(name, defaults.get(name))
            if trained is not None and value != trained:
                out.append(f"{name}={value!r} (trained at {trained!r})")
    return out
