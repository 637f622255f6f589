"""Argument checks shared by the envs and their tasks.

A value of the wrong type (a string, an array, None where a number or a choice is expected)
raises ``TypeError``; a value of the right type that is out of range, or not one of the
choices, raises ``ValueError``. Both name the argument. numpy scalars count as the Python
numbers and bools they hold.
"""

from __future__ import annotations

import math
import numbers
from typing import TypeVar

import numpy as np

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
