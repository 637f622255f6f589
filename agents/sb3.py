"""The learned baseline: a trained Stable-Baselines3 policy under the :class:`Agent` interface.

A model is trained by ``scripts/train_baseline.py`` on an env wrapped as :func:`make_env`
wraps it: the action rescaled to [-1, 1] (Gymnasium's ``RescaleAction``) and the observation
normalised by SB3's ``VecNormalize`` (running mean and variance, statistics saved beside the
model). :class:`SB3Agent` applies the same transforms in the other direction, so it takes raw
env observations and returns physical velocities in the env's units (rad/s, m/s):

1. the observation is normalised with the saved, frozen ``VecNormalize`` statistics
   (``VecNormalize.normalize_obs``, the function training used);
2. the model predicts (deterministically) an action in [-1, 1];
3. the action is mapped back to the env's bounds with the backward map of Gymnasium's
   ``rescale_box`` (the function ``RescaleAction`` itself applies; onto ``action_scale``
   times the bounds when the model was trained so), then made finite and clipped into the
   action space (:meth:`Agent._finish`).

Training-only pieces, which change neither observations nor actions (so nothing to undo):
:class:`LostAsTimeout` (features lost reported as a time-out) and :class:`RandomStep`
(MicroPosition's step direction drawn per episode). :class:`GoalErrorExtractor` is part of the
policy network (saved in the model): it feeds the goal error in pixels to the networks.

Files of a model ``NAME.zip`` (the script writes them together): ``NAME_vecnormalize.pkl``
(the statistics) and ``NAME_hyperparams.json`` (how it was trained); a checkpoint
``NAME_<N>_steps.zip`` has ``NAME_vecnormalize_<N>_steps.pkl``. The model zip also carries
the same metadata (:data:`META_ATTR`): env id and kwargs, the env's spaces and whether actions
were rescaled, so a model loads without its JSON.

Stable-Baselines3 and torch are imported only when a model is loaded: ``import agents``
works without the ``rl`` extra.
"""

from __future__ import annotations

import importlib
import json
import pickle
import re
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers.utils import rescale_box
from numpy.typing import ArrayLike, NDArray

from agents.base import OBS_KEYS, Agent, FloatArray

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize

META_ATTR = "uvs_gym_meta"  # the attribute of a model that carries its training metadata
BASELINE_DIR = Path(__file__).resolve().parent / "baselines"
# env id -> the model shipped for it (in BASELINE_DIR; see its README.md)
SHIPPED_BASELINES: dict[str, str] = {
    "uvs_gym/MicroPosition-v0": "MicroPosition-v0_sac.zip",
    "uvs_gym/PA10ShapeAlign-v0": "PA10ShapeAlign-v0_sac.zip",
}
SB3_PARAMS = ("vecnormalize", "algo", "device", "deterministic")  # make_sb3's keyword params
INFERENCE_ONLY: dict[str, Any] = {
    "replay_buffer_class": None,
    "replay_buffer_kwargs": {},
    "buffer_size": 1,
}
_CHECKPOINT = re.compile(r"^(?P<prefix>.*)_(?P<steps>\d+)_steps$")


# -- the training-side transforms (their inverse is SB3Agent) ---------------------------------
def ensure_registered(env_id: str) -> None:
    """Import the namespace module of ``env_id`` (``uvs_gym`` for ``uvs_gym/...``) if the id
    is not registered yet: worker processes of a ``SubprocVecEnv`` start without it."""
    if env_id not in gym.registry and "/" in env_id:
        try:
            importlib.import_module(env_id.split("/", 1)[0])
        except ImportError:
            pass


