"""The study's statistics: the intervals' simulated coverage, Wilson intervals, the exact
paired tests, Holm's correction, the findings' wording, table cells with intervals and the
probing time apart from the settling time."""

from __future__ import annotations

import itertools
import warnings
from typing import Any

import numpy as np
import pytest

from agents.runner import Episode
from agents.study.plan import Run
from agents.study.report import _cell, _ok, findings, findings_note
from agents.study.stats import (
    excludes_zero,
    holm,
    mcnemar,
    mean_interval,
    paired_difference,
    paired_test,
    success_interval,
)
from agents.study.summary import episode_metrics

Z = 1.959963984540054  # the standard normal's 97.5 % quantile
# The per-seed values a cell summarises are each a mean over an episode's frames: close to
# normal, a little right-skewed (errors are positive). Lognormal(0, 0.25) has a skewness of
# 0.78. Monte Carlo standard error of a coverage near 95 % over REPS draws:
# sqrt(0.95 * 0.05 / REPS) = 0.49 % at 2000, so 93 % is 4 standard errors below 95 %.
REPS = 2000
FAMILIES = {
    "normal": (lambda rng, n: rng.normal(3.0, 1.0, n), 3.0),
    "lognormal": (lambda rng, n: rng.lognormal(0.0, 0.25, n), float(np.exp(0.25**2 / 2))),
}


@pytest.mark.parametrize("n", [5, 10])
@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_the_mean_interval_covers_the_mean_at_least_93_percent(family: str, n: int) -> None:
    """The percentile bootstrap this replaced covered 84 % (normal, 5 seeds)."""
    draw, truth = FAMILIES[family]
    rng = np.random.default_rng(7)
    hits = 0
    for _ in range(REPS):
        lo, hi = mean_interval(draw(rng, n))  # type: ignore[misc]
        hits += lo <= truth <= hi
    assert hits / REPS >= 0.93


@pytest.mark.parametrize(("n", "exact"), [(5, 1 - 2 / 2**5), (10, 1 - 2 * 11 / 2**10)])
def test_the_median_interval_covers_the_median_whatever_the_distribution(
    n: int, exact: float
) -> None:
    """Heavily skewed data (lognormal, sigma 1, median 1): the order-statistic interval
    covers as often as its exact coverage says ([x1, x5] at 5 values, [x2, x9] at 10)."""
    rng = np.random.default_rng(8)
    reps = 1000  # standard error 0.8 % at 93.75 %
    hits = 0
    for _ in range(reps):
        lo, hi = mean_interval(rng.lognormal(0.0, 1.0, n), median=True)  # type: ignore[misc]
        hits += lo <= 1.0 <= hi
    assert hits / reps >= 0.93
    assert abs(hits / reps - exact) < 4 * np.sqrt(exact * (1 - exact) / reps)


