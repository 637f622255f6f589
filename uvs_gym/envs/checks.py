"""Argument checks shared by the envs and their tasks."""

from __future__ import annotations

import numpy as np


def check_number(
    name: str, value: object, low: float, integer: bool = False, strict: bool = False
) -> None:
    """Raise ValueError unless ``value`` is a finite number (integer) >= ``low`` (> if strict)."""
    kind = int if integer else (int, float, np.floating, np.integer)
    if isinstance(value, bool) or not isinstance(value, kind) or not np.isfinite(value):
        raise ValueError(f"{name}={value!r} must be a finite {'integer' if integer else 'number'}")
    if value < low or (strict and value == low):
        raise ValueError(f"{name}={value!r} must be {'>' if strict else '>='} {low}")
