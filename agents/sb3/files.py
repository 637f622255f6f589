"""The file layout of a trained model and how it is read back, without loading torch.

A model ``NAME.zip`` (SB3's zip) comes with ``NAME_vecnormalize.pkl`` (the frozen observation
statistics) and ``NAME_hyperparams.json`` (how it was trained); a checkpoint
``NAME_<N>_steps.zip`` has ``NAME_vecnormalize_<N>_steps.pkl`` and
``NAME_replay_buffer_<N>_steps.pkl``. The zip also carries the training metadata
(:data:`META_ATTR`: env id and kwargs, spaces, the observation's history, the conditions
trained over), so a model loads without its JSON. Every JSON file is strict JSON
(:func:`agents.jsonio.write_json`: non-finite numbers become ``null``).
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

import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    from stable_baselines3.common.base_class import BaseAlgorithm
    from stable_baselines3.common.vec_env import VecNormalize

META_ATTR = "uvs_gym_meta"  # the attribute of a model that carries its training metadata
BASELINE_DIR = Path(__file__).resolve().parent.parent / "baselines"
# The algorithms a model may be trained with; HER needs an off-policy one.
ALGORITHMS = ("sac", "td3", "ppo")
HER_ALGORITHMS = ("sac", "td3")
INFERENCE_ONLY: dict[str, Any] = {  # load without a replay buffer (HER's would need an env)
    "replay_buffer_class": None,
    "replay_buffer_kwargs": {},
    "buffer_size": 1,
}
_CHECKPOINT = re.compile(r"^(?P<prefix>.*)_(?P<steps>\d+)_steps$")


def shipped_name(env_id: str, residual: bool = False) -> str:
    """The file name of the model shipped for ``env_id``: ``"<env name>_sac.zip"``, or of its
    residual policy (``sb3-residual``): ``"<env name>_sac_residual.zip"``."""
    return f"{env_id.split('/')[-1]}_sac{'_residual' if residual else ''}.zip"


def shipped_baseline_path(env_id: str, residual: bool = False) -> Path | None:
    """The model shipped for ``env_id`` (``agents/baselines/``), or None if there is none."""
    path = BASELINE_DIR / shipped_name(env_id, residual)
    return path if path.is_file() else None


def shipped_env_ids(residual: bool = False) -> list[str]:
    """The registered env ids a model (a residual one) is shipped for."""
    import uvs_gym

    return [env_id for env_id in uvs_gym.ENV_IDS if shipped_baseline_path(env_id, residual)]


def _stem(model_path: str | Path) -> tuple[Path, str]:
    path = Path(model_path)
    return path, path.name[:-4] if path.name.endswith(".zip") else path.name


def vecnormalize_path_for(model_path: str | Path) -> Path:
    """``NAME.zip`` -> ``NAME_vecnormalize.pkl``; ``NAME_<N>_steps.zip`` (a checkpoint) ->
    ``NAME_vecnormalize_<N>_steps.pkl`` (SB3's ``CheckpointCallback`` naming)."""
    path, stem = _stem(model_path)
    match = _CHECKPOINT.match(stem)
    if match:
        return path.with_name(f"{match['prefix']}_vecnormalize_{match['steps']}_steps.pkl")
    return path.with_name(f"{stem}_vecnormalize.pkl")


def replay_buffer_path_for(checkpoint: str | Path) -> Path:
    """``NAME_<N>_steps.zip`` -> ``NAME_replay_buffer_<N>_steps.pkl`` (SB3's naming)."""
    stats = vecnormalize_path_for(checkpoint)
    return stats.with_name(stats.name.replace("_vecnormalize_", "_replay_buffer_"))


def hyperparams_path_for(model_path: str | Path) -> Path:
    """``NAME.zip`` -> ``NAME_hyperparams.json``."""
    path, stem = _stem(model_path)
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
def model_file(path: str | Path) -> Path:
    """The model zip at ``path`` (``NAME`` or ``NAME.zip``); FileNotFoundError if none."""
    found = Path(path)
    if found.suffix != ".zip" and not found.is_file():
        found = found.with_name(found.name + ".zip")
    if not found.is_file():
        raise FileNotFoundError(f"SB3 model {found} does not exist")
    return found


def zip_data(path: Path) -> dict[str, Any]:
    """The JSON ``data`` entry of an SB3 zip (class names, metadata), without loading torch."""
    try:
        with zipfile.ZipFile(path) as archive:
            return dict(json.loads(archive.read("data")))
    except (zipfile.BadZipFile, KeyError, ValueError) as exc:
        raise ValueError(f"{path} is not a Stable-Baselines3 model zip ({exc})") from None


def model_meta(path: str | Path) -> dict[str, Any]:
    """The training metadata (:data:`META_ATTR`) saved in a model zip ({} if it has none)."""
    meta = zip_data(Path(path)).get(META_ATTR)
    return dict(meta) if isinstance(meta, Mapping) else {}


def algo_of(path: str | Path) -> str:
    """The SB3 algorithm (``"sac"``, ``"td3"``, ``"ppo"``, ...) a model zip was saved by."""
    data = zip_data(Path(path))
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

    cls = getattr(stable_baselines3, algo.upper(), None) if algo in ALGORITHMS else None
    if cls is None:
        raise ValueError(f"unknown algorithm {algo!r}; Stable-Baselines3 has {ALGORITHMS}")
    return cls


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
