"""Argument checks shared by the envs and their tasks.

A value of the wrong type (a string, an array, None where a number or a choice is expected)
raises ``TypeError``; a value of the right type that is out of range, or not one of the
choices, raises ``ValueError``. Both name the argument. numpy scalars count as the Python
numbers and bools they hold.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import NDArray

from uvs_gym.sim.camera import PinholeCamera
from uvs_gym.sim.scene import pa10_camera

T = TypeVar("T")


def check_number(
    name: str, value: object, low: float, integer: bool = False, strict: bool = False
) -> None:
    """Raise TypeError unless ``value`` is a real number (an integer if ``integer``; Python or
    numpy, not a bool), ValueError unless it is finite and >= ``low`` (> if ``strict``)."""
    kind = numbers.Integral if integer else numbers.Real
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, kind):
        what = "an integer" if integer else "a number"
        raise TypeError(f"{name}={value!r} must be {what}, not {type(value).__name__}")
    if not math.isfinite(value):
        raise ValueError(f"{name}={value!r} must be a finite number")
    if value < low or (strict and value == low):
        raise ValueError(f"{name}={value!r} must be {'>' if strict else '>='} {low}")


IMAGE_SIDE_PX = (64, 4096)  # the smallest and largest image side ``image_size`` accepts


def check_image_size(value: object, name: str = "image_size") -> tuple[int, int]:
    """``value`` as a (width, height) pair of whole pixels within ``IMAGE_SIDE_PX``; TypeError
    for anything but a pair of integers, ValueError for a side out of range."""
    pair: tuple[object, ...] = (
        tuple(value) if isinstance(value, (tuple, list, np.ndarray)) and np.ndim(value) == 1 else ()
    )
    if len(pair) != 2 or any(
        isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in pair
    ):
        raise TypeError(f"{name}={value!r} must be a (width, height) pair of integers")
    width, height = int(pair[0]), int(pair[1])  # type: ignore[call-overload]
    low, high = IMAGE_SIDE_PX
    if not (low <= width <= high and low <= height <= high):
        raise ValueError(f"{name}={value!r}: each side must be {low}-{high} px")
    return width, height


def check_pinhole_camera(image_size: object, K: object) -> PinholeCamera:
    """The PA10 camera (``pa10_camera``) from an env's ``image_size`` and ``K`` arguments,
    checked (TypeError or ValueError naming the argument)."""
    size = check_image_size(image_size)
    if K is None:
        return pa10_camera(size)
    if isinstance(K, (str, bytes)):
        raise TypeError(f"K={K!r} must be a 3x3 array of numbers")
    try:
        matrix = np.asarray(K, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"K={K!r} must be a 3x3 array of numbers") from None
    try:
        return pa10_camera(size, matrix)
    except ValueError as exc:
        raise ValueError(f"K is not a valid camera matrix: {exc}") from None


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


def check_choice(name: str, value: object, valid: tuple[T, ...]) -> T:
    """The element of ``valid`` equal to ``value`` (a numpy bool or string counts as the Python
    one). TypeError unless ``value`` has the type of one of the choices, ValueError unless it is
    one of them; the type is checked first, so an array is never compared with the choices."""
    if isinstance(value, np.bool_):
        value = bool(value)
    if not isinstance(value, tuple({type(v) for v in valid})):
        raise TypeError(f"{name}={value!r} must be one of {valid}, not {type(value).__name__}")
    if value not in valid:
        raise ValueError(f"{name}={value!r} is not valid; choose one of {valid}")
    return valid[valid.index(value)]
