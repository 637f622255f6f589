"""The study's statistics: bootstrap intervals, paired differences, the findings' wording,
table cells with intervals and the probing time apart from the settling time."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.runner import Episode
from agents.study.plan import Run
from agents.study.report import _cell, findings
from agents.study.stats import excludes_zero, mean_interval, paired_difference
from agents.study.summary import episode_metrics


def test_mean_interval_covers_the_mean_and_narrows_with_more_seeds() -> None:
    rng = np.random.default_rng(1)
    covered, widths = 0, {}
    for n in (5, 40):
        for _ in range(50):
            x = rng.normal(3.0, 1.0, n)
            lo, hi = mean_interval(x)  # type: ignore[misc]
            covered += n == 40 and lo <= 3.0 <= hi
            widths.setdefault(n, []).append(hi - lo)
    assert covered >= 40  # about 95 % of 50 trials
    assert np.mean(widths[40]) < 0.5 * np.mean(widths[5])  # ~ 1 / sqrt(n)
    assert mean_interval([1.0]) is None and mean_interval([None, np.nan, 2.0]) is None
    assert mean_interval([2.0, 2.0, 2.0]) == (2.0, 2.0)
    lo, hi = mean_interval([1.0, 2.0, 9.0, 10.0, 11.0], median=True)  # type: ignore[misc]
    assert lo >= 1.0 and hi <= 11.0 and lo < 9.0 < hi


def test_paired_difference_excludes_zero_only_for_a_real_difference() -> None:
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


def _row(agent: str, per_seed_um: list[float]) -> dict[str, Any]:
    acc = [v * 1e-6 for v in per_seed_um]
    return {
        "task": "micro-position",
        "agent": agent,
        "condition": "default",
        "env_kwargs": {"zoom": 4.0},
        "accuracy_m": float(np.mean(acc)),
        "per_seed": {"accuracy_m": acc},
    }


def test_findings_claim_a_difference_only_when_the_interval_excludes_zero() -> None:
    close = findings(
        [_row("rls-gauss-newton", [0.34, 0.36, 0.33]), _row("rls-optimal", [0.35, 0.33, 0.35])]
    )
    assert len(close) == 1 and "no significant difference" in close[0]
    clear = findings(
        [
            _row("rls-gauss-newton", [0.30, 0.31, 0.29, 0.30]),
            _row("rls-optimal", [0.40, 0.42, 0.41, 0.40]),
        ]
    )
    assert "Gauss-Newton is more accurate" in clear[0] and "as in the thesis" in clear[0]


def test_cells_show_the_interval_over_seeds() -> None:
    row = {"accuracy_px": 2.0, "per_seed": {"accuracy_px": [1.0, 2.0, 3.0]}}
    assert _cell(row, "accuracy_px").startswith("2.00 [") and _cell(row, "missing") == "-"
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
