"""uvs_gym: Gymnasium environments in MuJoCo for model-free (uncalibrated) visual servoing.

``import uvs_gym`` registers the environment IDs of :data:`ENV_IDS`. Gymnasium 1.x has no plugin
entry points, so with linters that drop unused imports write ``gym.register_envs(uvs_gym)``.
"""

from __future__ import annotations

import inspect
import os
import sys
from types import MappingProxyType
from typing import Any

# Headless by default: with no display and no MUJOCO_GL chosen, use Mesa's software EGL.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY") and sys.platform == "linux":
    os.environ["MUJOCO_GL"] = "egl"

import gymnasium as gym

from uvs_gym.calibration import Calibration
from uvs_gym.profile import ServoingProfile, servoing_profile

__version__ = "0.1.0"

# id -> (entry point, registered step limit; None where the task ends its own episode).
# Each limit lets the default agents (agents.STUDY_AGENTS, default kwargs, gym.make) reach
# success with a margin (docs/api.md has the times measured): 600 (20 s) on PA10ShapeAlign,
# where IBVS at the thesis's 0.3/s needs up to 13 s; 1800 (60 s) in six DOF, where Broyden
# needed up to 45 s; 400 (12 s) on the stage, where sb3 needed up to 304 steps (the classical
# agents at most 45).
_ENTRY_POINTS: dict[str, tuple[str, int | None]] = {
    "uvs_gym/PA10ShapeAlign-v0": ("uvs_gym.envs.shape_align:PA10ShapeAlignEnv", 600),
    "uvs_gym/PA10ShapeAlign6D-v0": ("uvs_gym.envs.shape_align_6d:PA10ShapeAlign6DEnv", 1800),
    "uvs_gym/PA10Trajectory-v0": ("uvs_gym.envs.pa10_trajectory:PA10TrajectoryEnv", None),
    "uvs_gym/MicroPosition-v0": ("uvs_gym.envs.micro_position:MicroPositionEnv", 400),
    "uvs_gym/MicroTrajectory-v0": ("uvs_gym.envs.micro_trajectory:MicroTrajectoryEnv", None),
}

ENV_IDS: tuple[str, ...] = tuple(_ENTRY_POINTS)  # every registered ID

for _env_id, (_entry, _steps) in _ENTRY_POINTS.items():
    if _env_id not in gym.registry:
        gym.register(id=_env_id, entry_point=_entry, max_episode_steps=_steps)


def env_defaults(env_id: str) -> MappingProxyType[str, Any]:
    """Every keyword argument ``gym.make(env_id, ...)`` takes, with the value it has when not
    given: the env class's own and the common ones (read-only). ValueError for an ID that is
    not one of :data:`ENV_IDS`."""
    if env_id not in _ENTRY_POINTS:
        raise ValueError(f"env_defaults: {env_id!r} is not one of {list(ENV_IDS)}")
    from uvs_gym.envs.base import ServoEnv

    cls = gym.envs.registration.load_env_creator(_ENTRY_POINTS[env_id][0])
    out = {
        name: p.default
        for klass in (ServoEnv, cls)
        for name, p in inspect.signature(klass).parameters.items()
        if p.default is not inspect.Parameter.empty
    }
    own = getattr(cls, "common_defaults", {})  # a common argument the class sets otherwise
    return MappingProxyType({**out, **own, **gym.spec(env_id).kwargs})


__all__ = [
    "ENV_IDS",
    "Calibration",
    "ServoingProfile",
    "__version__",
    "env_defaults",
    "servoing_profile",
]