def test_degenerate_data_give_a_clear_result_without_warnings() -> None:
    """Identical values (ties everywhere): a zero-width interval, p = 1; no NaN, no warning
    (BCa would give NaN and a DegenerateDataWarning)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for n in (2, 5, 10):
            same = [0.7] * n
            assert mean_interval(same) == (0.7, 0.7)
            assert mean_interval(same, median=True) == (0.7, 0.7)
            assert paired_test(same, same).p == 1.0
            assert mcnemar([True] * n, [True] * n) == 1.0
            assert success_interval([True] * n) is not None
        lo, hi = mean_interval([1.0, 1.0, 1.0, 1.0, 2.0])  # type: ignore[misc]
        assert np.isfinite([lo, hi]).all() and lo < 1.2 < hi


def test_mean_interval_edge_cases_and_width() -> None:
    rng = np.random.default_rng(1)
    widths: dict[int, list[float]] = {5: [], 40: []}
    for n, runs in widths.items():
        for _ in range(50):
            lo, hi = mean_interval(rng.normal(3.0, 1.0, n))  # type: ignore[misc]
            runs.append(hi - lo)
    assert np.mean(widths[40]) < 0.5 * np.mean(widths[5])  # ~ 1 / sqrt(n)
    assert mean_interval([1.0]) is None and mean_interval([None, np.nan, 2.0]) is None
    assert mean_interval([2.0, 2.0, 2.0]) == (2.0, 2.0)  # degenerate: no warning, no NaN
    assert mean_interval([2.0, 2.0, 2.0], median=True) == (2.0, 2.0)
    assert mean_interval([1.0, 2.0, 9.0, 10.0, 11.0], median=True) == (1.0, 11.0)
    assert mean_interval([1.0, 2.0, 9.0, 10.0], median=True) is None  # [min, max]: 87.5 %
    assert mean_interval(list(range(10)), median=True) == (1.0, 8.0)  # [x2, x9]: 97.9 %
    x = [1.0, 2.0, 3.0, 4.0, 5.5]
    lo, hi = mean_interval(x)  # type: ignore[misc]
    half = 2.7764451051977987 * np.std(x, ddof=1) / np.sqrt(5)  # t(4) 97.5 % quantile
    assert (lo, hi) == pytest.approx((np.mean(x) - half, np.mean(x) + half))
    with pytest.raises(ValueError, match="level"):
        mean_interval(x, level=95)


@pytest.mark.parametrize(("k", "n"), [(5, 5), (0, 5), (3, 5), (9, 10)])
def test_success_intervals_are_wilson(k: int, n: int) -> None:
    p = k / n
    centre = (p + Z**2 / (2 * n)) / (1 + Z**2 / n)
    half = Z / (1 + Z**2 / n) * np.sqrt(p * (1 - p) / n + Z**2 / (4 * n**2))
    lo, hi = success_interval([True] * k + [False] * (n - k))  # type: ignore[misc]
    assert (lo, hi) == pytest.approx((centre - half, centre + half))
    assert success_interval([]) is None


def test_a_success_rate_of_5_in_5_shows_its_interval() -> None:
    row = {"success_rate": 1.0, "failures": [], "per_seed": {"success": [True] * 5}}
    assert _ok(row) == "100 % [57, 100]"


def _sign_flip_p(d: list[float]) -> float:
    """The two-sided sign-flip p-value by enumeration (the reference the test checks)."""
    signs = np.array(list(itertools.product((-1.0, 1.0), repeat=len(d))))
    means = np.abs(signs @ np.asarray(d, dtype=float)) / len(d)
    return float(np.mean(means >= abs(np.mean(d)) * (1 - 1e-9)))


@pytest.mark.parametrize(
    "d",
    [
        [-0.04, 0.18, 0.09, 0.08, 0.08],  # the default report's 1X square, um
        [0.3, -0.1, 0.25, 0.2, 0.4, 0.1, -0.05, 0.3],
        [1.0] * 8 + [-0.1, -0.1],
        [0.1] * 5,
    ],
)
def test_the_paired_test_is_the_exact_sign_flip_test(d: list[float]) -> None:
    test = paired_test(d, [0.0] * len(d))
    assert test.n == len(d) and test.difference == pytest.approx(np.mean(d))
    assert test.p == pytest.approx(_sign_flip_p(d))


def test_the_paired_test_on_identical_and_missing_values() -> None:
    assert paired_test([0.3] * 5, [0.3] * 5).p == 1.0  # identical per-seed values
    assert paired_test([0.4] * 5, [0.3] * 5).p == pytest.approx(2 / 32)  # the least with 5
    assert paired_test([0.4] * 10, [0.3] * 10).p == pytest.approx(2 / 1024)
    skipped = paired_test([1.0, None, 3.0, np.nan], [0.5, 2.0, None, 1.0])
    assert skipped.n == 1 and skipped.p == 1.0
    assert paired_test([None], [1.0]).p == 1.0
    with pytest.raises(ValueError, match="same seeds"):
        paired_test([1.0, 2.0], [1.0])


def test_mcnemar_is_exact_on_the_discordant_pairs() -> None:
    a, b = [True] * 5, [False] * 5
    assert mcnemar(a, b) == pytest.approx(2 / 32)
    assert mcnemar(a, a) == 1.0  # no discordant pair
    # 7 seeds only a succeeds, 1 only b, 2 both: P(X <= 1 or X >= 7), X ~ B(8, 1/2)
    a = [True] * 7 + [False] + [True, True]
    b = [False] * 7 + [True] + [True, True]
    assert mcnemar(a, b) == pytest.approx(18 / 256)
    with pytest.raises(ValueError, match="same seeds"):
        mcnemar([True], [True, False])


def test_holm_steps_down() -> None:
    assert holm([0.01, 0.04, 0.03, 0.005]) == pytest.approx([0.03, 0.06, 0.06, 0.02])
    assert holm([0.5, 0.5]) == pytest.approx([1.0, 1.0])
    assert holm([0.2]) == [0.2] and holm([]) == []
    with pytest.raises(ValueError, match="p-values"):
        holm([0.1, 1.5])


def test_excludes_zero_needs_the_whole_interval_on_one_side() -> None:
    assert not excludes_zero((0.0, 0.0))  # zero width at 0: no difference
    assert not excludes_zero((-0.1, 0.0)) and not excludes_zero((0.0, 0.2))
    assert excludes_zero((1e-9, 0.2)) and excludes_zero((-0.2, -1e-9))
    assert not excludes_zero(None)


def test_paired_difference_is_the_mean_difference_with_its_interval() -> None:
    rng = np.random.default_rng(2)
    base = rng.normal(5.0, 2.0, 10)  # large spread between seeds, shared by both agents
    diff, interval = paired_difference(base + 0.3 + rng.normal(0, 0.05, 10), base)
    assert diff == pytest.approx(0.3, abs=0.05) and excludes_zero(interval)
    same, interval = paired_difference(base + rng.normal(0, 0.05, 10), base)
    assert abs(same) < 0.05 and not excludes_zero(interval)
    _, skipped = paired_difference([1.0, None, 3.0], [0.5, 2.0, None])
    assert skipped is None  # one usable pair only
    with pytest.raises(ValueError, match="same seeds"):
        paired_difference([1.0, 2.0], [1.0])


def _row(agent: str, per_seed_um: list[float], zoom: float = 4.0, **kw: Any) -> dict[str, Any]:
    acc = [v * 1e-6 for v in per_seed_um]
    return {
        "task": kw.get("task", "micro-position"),
        "agent": agent,
        "condition": "default",
        "env_kwargs": {"zoom": zoom, **({"trajectory": kw["path"]} if "path" in kw else {})},
        "seeds": list(range(len(acc))),
        "accuracy_m": float(np.mean(acc)),
        "per_seed": {"accuracy_m": acc},
    }


def _pair(gn: list[float], opt: list[float], **kw: Any) -> list[dict[str, Any]]:
    return [_row("rls-gauss-newton", gn, **kw), _row("rls-optimal", opt, **kw)]


def test_findings_from_identical_values_say_no_significant_difference() -> None:
    for values in ([0.3] * 5, [0.3] * 10, [0.31, 0.35, 0.33, 0.30, 0.36]):
        found = findings(_pair(values, values))
        assert len(found) == 1 and "no significant difference" in found[0], found


def test_a_constant_difference_over_5_seeds_is_not_decided() -> None:
    """Differences of 0.1 um on every seed: a zero-width interval away from 0, which the old
    bootstrap rule called a difference; 5 pairs cannot give p below 0.0625."""
    found = findings(_pair([0.3] * 5, [0.4] * 5))
    assert "no significant difference" in found[0] and "p = 0.0625" in found[0]
    note = findings_note(_pair([0.3] * 5, [0.4] * 5))
    assert "not decided" in note and "0.0625" in note
    assert "not decided" not in findings_note(_pair([0.3] * 10, [0.4] * 10))


def test_the_default_reports_1x_square_finding_is_no_significant_difference() -> None:
    """The default study's per-seed 1X square accuracies (um, seeds 0-4, before this
    change), whose paired differences [-0.04, +0.18, +0.09, +0.08, +0.08] the percentile
    bootstrap called 'optimal is more accurate'."""
    gn = [0.9517, 1.2422, 1.1001, 0.9935, 1.0832]
    opt = [0.9906, 1.0628, 1.0132, 0.9170, 1.0032]
    found = findings(_pair(gn, opt, zoom=1.0, task="micro-trajectory", path="square"))
    assert len(found) == 1 and found[0].startswith("1X square: no significant difference")
    assert "p = 0.125" in found[0]


def test_a_clear_difference_over_10_seeds_is_claimed() -> None:
    rng = np.random.default_rng(3)
    base = list(0.35 + rng.normal(0, 0.02, 10))
    found = findings(_pair(base, [b + 0.1 for b in base]))
    assert "Gauss-Newton is more accurate" in found[0] and "as in the thesis" in found[0]
    assert "p = 0.00195" in found[0]
    worse = findings(_pair([b + 0.1 for b in base], base))
    assert "optimal is more accurate" in worse[0] and "unlike the thesis" in worse[0]


def test_holm_corrects_over_all_the_findings_of_a_report() -> None:
    """One finding with p = 8/1024 is significant alone, not among 8 (Holm: 0.0625)."""
    gn = [0.3] * 10
    opt = [g + d for g, d in zip(gn, [0.1] * 8 + [-0.01, -0.01], strict=True)]
    alone = findings(_pair(gn, opt))
    assert "Gauss-Newton is more accurate" in alone[0] and "p = 0.00781" in alone[0]
    rows = [
        r
        for zoom in (1.0, 4.0)
        for kw in (
            {"task": "micro-position"},
            *({"task": "micro-trajectory", "path": p} for p in ("square", "circle", "sine")),
        )
        for r in _pair(gn, opt, zoom=zoom, **kw)
    ]
    eight = findings(rows)
    assert len(eight) == 8
    assert all("no significant difference" in f and "Holm 0.0625" in f for f in eight)


def test_findings_pair_only_rows_on_the_same_seeds() -> None:
    rows = _pair([0.3] * 5, [0.4] * 5)
    rows[1]["seeds"] = [5, 6, 7, 8, 9]
    with pytest.raises(ValueError, match="different seeds"):
        findings(rows)


def test_cells_show_the_interval_over_seeds() -> None:
    row = {"accuracy_px": 2.0, "per_seed": {"accuracy_px": [1.0, 2.0, 3.0]}}
    assert _cell(row, "accuracy_px") == "2.00 [-0.48, 4.48]"  # t(2): 2 +- 4.303 / sqrt(3)
    assert _cell(row, "missing") == "-"
    assert _cell({"accuracy_px": 2.0}, "accuracy_px") == "2.00"  # no per-seed values


def test_settling_time_is_from_the_step_and_the_probing_time_apart() -> None:
    """A synthetic step: 10 frames of probing, then the error decays from 70 px to 0; the
    settling time counts from the reset, the probing time is its own field."""
    fps = 33.0
    t = np.arange(200) / fps
    error = np.where(t < 10 / fps, 70.0, 70.0 * np.exp(-4.0 * (t - 10 / fps)))
    jac = np.where(np.arange(200) < 10, np.nan, 0.1)
    ep = Episode(
        0,
        t,
        np.zeros((200, 2)),
        np.zeros((200, 2)),
        np.zeros((200, 2)),
        np.zeros((199, 2)),
        error,
        error * 6e-6,
        np.ones(200, bool),
        None,
        jac,
        truncated=True,
    )
    run = Run("micro-position", "uvs_gym/MicroPosition-v0", {}, "rls-gauss-newton", "position")
    m = episode_metrics(run, ep)
    expected = 10 / fps + np.log(1 / 0.03) / 4.0  # into the 3 % band of the 70 px step
    assert m["settling_time_s"] == pytest.approx(expected, abs=1.5 / fps)
    assert m["probing_time_s"] == pytest.approx(10 / fps)
    assert m["success"]


@pytest.mark.parametrize("level", [0.0, 1.0, 1.5, -0.5, 95])
def test_a_level_outside_0_1_is_refused(level: float) -> None:
    x = [1.0, 2.0, 3.0, 4.0, 5.5]
    with pytest.raises(ValueError, match="level"):
        mean_interval(x, level=level)
    with pytest.raises(ValueError, match="level"):
        mean_interval(x, level=level, median=True)
    with pytest.raises(ValueError, match="level"):
        success_interval([True, False], level=level)


def test_the_level_reaches_every_interval() -> None:
    """A 50 % interval: the t(4) quantile 0.7407 (t interval, also of a paired difference)
    and Wilson's z = 0.6745."""
    x = [1.0, 2.0, 3.0, 4.0, 5.5]
    half = 0.7406971387 * np.std(x, ddof=1) / np.sqrt(5)  # t(4) 75 % quantile
    assert mean_interval(x, level=0.5) == pytest.approx((np.mean(x) - half, np.mean(x) + half))
    diff, interval = paired_difference([v + 1.0 for v in x], [1.0] * 5, level=0.5)
    assert diff == pytest.approx(np.mean(x))
    assert interval == pytest.approx((np.mean(x) - half, np.mean(x) + half))
    z, n, p = 0.6744897501960817, 5, 3 / 5
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    wilson = success_interval([True, True, True, False, False], level=0.5)
    assert wilson == pytest.approx((centre - half, centre + half))