class LostAsTimeout(gym.Wrapper[Any, Any, Any, Any]):
    """Training only: an episode that ends because the features left the image
    (``info["features_lost"]``) is reported as truncated, not terminated.

    Every reward of these envs is <= 0 (dense ``-px``, sparse ``-1`` per step away from the
    goal), so a terminal state is worth 0, the best value there is: an agent that may end its
    episode by driving the features out of the image learns to do so (measured: SAC + HER on
    MicroPosition, sparse reward, left the image within 16 steps). As a time-out the value is
    bootstrapped from the state where the features were lost, which is as far from the goal as
    it looks. Observations and actions are unchanged, so ``SB3Agent`` needs no inverse.
    """

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated and info.get("features_lost", False):
            terminated, truncated = False, True
        return obs, reward, terminated, truncated, info


def with_previous_action(obs: Mapping[str, Any], previous: NDArray[Any]) -> dict[str, Any]:
    """``obs`` with the previous [-1, 1] action appended to ``observation`` (single or batch)."""
    joined = np.concatenate([np.asarray(obs["observation"]), previous], axis=-1)
    return {**obs, "observation": joined.astype(np.asarray(obs["observation"]).dtype)}


class PreviousAction(gym.Wrapper[Any, Any, Any, Any]):
    """Training and evaluation: the policy's previous action (in [-1, 1], zero after a reset)
    is appended to ``observation``; :class:`SB3Agent` keeps it per episode for such models.

    Why: with a frame of latency and the servo lag the encoders and image features alone do
    not tell the policy what it has already set in motion (the state is not Markov); SAC on
    them learned bang-bang control that circles the goal at 0.5-2.5 px (the first shipped
    MicroPosition policy: +-0.8 of its range, an 11-frame period). The previous action
    completes the state (delayed-MDP state augmentation).
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        space, act = env.observation_space, env.action_space
        if not isinstance(space, spaces.Dict) or not isinstance(act, spaces.Box):
            raise ValueError("PreviousAction needs a goal Dict observation and a Box action")
        inner = space["observation"]
        assert isinstance(inner, spaces.Box)
        low = np.concatenate([inner.low, act.low]).astype(inner.dtype)
        high = np.concatenate([inner.high, act.high]).astype(inner.dtype)
        self.observation_space = spaces.Dict(
            {**space.spaces, "observation": spaces.Box(low, high, dtype=inner.dtype)}
        )
        self._low, self._high = act.low, act.high
        self._previous = np.zeros(act.shape, dtype=inner.dtype)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        self._previous[:] = 0.0
        obs, info = self.env.reset(seed=seed, options=options)
        return with_previous_action(obs, self._previous), info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._previous[:] = np.clip(np.asarray(action, dtype=np.float64), self._low, self._high)
        return with_previous_action(obs, self._previous), reward, terminated, truncated, info


class ActionPenalty(gym.Wrapper[Any, Any, Any, Any]):
    """Training only: the reward less ``coef * ||a||^2`` of the policy's action ``a`` in [-1, 1]
    (apply it outside the rescaling); ``info["action_cost"]`` carries the term, so
    :meth:`compute_reward` (HER's relabelling; needs ``copy_info_dict=True``) subtracts it too.

    Why: on the dense ``-px`` reward alone SAC learns bang-bang control (+-0.8 of the range),
    and with a frame of latency and the servo lag it circles the goal at 0.5-2.5 px (measured:
    the shipped MicroPosition policy, 11-frame period); a cost on the action makes a small
    correction near the goal worth more than a saturated one.
    """

    def __init__(self, env: gym.Env, coef: float) -> None:
        super().__init__(env)
        if not (np.isfinite(coef) and coef > 0.0):
            raise ValueError(f"action_penalty={coef!r} must be a finite number > 0")
        self.coef = float(coef)
        self._inner_reward = env.get_wrapper_attr("compute_reward")

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        a = np.asarray(action, dtype=np.float64)
        cost = self.coef * float(np.dot(a.ravel(), a.ravel()))
        return obs, float(reward) - cost, terminated, truncated, {**info, "action_cost": cost}

    def compute_reward(self, achieved_goal: Any, desired_goal: Any, info: Any) -> Any:
        reward = self._inner_reward(achieved_goal, desired_goal, info)
        if isinstance(info, Mapping):
            return reward - info.get("action_cost", 0.0)
        return reward - np.array([i.get("action_cost", 0.0) for i in info], dtype=np.float64)


class RandomStep(gym.Wrapper[Any, Any, Any, Any]):
    """Training only, MicroPosition: each episode's image step (the env's ``step_px``) gets a
    direction drawn uniformly, its length kept (70.7 px for the default (50, 50)).

    The registered task always steps by (+50, +50) px, so every start sees the same error
    direction and a policy trained on it alone corrects errors across that diagonal poorly
    (measured: SAC + HER hovered 4-7 px beside the goal in 5 of 20 episodes, moving along the
    diagonal only). Drawing the direction shows it every direction; the evaluation task is
    unchanged. Observations and actions are unchanged, so ``SB3Agent`` needs no inverse.
    """

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        task = getattr(env.unwrapped, "task", None)
        step = getattr(task, "step_px", None)
        if step is None:
            raise ValueError(f"random_step needs MicroPosition's step_px; {env.spec} has none")
        self._task: Any = task
        self._length = float(np.linalg.norm(step))
        self._rng: np.random.Generator | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """The direction comes from ``seed`` when given, else from the env's ``np_random``."""
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        rng = self._rng if self._rng is not None else self.env.unwrapped.np_random
        angle = rng.uniform(-np.pi, np.pi)
        self._task.step_px = self._length * np.array([np.cos(angle), np.sin(angle)])
        return self.env.reset(seed=seed, options=options)


