"""Argument checks shared by the envs and their tasks."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import NDArray


def check_number(
    name: str, value: object, low: float, integer: bool = False, strict: bool = False
) -> None:
    """Raise ValueError unless ``value`` is a finite number (integer) >= ``low`` (> if strict)."""
    kind = int if integer else (int, float, np.floating, np.integer)
    if isinstance(value, bool) or not isinstance(value, kind) or not np.isfinite(value):
        raise ValueError(f"{name}={value!r} must be a finite {'integer' if integer else 'number'}")
    if value < low or (strict and value == low):
        raise ValueError(f"{name}={value!r} must be {'>' if strict else '>='} {low}")


def check_options(options: Mapping[str, Any], valid: tuple[str, ...]) -> None:
    """Raise ValueError naming the reset options that are not in ``valid``."""
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown reset options {unknown}; valid: {list(valid)}")


def check_vector(name: str, value: object, size: int) -> NDArray[np.float64]:
    """``value`` as a finite float array of shape (``size``,), or ValueError naming ``name``."""
    try:
        v = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} must be {size} numbers") from None
    if v.shape != (size,) or not np.isfinite(v).all():
        raise ValueError(f"{name}={value!r} must be {size} finite numbers")
    return v


def check_joints(
    name: str, value: object, limits: NDArray[np.float64], joints: tuple[str, ...]
) -> NDArray[np.float64]:
    """Angles (rad) of the actuated ``joints`` within +-``limits``, or ValueError naming
    ``name``."""
    q = check_vector(name, value, len(limits))
    outside = np.flatnonzero(np.abs(q) > limits)
    if outside.size:
        bounds = ", ".join(f"{joints[i]} +-{np.rad2deg(limits[i]):.0f} deg" for i in outside)
        raise ValueError(f"{name}={q.tolist()} is unreachable: beyond the joint limits ({bounds})")
    return q
