"""Shared fixtures: headless rendering and the registered ids."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import uvs_gym  # noqa: F401  (registers the ids)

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