def make_env(
    env_id: str,
    env_kwargs: Mapping[str, Any] | None = None,
    rescale: bool = True,
    lost_as_timeout: bool = False,
    action_scale: float = 1.0,
    action_power: float = 1.0,
    random_step: bool = False,
    action_penalty: float = 0.0,
    previous_action: bool = False,
) -> gym.Env:
    """``gym.make(env_id, **env_kwargs)``, its action rescaled to [-1, 1] when ``rescale``
    (-1 and 1 meaning ``action_scale`` times the bounds, bent by ``action_power``, see
    :func:`rescale_wrapper`), a loss
    of the features reported as a time-out when ``lost_as_timeout`` (:class:`LostAsTimeout`,
    for training), MicroPosition's step direction drawn per episode when ``random_step``
    (:class:`RandomStep`, for training) and a cost on the rescaled action when
    ``action_penalty`` > 0 (:class:`ActionPenalty`, for training); the previous action in the
    observation when ``previous_action`` (:class:`PreviousAction`, training and evaluation).

    A module-level function (picklable) for SB3's ``make_vec_env`` and ``SubprocVecEnv``.
    """
    ensure_registered(env_id)
    env = gym.make(env_id, **dict(env_kwargs or {}))
    if random_step:
        env = RandomStep(env)
    if lost_as_timeout:
        env = LostAsTimeout(env)
    if rescale:
        env = rescale_wrapper(env, action_scale, action_power)
    if previous_action:
        env = PreviousAction(env)
    if action_penalty:
        env = ActionPenalty(env, action_penalty)
    return env


def scaled_box(space: spaces.Space[Any], scale: float = 1.0) -> spaces.Box:
    """``space`` (a Box) with its bounds multiplied by ``scale`` (in (0, 1])."""
    if not isinstance(space, spaces.Box):
        raise ValueError(f"action rescaling needs a Box action space, got {space!r}")
    if not (np.isfinite(scale) and 0.0 < scale <= 1.0):
        raise ValueError(f"action_scale={scale!r} must be in (0, 1]")
    if scale == 1.0:
        return space
    low = (np.asarray(space.low, dtype=np.float64) * scale).astype(space.dtype)
    high = (np.asarray(space.high, dtype=np.float64) * scale).astype(space.dtype)
    return spaces.Box(low, high, dtype=space.dtype)


