"""Intervals over seeds: percentile bootstrap of a mean, and of a paired difference of means.

Each study row keeps its per-seed values; a table cell shows the mean over seeds with its
95 % bootstrap interval, and a finding calls one agent better than another only when the
interval of the paired difference (same seeds, same episodes but for the agent) excludes 0.
The resampling uses a fixed seed, so a report is reproducible from its ``summary.json``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

RESAMPLES = 4000
LEVEL = 0.95
SEED = 0


def _finite(values: Sequence[float | None]) -> np.ndarray:
    return np.array([v for v in values if v is not None and np.isfinite(v)], dtype=float)


def mean_interval(
    values: Sequence[float | None],
    level: float = LEVEL,
    resamples: int = RESAMPLES,
    median: bool = False,
) -> tuple[float, float] | None:
    """The percentile bootstrap interval of the mean (or the median) of the finite
    ``values`` (None with fewer than 2; a repeated value gives a zero-width interval)."""
    v = _finite(values)
    if len(v) < 2:
        return None
    rng = np.random.default_rng(SEED)
    samples = v[rng.integers(0, len(v), (resamples, len(v)))]
    means = np.median(samples, axis=1) if median else samples.mean(axis=1)
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(means, [tail, 100 - tail])
    return float(lo), float(hi)


def paired_difference(
    a: Sequence[float | None], b: Sequence[float | None], level: float = LEVEL
) -> tuple[float, tuple[float, float] | None]:
    """(mean of a - b, its bootstrap interval) over the seeds where both are finite."""
    if len(a) != len(b):
        raise ValueError(f"paired values need the same seeds, got {len(a)} and {len(b)}")
    pairs = [
        (x, y)
        for x, y in zip(a, b, strict=True)
        if x is not None and y is not None and np.isfinite(x) and np.isfinite(y)
    ]
    if not pairs:
        return float("nan"), None
    d = [x - y for x, y in pairs]
    return float(np.mean(d)), mean_interval(d, level)


def excludes_zero(interval: tuple[float, float] | None) -> bool:
    """True when the interval lies entirely on one side of 0."""
    return interval is not None and (interval[0] > 0 or interval[1] < 0)