def test_booleans_and_integers_count_as_numbers() -> None:
    """Per-seed values given as bools or ints are read as floats (numpy cannot subtract
    bools)."""
    flags = [True, False, True, True, False]
    numbers = [1.0, 0.0, 1.0, 1.0, 0.0]
    assert mean_interval(flags) == pytest.approx(mean_interval(numbers))
    assert mean_interval([1, 0, 1, 1, 0], median=True) == (0.0, 1.0)
    assert paired_test(flags, [False] * 5).difference == pytest.approx(0.6)
    assert paired_difference(flags, [False] * 5)[0] == pytest.approx(0.6)


def test_no_pair_and_one_pair() -> None:
    """No usable pair: n = 0, a NaN difference, p = 1, no interval; one pair: its
    difference, p = 1, no interval."""
    none = paired_test([None, 1.0], [1.0, np.nan])
    assert none.n == 0 and np.isnan(none.difference) and none.p == 1.0
    diff, interval = paired_difference([None, 1.0], [1.0, np.nan])
    assert np.isnan(diff) and interval is None
    assert paired_difference([1.0, None], [0.25, 2.0]) == (0.75, None)


def test_more_than_13_pairs_are_sampled_reproducibly() -> None:
    """16 pairs: 9999 sign assignments drawn from the fixed seed, the same p on every call,
    within 4 standard errors of the exact enumeration of all 2^16."""
    d = list(np.random.default_rng(5).normal(0.1, 0.3, 16))
    exact = _sign_flip_p(d)
    ps = {paired_test(d, [0.0] * 16).p for _ in range(3)}
    assert len(ps) == 1
    assert abs(ps.pop() - exact) < 4 * np.sqrt(exact * (1 - exact) / 9999)
    assert 0.05 < exact < 0.5  # a p the sampling visibly varies


def test_holm_keeps_zero_caps_at_one_and_refuses_non_numbers() -> None:
    assert holm([0.0, 0.5]) == [0.0, 0.5]
    assert holm([0.6, 0.7]) == [1.0, 1.0]  # 2 x 0.6 capped
    assert holm([0.04, 0.01, 0.04]) == pytest.approx([0.08, 0.03, 0.08])  # ties
    for bad in ([0.1, None], [-0.1], [np.nan], [[0.1, 0.2]]):
        with pytest.raises(ValueError, match="p-values"):
            holm(bad)  # type: ignore[arg-type]