def rescale_wrapper(env: gym.Env, scale: float = 1.0, power: float = 1.0) -> gym.Env:
    """Gymnasium's ``RescaleAction`` from [-1, 1] onto ``scale`` times the Box action bounds.

    ``scale`` < 1 narrows the policy's range to the speeds the task needs (the PA10's
    bounds, up to 2 pi rad/s, are far above them): first the action space is narrowed (an
    identity ``TransformAction``), then ``RescaleAction`` maps [-1, 1] onto it. ``power`` > 1
    first bends the policy's u in [-1, 1] to ``sign(u) |u|^power`` (:func:`bend`): the same
    top speed, finer steps near zero.
    """
    narrow = scaled_box(env.action_space, scale)
    if narrow is not env.action_space:
        env = gym.wrappers.TransformAction(env, lambda a: a, narrow)
    ones = np.ones(narrow.shape, dtype=narrow.dtype)
    env = gym.wrappers.RescaleAction(env, -ones, ones)
    check_power(power)
    if power != 1.0:
        unit = env.action_space
        env = gym.wrappers.TransformAction(env, lambda u: bend(u, power, unit.dtype), unit)
    return env


def check_power(power: float) -> None:
    if not (np.isfinite(power) and power >= 1.0):
        raise ValueError(f"action_power={power!r} must be a finite number >= 1")


def bend(u: ArrayLike, power: float, dtype: Any = np.float64) -> NDArray[Any]:
    """``sign(u) |u|^power`` of the policy's actions in [-1, 1] (``rescale_wrapper``)."""
    a = np.clip(np.asarray(u, dtype=np.float64), -1.0, 1.0)
    return np.asarray(np.sign(a) * np.abs(a) ** power, dtype=dtype)


def unit_box(space: spaces.Box) -> spaces.Box:
    """The [-1, 1] Box that ``rescale_wrapper`` turns ``space`` into."""
    ones = np.ones(space.shape, dtype=space.dtype)
    return spaces.Box(-ones, ones, dtype=space.dtype)


def vecnormalize_path_for(model_path: str | Path) -> Path:
    """Where the script saves the VecNormalize statistics of ``model_path``:
    ``NAME.zip`` -> ``NAME_vecnormalize.pkl``; ``NAME_<N>_steps.zip`` (a checkpoint) ->
    ``NAME_vecnormalize_<N>_steps.pkl`` (SB3's ``CheckpointCallback`` naming)."""
    path = Path(model_path)
    stem = path.name[:-4] if path.name.endswith(".zip") else path.name
    match = _CHECKPOINT.match(stem)
    if match:
        return path.with_name(f"{match['prefix']}_vecnormalize_{match['steps']}_steps.pkl")
    return path.with_name(f"{stem}_vecnormalize.pkl")


def hyperparams_path_for(model_path: str | Path) -> Path:
    """``NAME.zip`` -> ``NAME_hyperparams.json``."""
    path = Path(model_path)
    stem = path.name[:-4] if path.name.endswith(".zip") else path.name
    return path.with_name(f"{stem}_hyperparams.json")


def space_to_dict(space: spaces.Space[Any]) -> dict[str, Any]:
    """A JSON-able description of a Box or a Dict of Boxes (shape, bounds, dtype)."""
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {k: space_to_dict(s) for k, s in space.spaces.items()}}
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "shape": list(space.shape),
            "low": np.asarray(space.low, dtype=float).tolist(),
            "high": np.asarray(space.high, dtype=float).tolist(),
            "dtype": str(space.dtype),
        }
    raise ValueError(f"only Box and Dict-of-Box spaces are described, got {space!r}")


def space_from_dict(d: Mapping[str, Any]) -> spaces.Space[Any]:
    """The inverse of :func:`space_to_dict`."""
    if d["type"] == "Dict":
        return spaces.Dict({k: space_from_dict(v) for k, v in d["spaces"].items()})
    shape, dtype = tuple(d["shape"]), np.dtype(d["dtype"])
    low = np.asarray(d["low"], dtype=dtype).reshape(shape)
    high = np.asarray(d["high"], dtype=dtype).reshape(shape)
    return spaces.Box(low, high, shape=shape, dtype=dtype)


