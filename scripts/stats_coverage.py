"""Simulate the coverage of the study's 95 % intervals, and the false-positive rate of its
findings, over few seeds (the figures of docs/statistics.md).

For each distribution family and number of seeds, draws ``--reps`` samples and counts how
often each interval holds the true mean (or median): the percentile bootstrap and BCa
(``scipy.stats.bootstrap``), the Student t interval and, for the median, the order-statistic
interval of ``agents.study.stats.mean_interval``. Then, with no difference between two
agents, how often the old rule (a percentile-bootstrap interval of the paired difference
that excludes 0) and the exact sign-flip test (p <= 0.05) claim one.

    python scripts/stats_coverage.py --reps 4000
"""

from __future__ import annotations

import argparse
import warnings
from collections.abc import Callable

import numpy as np
from scipy import stats

from agents.study.stats import mean_interval, paired_test

Draw = Callable[[np.random.Generator, tuple[int, ...]], np.ndarray]
FAMILIES: dict[str, tuple[Draw, float, float]] = {  # draw, true mean, true median
    "normal(3, 1)": (lambda rng, size: rng.normal(3.0, 1.0, size), 3.0, 3.0),
    **{
        f"lognormal(0, {s:g})": (
            lambda rng, size, s=s: rng.lognormal(0.0, s, size),
            float(np.exp(s * s / 2)),
            1.0,
        )
        for s in (0.25, 0.5, 1.0)
    },
}


def _bootstrap(x: np.ndarray, method: str, statistic: Callable[..., np.ndarray]) -> np.ndarray:
    """(reps, 2) bootstrap intervals of the rows of ``x``, all at once."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # BCa warns on degenerate rows (none here)
        ci = stats.bootstrap(
            (x,),
            statistic,
            axis=-1,
            method=method,
            n_resamples=4000,
            rng=np.random.default_rng(0),
            vectorized=True,
        ).confidence_interval
    return np.stack([ci.low, ci.high], axis=1)


def _study(x: np.ndarray, median: bool) -> np.ndarray:
    out = [mean_interval(row, median=median) or (np.nan, np.nan) for row in x]
    return np.array(out, dtype=float)


def coverage(reps: int, seeds: tuple[int, ...]) -> None:
    rng = np.random.default_rng(1)
    for name, (draw, mean, median) in FAMILIES.items():
        for n in seeds:
            x = draw(rng, (reps, n))
            cells = []
            for label, truth, ci in (
                ("percentile", mean, _bootstrap(x, "percentile", np.mean)),
                ("BCa", mean, _bootstrap(x, "BCa", np.mean)),
                ("t (study)", mean, _study(x, median=False)),
                ("median BCa", median, _bootstrap(x, "BCa", np.median)),
                ("median (study)", median, _study(x, median=True)),
            ):
                hit = np.mean((ci[:, 0] <= truth) & (truth <= ci[:, 1]))
                cells.append(f"{label} {100 * hit:.1f}")
            print(f"{name:18s} n={n:2d}: " + ", ".join(cells))


def false_positives(reps: int, seeds: tuple[int, ...]) -> None:
    """Paired differences with no agent effect: normal noise around 0."""
    rng = np.random.default_rng(2)
    for n in seeds:
        d = rng.normal(0.0, 1.0, (reps, n))
        old = _bootstrap(d, "percentile", np.mean)
        old_rate = np.mean((old[:, 0] > 0) | (old[:, 1] < 0))
        new_rate = np.mean([paired_test(row, np.zeros(n)).p <= 0.05 for row in d])
        print(
            f"no difference, n={n:2d}: old rule {100 * old_rate:.1f} % claimed, "
            f"sign-flip test {100 * new_rate:.1f} %"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=4000, help="samples per cell")
    parser.add_argument("--seeds", type=int, nargs="+", default=[5, 10], help="seeds per sample")
    args = parser.parse_args()
    if args.reps < 1 or min(args.seeds) < 2:
        parser.error("--reps must be >= 1 and every --seeds >= 2")
    se = 100 * np.sqrt(0.95 * 0.05 / args.reps)
    print(f"{args.reps} samples per cell: Monte Carlo standard error {se:.2f} % at 95 %")
    coverage(args.reps, tuple(args.seeds))
    false_positives(args.reps, tuple(args.seeds))


if __name__ == "__main__":
    main()
