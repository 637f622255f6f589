"""Strict JSON for every file the project writes: non-finite numbers become ``null``.

Python's ``json`` writes ``Infinity`` and ``NaN`` by default, which ``JSON.parse`` and ``jq``
reject; a lost feature gives an infinite error, so the study and the training logs have them.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np


def strict(value: Any) -> Any:
    """``value`` made strict-JSON-able: non-finite floats -> None, numpy scalars and arrays ->
    Python numbers and lists, paths and other objects -> ``str``."""
    if isinstance(value, Mapping):
        return {str(k): strict(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [strict(v) for v in value]
    if isinstance(value, np.ndarray):
        return strict(value.tolist())
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    return str(value)


def write_json(path: Path, data: Any) -> None:
    """``data`` as strict JSON (``allow_nan=False`` after :func:`strict`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(dumps(data) + "\n")


def dumps(data: Any, indent: int | None = 2) -> str:
    """``data`` as a strict JSON string."""
    return json.dumps(strict(data), indent=indent, allow_nan=False)