def space_mismatch(expected: spaces.Space[Any], got: spaces.Space[Any]) -> str | None:
    """Why ``got`` is not ``expected`` (keys, shapes, bounds), or None if they match."""
    if isinstance(expected, spaces.Dict) or isinstance(got, spaces.Dict):
        if not (isinstance(expected, spaces.Dict) and isinstance(got, spaces.Dict)):
            return f"{type(got).__name__} instead of {type(expected).__name__}"
        if set(expected.spaces) != set(got.spaces):
            return f"keys {sorted(got.spaces)} instead of {sorted(expected.spaces)}"
        for key, sub in expected.spaces.items():
            why = space_mismatch(sub, got.spaces[key])
            if why:
                return f"[{key!r}] {why}"
        return None
    if not (isinstance(expected, spaces.Box) and isinstance(got, spaces.Box)):
        return f"{got!r} instead of {expected!r}"
    if expected.shape != got.shape:
        return f"shape {got.shape} instead of {expected.shape}"
    for name in ("low", "high"):
        a = np.asarray(getattr(expected, name), dtype=float)
        b = np.asarray(getattr(got, name), dtype=float)
        if not np.allclose(a, b, rtol=1e-6, atol=0.0):
            return f"{name} {b.tolist()} instead of {a.tolist()}"
    return None


# -- the goal-error features extractor ------------------------------------------------------
GOAL_ERROR_EXTRACTOR = f"{__name__}:GoalErrorExtractor"  # for policy_kwargs in JSON
_LAZY: dict[str, Any] = {}


def _goal_error_extractor_class() -> Any:
    """``GoalErrorExtractor``, made on first use (torch is imported only then)."""
    import torch as th
    from stable_baselines3.common.torch_layers import BaseFeaturesExtractor

    class GoalErrorExtractor(BaseFeaturesExtractor):
        """Policy input of a goal Dict: ``observation`` (as given, e.g. normalised),
        ``achieved_goal`` as a fraction of the feature box around its centre, and the goal
        error ``desired_goal - achieved_goal`` in units of ``error_scale_px`` (clipped to
        +-``error_clip``). Goals must reach it in pixels (``VecNormalize`` with
        ``norm_obs_keys=["observation"]``).

        Why: with both goals normalised apart (std ~100 px over the image) a 1 px error is
        0.01 of an input unit, and the first layer must cancel two large inputs to within
        that to see it: SAC + HER on MicroPosition then hovered 4-7 px off the goal. Taking
        the difference inside the network keeps HER exact (it relabels ``desired_goal`` in
        pixels; the error follows) and makes 1 px 0.1 of an input unit.
        """

        def __init__(
            self,
            observation_space: spaces.Dict,
            error_scale_px: float = 10.0,
            error_clip: float = 10.0,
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

    GoalErrorExtractor.__module__ = __name__  # pickled by reference: agents.sb3.<name>
    GoalErrorExtractor.__qualname__ = "GoalErrorExtractor"
    return GoalErrorExtractor


def __getattr__(name: str) -> Any:
    if name == "GoalErrorExtractor":
        if name not in _LAZY:
            _LAZY[name] = _goal_error_extractor_class()
        return _LAZY[name]
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def resolve_class(path: str) -> Any:
    """``"module:Name"`` -> the object (for classes named in JSON hyperparameters)."""
    module, sep, name = path.partition(":")
    if not sep:
        raise ValueError(f"{path!r}: expected 'module:Name'")
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"cannot import {path!r}: {exc}") from None


