"""Shared fixtures: headless rendering, the registered ids and the Hypothesis profiles."""

from __future__ import annotations

import importlib.util
import os
import sys
import warnings
from pathlib import Path
from types import ModuleType

os.environ.setdefault("MUJOCO_GL", "egl")

from hypothesis import settings

import uvs_gym  # noqa: F401  (registers the ids)

# "ci" (the default): a fixed example budget, derandomised so a run is repeatable, no deadline
# (a rendering step's first call can take 0.5 s on a loaded 2-core machine) and no example
# database (a clean clone replays nothing). `--hypothesis-profile=thorough` searches far longer.
settings.register_profile("ci", max_examples=60, deadline=None, database=None, derandomize=True)
settings.register_profile("thorough", max_examples=2000, deadline=None)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

INFO_KEYS = {
    "is_success",
    "error_px",
    "true_error_px",
    "error_m",
    "features_valid",
    "features_lost",
    "time_s",
    "action_clipped",
}

ROOT = Path(__file__).resolve().parents[1]


def load_script(name: str) -> ModuleType:
    """A module of scripts/ (they are command-line files, not a package)."""
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def checker_warnings(env_id: str, **kwargs: object) -> list[str]:
    """Warnings of Gymnasium's and SB3's env checkers on the unwrapped env, except the
    documented one: both suggest a [-1, 1] action space, ours is in physical units by contract
    (wrap with gymnasium's RescaleAction to learn)."""
    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id, **kwargs)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=True)
        try:
            from stable_baselines3.common.env_checker import check_env as sb3_check_env
        except ImportError:
            pass
        else:
            sb3_check_env(env.unwrapped, warn=True)
    env.close()
    return [str(w.message) for w in caught if "symmetric and normalized" not in str(w.message)]
