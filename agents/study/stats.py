"""Intervals and tests over seeds, from ``scipy.stats``.

Each study row keeps its per-seed values (one episode per seed). A table cell shows the
mean (or median) over seeds with a 95 % interval, a success rate its Wilson interval, and a
finding calls one agent better than another only when a paired test on the same seeds
(the episodes differ only in the agent) rejects "no difference" after Holm's correction over
all the findings of one report. Everything is exact or deterministic, so a report is
reproducible from its ``summary.json``.

Why these intervals (simulated coverage in ``tests/test_study_stats.py`` and
``docs/statistics.md``): the percentile and BCa bootstraps cover a mean over 5 seeds in
only about 80-84 % of cases (about 90 % over 10), the Student t interval in 94-95 % for the
near-normal, mildly skewed per-seed errors of the study. A median gets the distribution-free
interval between two order statistics (``scipy.stats.quantile_test``), exact whatever the
distribution.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

LEVEL = 0.95
ALPHA = 1 - LEVEL  # a finding's significance level, after Holm's correction
FLOOR = 0.93  # the least exact coverage of a median interval that falls short of LEVEL
PERMUTATIONS = 9999  # an exact sign-flip test up to 13 pairs (2^13 = 8192), else sampled
SEED = 0  # the sampled permutations' seed (more than 13 pairs)

Values = Sequence[float | None] | NDArray[np.floating[Any]]  # per-seed values; None: missing


def _finite(values: Values) -> NDArray[np.float64]:
    return np.array([v for v in values if v is not None and np.isfinite(v)], dtype=float)


def _check_level(level: float) -> None:
    if not 0.0 < level < 1.0:
        raise ValueError(f"level must be in (0, 1), got {level}")


def mean_interval(
    values: Values, level: float = LEVEL, median: bool = False
) -> tuple[float, float] | None:
    """The ``level`` interval of the mean (Student t) or the median (between two order
    statistics, distribution-free: ``scipy.stats.quantile_test``) of the finite ``values``.

    From fewer than 6 values no order-statistic interval of the median reaches 95 %; then
    it is [min, max] while that covers at least ``FLOOR`` (5 values: 1 - 2/32 = 93.75 %),
    else None. None with fewer than 2 finite values. Identical values give a zero-width
    interval.
    """
    _check_level(level)
    v = _finite(values)
    if len(v) < 2:
        return None
    if np.ptp(v) == 0.0:  # degenerate: no spread to estimate (t and quantile_test agree)
        return float(v[0]), float(v[0])
    if median:
        ci = stats.quantile_test(v, q=float(np.median(v)), p=0.5).confidence_interval(level)
        if np.isfinite(ci.low) and np.isfinite(ci.high):
            return float(ci.low), float(ci.high)
        # no pair of order statistics reaches ``level``: the widest, [min, max], covers the
        # median unless all values fall on one side of it, 1 - 2^(1 - n)
        return (float(v.min()), float(v.max())) if 1 - 2.0 ** (1 - len(v)) >= FLOOR else None
    lo, hi = stats.t.interval(level, len(v) - 1, loc=float(np.mean(v)), scale=stats.sem(v))
    return float(lo), float(hi)


def success_interval(successes: Sequence[bool], level: float = LEVEL) -> tuple[float, float] | None:
    """The Wilson ``level`` interval of a success rate (None without episodes)."""
    _check_level(level)
    if len(successes) == 0:
        return None
    k = int(sum(bool(s) for s in successes))
    ci = stats.binomtest(k, len(successes)).proportion_ci(level, method="wilson")
    return float(ci.low), float(ci.high)


def _pairs(a: Values, b: Values) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The values of ``a`` and ``b`` on the seeds where both are finite."""
    if len(a) != len(b):
        raise ValueError(f"paired values need the same seeds, got {len(a)} and {len(b)}")
    keep = [
        (x, y)
        for x, y in zip(a, b, strict=True)
        if x is not None and y is not None and np.isfinite(x) and np.isfinite(y)
    ]
    arr = np.array(keep, dtype=float).reshape(-1, 2)
    return arr[:, 0], arr[:, 1]


def paired_difference(
    a: Values, b: Values, level: float = LEVEL
) -> tuple[float, tuple[float, float] | None]:
    """(mean of a - b, its t interval) over the seeds where both are finite."""
    x, y = _pairs(a, b)
    if len(x) == 0:
        return float("nan"), None
    return float(np.mean(x - y)), mean_interval(list(x - y), level)


@dataclass(frozen=True)
class PairedTest:
    """A paired comparison over seeds: ``difference`` = mean of a - b over ``n`` pairs, and
    the two-sided ``p`` of "no difference"."""

    n: int
    difference: float
    p: float


def paired_test(a: Values, b: Values) -> PairedTest:
    """The exact sign-flip permutation test of the mean paired difference a - b.

    Under "the agent makes no difference" each seed's difference is as likely to have
    either sign; the p-value counts the sign assignments whose mean is as extreme as the
    observed one (all 2^n of them up to 13 pairs). No normality is assumed. With 5 pairs
    the smallest two-sided p is 2/32 = 0.0625; identical values, or a single pair, give
    p = 1. No pair: p = 1 (and a NaN difference).
    """
    x, y = _pairs(a, b)
    d = x - y
    if len(d) == 0:
        return PairedTest(0, float("nan"), 1.0)
    if len(d) == 1 or not d.any():  # every sign assignment is as extreme
        return PairedTest(len(d), float(np.mean(d)), 1.0)
    res = stats.permutation_test(
        (d,),
        np.mean,
        permutation_type="samples",
        n_resamples=PERMUTATIONS,
        alternative="two-sided",
        rng=np.random.default_rng(SEED),
    )
    return PairedTest(len(d), float(np.mean(d)), float(min(1.0, res.pvalue)))


def mcnemar(a: Sequence[bool], b: Sequence[bool]) -> float:
    """The exact McNemar p-value of two paired success records: a binomial test, at 1/2, of
    how the seeds where exactly one of them succeeded split between them (1 with none)."""
    if len(a) != len(b):
        raise ValueError(f"paired successes need the same seeds, got {len(a)} and {len(b)}")
    only_a = sum(bool(x) and not bool(y) for x, y in zip(a, b, strict=True))
    only_b = sum(bool(y) and not bool(x) for x, y in zip(a, b, strict=True))
    if only_a + only_b == 0:
        return 1.0
    return float(stats.binomtest(only_a, only_a + only_b, 0.5).pvalue)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (family-wise error control over all of them):
    the i-th smallest p times (m - i + 1), made non-decreasing, capped at 1. A finding is
    significant at ``ALPHA`` when its adjusted p is at most ``ALPHA``."""
    p = np.asarray(pvalues, dtype=float)
    if p.ndim != 1 or ((p < 0) | (p > 1) | ~np.isfinite(p)).any():
        raise ValueError(f"p-values must be a sequence of numbers in [0, 1], got {pvalues}")
    order = np.argsort(p, kind="stable")
    steps = np.minimum(1.0, (len(p) - np.arange(len(p))) * p[order])
    adjusted = np.empty_like(p)
    adjusted[order] = np.maximum.accumulate(steps)
    return [float(x) for x in adjusted]


def excludes_zero(interval: tuple[float, float] | None) -> bool:
    """True when the interval lies entirely on one side of 0 (a zero-width interval at 0
    does not)."""
    return interval is not None and (interval[0] > 0 or interval[1] < 0)