# -- reading a saved model -----------------------------------------------------------------
def _zip_data(path: Path) -> dict[str, Any]:
    """The JSON ``data`` entry of an SB3 zip (class names, metadata), without loading torch."""
    try:
        with zipfile.ZipFile(path) as archive:
            return dict(json.loads(archive.read("data")))
    except (zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise ValueError(f"{path} is not a Stable-Baselines3 model zip ({exc})") from None


def algo_of(path: str | Path) -> str:
    """The SB3 algorithm (``"sac"``, ``"td3"``, ``"ppo"``, ...) a model zip was saved by."""
    data = _zip_data(Path(path))
    meta = data.get(META_ATTR)
    if isinstance(meta, Mapping) and isinstance(meta.get("algo"), str):
        return str(meta["algo"])
    module = str(data.get("policy_class", {}).get("__module__", ""))
    match = re.match(r"(?:stable_baselines3|sb3_contrib)\.(\w+)\.policies", module)
    if not match:
        raise ValueError(f"cannot tell which algorithm saved {path}; pass algo=")
    return match.group(1)


def algo_class(algo: str) -> type[BaseAlgorithm]:
    """The SB3 class of an algorithm name (``"sac"`` -> ``stable_baselines3.SAC``)."""
    import stable_baselines3

    cls = getattr(stable_baselines3, algo.upper(), None)
    if cls is None:
        raise ValueError(f"unknown algorithm {algo!r}; Stable-Baselines3 has {ALGORITHMS}")
    return cls


ALGORITHMS = ("a2c", "ddpg", "ppo", "sac", "td3")


def load_vecnormalize(path: str | Path) -> VecNormalize:
    """Saved VecNormalize statistics, frozen (``training=False``), without an env."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"VecNormalize statistics {path} do not exist")
    with path.open("rb") as f:
        stats = pickle.load(f)  # what VecNormalize.save wrote (VecNormalize.load does this)
    from stable_baselines3.common.vec_env import VecNormalize

    if not isinstance(stats, VecNormalize):
        raise ValueError(f"{path} holds a {type(stats).__name__}, not VecNormalize statistics")
    stats.training = False
    stats.norm_reward = False
    return stats


def shipped_baseline_path(env_id: str) -> Path | None:
    """The model shipped for ``env_id`` (``agents/baselines/``), or None if there is none."""
    name = SHIPPED_BASELINES.get(env_id)
    if name is None:
        return None
    path = BASELINE_DIR / name
    return path if path.is_file() else None


def shipped_env_ids() -> list[str]:
    """The env ids a model is shipped for."""
    return [env_id for env_id in SHIPPED_BASELINES if shipped_baseline_path(env_id)]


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
            path = Path(model_or_path)
            if path.suffix != ".zip" and not path.is_file():
                path = path.with_name(path.name + ".zip")
            if not path.is_file():
                raise FileNotFoundError(f"SB3 model {path} does not exist")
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
        self.previous_action = bool(self.meta.get("previous_action", False))
        if self.previous_action and not self.rescaled:
            raise ValueError("a previous-action model must have been trained on [-1, 1] actions")
        if self.rescaled:  # the backward map of the RescaleAction that training used
            narrow = scaled_box(action_space, self.action_scale)
            ones = np.ones(narrow.shape, dtype=narrow.dtype)
            _, _, self._to_env = rescale_box(narrow, -ones, ones)
        super().__init__(action_space)
        self.vecnormalize = self._stats(vecnormalize)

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
    def policy_actions(
        self,
        batch: Mapping[str, FloatArray],
        deterministic: bool | None = None,
        previous: FloatArray | None = None,
    ) -> FloatArray:
        """Physical actions (n, n_actions) for a batch of raw observations (before clipping);
        ``previous``: the episodes' last [-1, 1] actions for a previous-action model (zeros
        when None)."""
        return self._policy(batch, deterministic, previous)[1]

    def _policy(
        self,
        batch: Mapping[str, FloatArray],
        deterministic: bool | None,
        previous: FloatArray | None,
    ) -> tuple[FloatArray, FloatArray]:
        """(the model's actions, the physical actions) for a batch of raw observations."""
        obs: dict[str, NDArray[Any]] = {k: np.asarray(batch[k]) for k in OBS_KEYS}
        n = len(obs["observation"])
        if self.previous_action:
            last = np.zeros((n, self.action_space.shape[0])) if previous is None else previous
            obs = with_previous_action(obs, np.asarray(last, dtype=np.float64))
        if self.vecnormalize is not None:
            normalised = self.vecnormalize.normalize_obs(obs)
            assert isinstance(normalised, dict)
            obs = normalised
        det = self.deterministic if deterministic is None else deterministic
        action, _ = self.model.predict(obs, deterministic=det)
        unit = np.asarray(action, dtype=np.float64).reshape(n, -1)
        a = np.asarray(unit, dtype=self.action_space.dtype)
        if self.rescaled:
            a = self._to_env(bend(a, self.action_power, a.dtype))  # power 1: identity
        return unit, np.asarray(a, dtype=np.float64)

    def _new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        """The episode's last model action (previous-action models); otherwise none."""
        return np.zeros(self.action_space.shape[0]) if self.previous_action else None

    def _act(
        self, state: Any, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        previous = None if state is None else state[None]
        unit, physical = self._policy({k: v[None] for k, v in obs.items()}, None, previous)
        if state is not None:
            state[:] = unit[0]
        return physical[0]

    def predict(
        self,
        observation: Mapping[str, ArrayLike],
        state: tuple[Any, ...] | None = None,
        episode_start: ArrayLike | None = None,
        deterministic: bool = True,
    ) -> tuple[NDArray[Any], tuple[Any, ...] | None]:
        """SB3's ``predict`` on one raw Dict observation or a batch (one network call).

        For a previous-action model ``state`` is ``(last actions,)`` as returned last time,
        zeroed where ``episode_start`` is true."""
        if not isinstance(observation, Mapping):
            raise ValueError(f"observation must be a dict with keys {OBS_KEYS}")
        single = np.ndim(observation.get("observation", 0.0)) != 2
        if single:
            rows = [self.check_observation(observation)]
        else:
            rows = [
                self.check_observation({k: np.asarray(observation[k])[i] for k in OBS_KEYS})
                for i in range(np.shape(observation["observation"])[0])
            ]
        batch = {k: np.stack([r[k] for r in rows]) for k in OBS_KEYS}
        previous = None
        if self.previous_action:
            n = len(rows)
            previous = np.zeros((n, self.action_space.shape[0]))
            if state is not None:
                previous[:] = np.asarray(state[0], dtype=np.float64).reshape(n, -1)
            if episode_start is not None:
                previous[np.asarray(episode_start, dtype=bool).reshape(-1)[:n]] = 0.0
        unit, physical = self._policy(batch, deterministic, previous)
        new_state = (unit,) if self.previous_action else state
        actions = np.stack([self._finish(a) for a in physical])
        return (actions[0] if single else actions), new_state


def make_sb3(env: gym.Env, path: str | Path | None = None, **params: Any) -> SB3Agent:
    """``agents.make("sb3", env, path=...)``: an :class:`SB3Agent` for ``env``.

    Without ``path`` the model shipped for ``env.spec.id`` is loaded (ValueError naming the
    ids that have one if there is none). ``params``: :data:`SB3_PARAMS`.
    """
    unknown = sorted(set(params) - set(SB3_PARAMS))
    if unknown:
        raise ValueError(
            f"agent 'sb3' got unknown parameter(s) {unknown}; valid: {['path', *SB3_PARAMS]}"
        )
    if path is None:
        spec = getattr(env, "spec", None)
        env_id = getattr(spec, "id", None)
        path = shipped_baseline_path(env_id) if env_id else None
        if path is None:
            raise ValueError(
                f"no trained SB3 model is shipped for env {env_id!r}; shipped for: "
                f"{shipped_env_ids()}; pass path= to a model trained with "
                f"scripts/train_baseline.py"
            )
    return SB3Agent(path, env, **params)
