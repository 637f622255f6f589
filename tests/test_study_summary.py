"""The study's per-episode metrics and table rows (``agents.study.summary``) on synthetic
episodes whose settling time, accuracy and success are known in advance (thesis 5.1-5.2)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from agents.runner import Episode
from agents.study.plan import Run
from agents.study.summary import episode_metrics, summarize
from agents.study.thesis import thesis_entry

FPS = 30.0
M_PER_PX = 6e-6
ALIGN = Run("shape-align", "uvs_gym/PA10ShapeAlign-v0", {}, "ibvs", "align")
POSITION = Run(
    "micro-position", "uvs_gym/MicroPosition-v0", {}, "rls-gauss-newton", "position", key=1.0
)


def _episode(error: np.ndarray, seed: int = 0, **kwargs: Any) -> Episode:
    """An episode with true error ``error`` (px) at FPS frames per second, M_PER_PX m/px."""
    n = len(error)
    z = np.zeros((n, 2))
    t = np.arange(n) / FPS
    on = kwargs.pop("on_trajectory", None)
    jac = kwargs.pop("jacobian_error", None)
    return Episode(
        seed, t, z, z, z, z[1:], error, error * M_PER_PX, np.ones(n, bool), on, jac, **kwargs
    )


def test_alignment_succeeds_on_the_final_error_not_on_the_first_dip() -> None:
    """Align: success = the final true error below 1 px; a dip below 1 px earlier does not
    count. Accuracy and precision are the mean and std of the error over the last second."""
    error = np.r_[np.linspace(20.0, 0.5, 60), np.full(60, 0.5), np.linspace(0.5, 2.0, 60)]
    dipped = episode_metrics(ALIGN, _episode(error))
    assert not dipped["success"]
    last = error[-30:]
    assert dipped["accuracy_px"] == pytest.approx(last.mean(), rel=1e-12)
    assert dipped["precision_px"] == pytest.approx(last.std(), rel=1e-12)
    assert dipped["accuracy_m"] == pytest.approx(last.mean() * M_PER_PX, rel=1e-9)
    assert dipped["final_true_error_px"] == 2.0
    assert dipped["settling_time_s"] is None  # no settling time for alignment
    done = np.r_[error[:150], np.full(30, 0.99)]
    assert episode_metrics(ALIGN, _episode(done))["success"]
    assert not episode_metrics(ALIGN, _episode(done, features_lost=True))["success"]
    at_bound = np.r_[error[:150], np.full(30, 1.0)]  # "below 1 px": 1 px is not a success
    assert not episode_metrics(ALIGN, _episode(at_bound))["success"]


def test_position_settles_into_the_3_percent_band_and_is_measured_after() -> None:
    """Position: a 50 px step decaying as 50 exp(-t / tau) enters the 3 % band (1.5 px) at
    tau ln(1 / 0.03) = 1.75 s (the first frame from then on); accuracy and precision are over
    the frames after it, and success needs it settled and the final error below 1 px."""
    tau = 0.5
    t = np.arange(150) / FPS
    error = 50.0 * np.exp(-t / tau)
    m = episode_metrics(POSITION, _episode(error))
    first_in = int(np.ceil(tau * np.log(1 / 0.03) * FPS))  # frame 53 (1.767 s)
    assert m["settling_time_s"] == pytest.approx(first_in / FPS, abs=1e-9)
    after = error[first_in:]
    assert m["accuracy_px"] == pytest.approx(after.mean(), rel=1e-12)
    assert m["precision_px"] == pytest.approx(after.std(), rel=1e-12)
    assert m["success"] and m["probing_time_s"] is None
    # the same step ending 2 px off: outside the band at the end, so never settled
    late = np.r_[error[:120], np.full(30, 2.0)]
    unsettled = episode_metrics(POSITION, _episode(late))
    assert unsettled["settling_time_s"] is None and not unsettled["success"]
    assert unsettled["accuracy_px"] == pytest.approx(2.0)  # over the last second
    # settled (1.2 px, in the band) but not below 1 px: no success either
    near = np.r_[error[:120], np.full(30, 1.2)]
    assert not episode_metrics(POSITION, _episode(near))["success"]


def test_after_a_zoom_change_settling_is_once_the_error_stays_below_1_px() -> None:
    """With a zoom schedule, the response is measured from the last change (2 s): settled
    once the error stays below 1 px, here 0.5 s after the change."""
    run = Run(
        "zoom-change",
        "uvs_gym/MicroPosition-v0",
        {"zoom_schedule": [(1.0, 2.0), (2.0, 4.0)]},
        "rls-gauss-newton",
        "position",
    )
    error = np.r_[np.full(60, 0.3), np.full(15, 3.0), np.full(45, 0.4)]  # change at frame 60
    error[62] = 0.8  # a dip below 1 px that does not last
    m = episode_metrics(run, _episode(error))
    assert m["settling_time_s"] == pytest.approx(15 / FPS, abs=1e-9)
    assert m["success"]
    assert m["accuracy_px"] == pytest.approx(0.4)
    still_out = error.copy()
    still_out[-1] = 1.0  # not below 1 px on the last frame: never settled
    assert episode_metrics(run, _episode(still_out))["settling_time_s"] is None
    bump = Run("camera-bump", "x", {"camera_bump": (2.0, 0.01)}, "rls-gauss-newton", "align")
    assert episode_metrics(bump, _episode(error))["settling_time_s"] == pytest.approx(0.5)


def test_trajectory_metrics_are_over_the_lap_and_success_is_the_lap_completed() -> None:
    """Trajectory: accuracy and precision over the frames on the trajectory; success = the
    episode ran to its end (truncated) with the feature in view."""
    run = Run("micro-trajectory", "x", {}, "rls-gauss-newton", "trajectory")
    error = np.r_[np.full(30, 40.0), np.linspace(1.0, 3.0, 90)]
    on = np.r_[np.zeros(30, bool), np.ones(90, bool)]
    m = episode_metrics(run, _episode(error, on_trajectory=on, truncated=True))
    assert m["accuracy_px"] == pytest.approx(2.0, rel=1e-12)
    assert m["precision_px"] == pytest.approx(np.linspace(1.0, 3.0, 90).std(), rel=1e-12)
    assert m["success"]
    assert not episode_metrics(run, _episode(error, on_trajectory=on))["success"]
    lost = _episode(error, on_trajectory=on, truncated=True, features_lost=True)
    assert not episode_metrics(run, lost)["success"]


def test_probing_time_is_the_leading_frames_without_an_estimate() -> None:
    error = np.linspace(50.0, 0.1, 120)
    jac = np.r_[np.full(12, np.nan), np.full(108, 0.1)]
    m = episode_metrics(ALIGN, _episode(error, jacobian_error=jac))
    assert m["probing_time_s"] == pytest.approx(12 / FPS)
    never = episode_metrics(ALIGN, _episode(error, jacobian_error=np.full(120, np.nan)))
    assert never["probing_time_s"] == pytest.approx(119 / FPS)  # the whole episode


def test_failed_and_empty_episodes_are_failures() -> None:
    failed = episode_metrics(ALIGN, _episode(np.ones(10), failed="RuntimeError: boom"))
    assert failed == {"success": False, "failed": "RuntimeError: boom"}
    assert episode_metrics(ALIGN, _episode(np.ones(1))) == {"success": False, "failed": "no steps"}
    lost = episode_metrics(ALIGN, _episode(np.r_[np.ones(40), np.inf]))
    assert not lost["success"] and lost["final_true_error_px"] == np.inf


def test_a_row_aggregates_its_seeds() -> None:
    """A row: success rate, mean accuracy and precision, median settling time, median and
    95th percentile of the final error, per-seed values in seed order, the thesis's entry."""
    t = np.arange(150) / FPS
    episodes, settles, finals = [], [], []
    for seed, tau in enumerate((0.3, 0.4, 0.5)):
        error = 50.0 * np.exp(-t / tau)
        if seed == 2:
            error = np.r_[error[:120], np.full(30, 2.0)]  # never settles, fails
        episodes.append(_episode(error, seed=10 + seed))
        settles.append(np.ceil(tau * np.log(1 / 0.03) * FPS) / FPS if seed < 2 else None)
        finals.append(float(error[-1]))
    row = summarize(POSITION, episodes)
    per = [episode_metrics(POSITION, ep) for ep in episodes]
    assert row["seeds"] == [10, 11, 12]
    assert row["success_rate"] == pytest.approx(2 / 3)
    assert row["per_seed"]["success"] == [True, True, False]
    assert row["per_seed"]["final_true_error_px"] == finals
    assert row["per_seed"]["settling_time_s"][2] is None
    np.testing.assert_allclose(row["per_seed"]["settling_time_s"][:2], settles[:2], atol=1e-9)
    assert row["settling_time_s"] == pytest.approx(np.mean(settles[:2]), abs=1e-9)  # median
    assert row["accuracy_px"] == pytest.approx(np.mean([p["accuracy_px"] for p in per]))
    assert row["precision_px"] == pytest.approx(np.mean([p["precision_px"] for p in per]))
    assert row["accuracy_m"] == pytest.approx(row["accuracy_px"] * M_PER_PX, rel=1e-9)
    assert row["final_true_error_px"] == pytest.approx(np.median(finals))
    assert row["final_true_error_p95_px"] == pytest.approx(np.percentile(finals, 95))
    assert row["final_true_error_m"] == pytest.approx(np.median(finals) * M_PER_PX)
    assert row["thesis"] == thesis_entry("micro-position", "rls-gauss-newton", 1.0)
    assert row["thesis"]["source"] == "thesis Table 5.3"
    assert row["failures"] == [] and row["probing_time_s"] is None
    other = Run("micro-position", "x", {}, "rls-gauss-newton", "position", "noise 2 px", 1.0)
    assert summarize(other, episodes)["thesis"] is None  # only the default condition
    align = summarize(ALIGN, episodes)
    assert align["settling_time_s"] is None  # no settling time for alignment rows
