"""The study's rows beyond the thesis on the PA10: six-DOF alignment and recognition among
look-alikes (the plan, the right-features metric, its tables and figures)."""

from __future__ import annotations

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.factory import STUDY_AGENTS
from agents.runner import Episode, run_episode
from agents.study.execute import run_all
from agents.study.figures import all_figures
from agents.study.plan import DISTRACTORS, RECOGNITION_AGENTS, TASKS, Run, build_plan
from agents.study.report import tables
from agents.study.summary import RIGHT_PX, episode_metrics, summarize

ALIGN = "uvs_gym/PA10ShapeAlign-v0"


def test_recognition_runs_in_pixel_mode_only_and_by_default_there() -> None:
    with pytest.raises(ValueError, match=r"\['recognition'\] measure the vision pipeline"):
        build_plan(("recognition",), ("ibvs",))
    assert "recognition" not in {r.task for r in build_plan()}  # model mode: left out
    six = [r for r in build_plan() if r.task == "shape-align-6d"]
    # every agent, sb3 with its model, and the plate model that only this task is for
    assert {r.agent for r in six} == set(STUDY_AGENTS) | set(agents.PLATE_ONLY)
    assert {r.env_id for r in six} == {"uvs_gym/PA10ShapeAlign6D-v0"}
    assert all(r.kind == "align" and r.max_episode_steps == 600 for r in six)
    runs = [r for r in build_plan(features="pixels") if r.task == "recognition"]
    assert {r.task for r in build_plan(features="pixels")} == set(TASKS)
    assert sorted((r.env_kwargs["distractors"], r.agent) for r in runs) == sorted(
        (n, a) for n in DISTRACTORS for a in RECOGNITION_AGENTS
    )
    assert all(r.env_kwargs["features"] == "pixels" and r.env_id == ALIGN for r in runs)


def _episode(s: np.ndarray, s_true: np.ndarray | None, valid: np.ndarray) -> Episode:
    n = len(s)
    return Episode(
        seed=0,
        time_s=np.arange(n) / 30.0,
        s=s,
        s_star=np.zeros_like(s),
        q=np.zeros((n, 3)),
        actions=np.zeros((n - 1, 3)),
        true_error_px=np.full(n, 0.5),
        error_m=np.full(n, 1e-4),
        valid=valid,
        on_trajectory=None,
        jacobian_error=None,
        s_true=s_true,
        truncated=True,
    )


def test_right_features_rate_counts_valid_frames_near_the_true_features() -> None:
    rng = np.random.default_rng(0)
    truth = rng.uniform(0, 300, (40, 6))
    seen = truth + rng.normal(0, 0.3, truth.shape)  # the right plate: sub-pixel agreement
    seen[10:20] += 60.0  # ten frames on a look-alike 60 px away
    seen[20:22, 0] += 1.2 * RIGHT_PX * np.sqrt(6)  # just outside RIGHT_PX rms
    valid = np.ones(40, bool)
    valid[30:40] = False  # held frames do not count, whatever they show
    seen[30:40] += 100.0
    run = Run("recognition", ALIGN, {"distractors": 2}, "ibvs", "align")
    assert episode_metrics(run, _episode(seen, truth, valid))["right_features_rate"] == 18 / 30
    lost = truth.copy()
    lost[25:] = np.nan  # out of view: not a frame with features
    assert episode_metrics(run, _episode(seen, lost, valid))["right_features_rate"] == 13 / 25
    assert episode_metrics(run, _episode(seen, None, valid))["right_features_rate"] is None


def test_the_runner_records_the_true_features_each_observation_shows() -> None:
    """Noise-free model features are the true ones, ``latency_frames`` late."""
    for latency in (0, 2):
        env = gym.make(ALIGN, noise_px=0.0, latency_frames=latency, max_episode_steps=30)
        ep = run_episode(env, agents.make("ibvs", env), seed=3, true_features=True)
        assert ep.s_true is not None and ep.s_true.shape == ep.s.shape
        np.testing.assert_allclose(ep.s_true, ep.s, atol=1e-9)
        assert np.ptp(ep.s[:, 0]) > 1.0  # the plate moved: a wrong delay would show
        env.close()
    assert run_episode(env, agents.make("ibvs", env), seed=3).s_true is None


def test_recognition_rows_tables_and_figures(tmp_path: Path) -> None:
    """Two short pixel-mode recognition runs with look-alikes: the right plate in every frame,
    the table's cell is that rate, and the figures outline the recognised plate."""
    runs = build_plan(("recognition", "camera-bump"), ("rls-gauss-newton",), "pixels", quick=True)
    for run in runs:
        run.max_episode_steps = 20
    results = run_all(runs, [0])
    rows = [summarize(run, eps) for run, eps in zip(runs, results, strict=True)]
    recognition = [r for r in rows if r["task"] == "recognition"]
    assert [r["env_kwargs"]["distractors"] for r in recognition] == [0, 2]
    assert all(r["right_features_rate"] == 1.0 for r in recognition)
    titled = dict(tables(rows))
    (table,) = [t for title, t in titled.items() if title.startswith("Shape alignment among")]
    assert table.count("| 100.0 |") == 2 and "| 2 look-alikes | rls-gauss-newton |" in table
    drawn = {name for _, name in all_figures(list(zip(runs, results, strict=True)), tmp_path)}
    assert {"recognition.png", "camera_bump.png"} <= drawn
