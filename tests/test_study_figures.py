"""What the study's figures draw, from made-up episodes whose numbers are known."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from matplotlib.patches import Ellipse

from agents.runner import Episode
from agents.study import figures
from agents.study.plan import Run

MICRO = "uvs_gym/MicroPosition-v0"
FRAMES = 100  # 3 s at 33 Hz; the last second is the last 33 frames


def _positioning(seed: int, last_second: np.ndarray) -> Episode:
    """A positioning episode whose true error is 1 mm until its last second."""
    error_m = np.concatenate([np.full(FRAMES - len(last_second), 1e-3), last_second])
    n = len(error_m)
    return Episode(
        seed,
        np.arange(n) / 33.0,
        np.zeros((n, 2)),
        np.zeros((n, 2)),
        np.zeros((n, 2)),
        np.zeros((n - 1, 2)),
        error_m * 1e5,
        error_m,
        np.ones(n, bool),
        None,
        None,
    )


def test_the_ellipses_are_of_the_positioning_episodes_last_second(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each ellipse's centre is the mean and its height twice the standard deviation of the
    true error over the last 33 frames of every seed's episode (Figs. 5.22-5.23)."""
    last = {  # (agent, zoom, seed) -> the last second's error, m
        (agent, zoom, seed): (1 + k) * 1e-6 + np.linspace(0, 1e-6, 33) * (1 + seed)
        for k, (agent, zoom) in enumerate(
            (a, z) for a in ("rls-gauss-newton", "rls-optimal") for z in (1.0, 4.0)
        )
        for seed in (0, 1)
    }
    results = [
        (
            Run("micro-position", MICRO, {"zoom": zoom}, agent, "position"),
            [_positioning(seed, last[(agent, zoom, seed)]) for seed in (0, 1)],
        )
        for agent in ("rls-gauss-newton", "rls-optimal")
        for zoom in (1.0, 4.0)
    ]
    drawn: dict[tuple[str, str], tuple[float, float]] = {}  # (panel, style) -> (centre, height)

    def recording_save(fig: Any, *rest: Any) -> None:
        for ax in fig.axes:
            for patch in ax.patches:
                assert isinstance(patch, Ellipse)
                drawn[(ax.get_title(), patch.get_linestyle())] = (patch.center[1], patch.height)

    monkeypatch.setattr(figures, "_save", recording_save)
    figures.ellipses(results, tmp_path, [])
    assert len(drawn) == 4
    for agent, style in (("rls-gauss-newton", ":"), ("rls-optimal", "-")):
        for zoom in (1.0, 4.0):
            pooled = np.concatenate([last[(agent, zoom, seed)] for seed in (0, 1)]) * 1e6
            centre, height = drawn[(f"{zoom:.0f}X", style)]
            assert centre == pytest.approx(pooled.mean(), rel=1e-9)
            assert height == pytest.approx(2 * pooled.std(), rel=1e-9)
