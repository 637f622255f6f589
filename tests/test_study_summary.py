"""The study's per-episode metrics and table rows (``agents.study.summary``) on synthetic
episodes whose settling time, accuracy and success are known in advance (thesis 5.1-5.2)."""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import pytest

from agents.runner import Episode
from agents.study.plan import Run
from agents.study.summary import episode_metrics, summarize
from agents.study.thesis import thesis_entry
from uvs_gym.metrics import TRACKING_SUCCESS_PX

FPS = 30.0
M_PER_PX = 6e-6
ALIGN = Run("shape-align", "uvs_gym/PA10ShapeAlign-v0", {}, "ibvs", "align")
POSITION = Run(
    "micro-position", "uvs_gym/MicroPosition-v0", {}, "rls-gauss-newton", "position", key=1.0
)


def _episode(
    error: np.ndarray, seed: int = 0, t0: float = 0.0, fps: float = FPS, **kwargs: Any
) -> Episode:
    """An episode with true error ``error`` (px) at ``fps`` frames per second from ``t0`` (s),
    M_PER_PX m/px."""
    n = len(error)
    z = np.zeros((n, 2))
    t = t0 + np.arange(n) / fps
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
    ok = episode_metrics(ALIGN, _episode(done))
    assert ok["success"] and ok["failed"] is None
    assert ok["precision_m"] == pytest.approx(ok["precision_px"] * M_PER_PX, rel=1e-9)
    assert not episode_metrics(ALIGN, _episode(np.r_[done, 1.5]))["success"]  # the last frame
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
        {"zoom_schedule": [(0.5, 1.5), (1.0, 2.0), (2.0, 4.0)]},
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
    one_frame = np.r_[np.full(60, 0.3), 3.0, np.full(59, 0.4)]
    assert episode_metrics(run, _episode(one_frame))["settling_time_s"] == pytest.approx(1 / FPS)
    never_out = np.full(120, 0.3)  # below 1 px from the change on: settled at once
    assert episode_metrics(run, _episode(never_out))["settling_time_s"] == 0.0
    just_after = episode_metrics(run, _episode(np.full(61, 0.3)))  # one frame after the change
    assert just_after["settling_time_s"] == 0.0 and just_after["success"]
    before = episode_metrics(run, _episode(np.full(50, 0.3)))  # ended before the change
    assert before["settling_time_s"] is None and not before["success"]


def test_trajectory_metrics_are_over_the_lap_and_success_is_the_lap_tracked() -> None:
    """Trajectory: accuracy and precision over the frames on the trajectory; success = the
    episode ran to its end (truncated) with the feature in view and the lap's accuracy below
    TRACKING_SUCCESS_PX; lap_completed = the first two alone."""
    run = Run("micro-trajectory", "x", {}, "rls-gauss-newton", "trajectory")
    error = np.r_[np.full(30, 40.0), np.linspace(1.0, 3.0, 90)]
    on = np.r_[np.zeros(30, bool), np.ones(90, bool)]
    m = episode_metrics(run, _episode(error, on_trajectory=on, truncated=True))
    assert m["accuracy_px"] == pytest.approx(2.0, rel=1e-12)
    assert m["precision_px"] == pytest.approx(np.linspace(1.0, 3.0, 90).std(), rel=1e-12)
    assert m["success"] and m["lap_completed"]
    unfinished = episode_metrics(run, _episode(error, on_trajectory=on))
    assert not unfinished["success"] and not unfinished["lap_completed"]
    lost = _episode(error, on_trajectory=on, truncated=True, features_lost=True)
    assert not episode_metrics(run, lost)["success"]
    assert not episode_metrics(run, lost)["lap_completed"]
    everywhere = episode_metrics(run, _episode(error, truncated=True))  # no mask: every frame
    assert everywhere["accuracy_px"] == pytest.approx(error.mean(), rel=1e-12)
    assert not everywhere["success"] and everywhere["lap_completed"]  # 40 px frames count
    far = _episode(np.r_[error[:30], np.full(90, TRACKING_SUCCESS_PX)], on_trajectory=on)
    far.truncated = True
    assert episode_metrics(run, far)["lap_completed"]
    assert not episode_metrics(run, far)["success"]  # "below" the bound: at it is no success
    off = episode_metrics(run, _episode(error, on_trajectory=np.zeros(120, bool), truncated=True))
    assert off == {
        "success": False,
        "failed": None,
        "final_true_error_px": 3.0,
        "lap_completed": True,
    }  # no lap frames: nothing to measure
    row = summarize(run, [_episode(error, on_trajectory=on, truncated=True), lost])
    assert row["success_rate"] == 0.5 and row["per_seed"]["lap_completed"] == [True, False]
    assert "lap_completed" not in summarize(ALIGN, [_episode(error)])["per_seed"]


def test_probing_time_is_the_leading_frames_without_an_estimate() -> None:
    error = np.linspace(50.0, 0.1, 120)
    jac = np.r_[np.full(12, np.nan), np.full(108, 0.1)]
    m = episode_metrics(ALIGN, _episode(error, t0=5.0, jacobian_error=jac))
    assert m["probing_time_s"] == pytest.approx(12 / FPS)  # from the episode's start
    never = episode_metrics(ALIGN, _episode(error, jacobian_error=np.full(120, np.nan)))
    assert never["probing_time_s"] == pytest.approx(119 / FPS)  # the whole episode
    empty = episode_metrics(ALIGN, _episode(error, jacobian_error=np.zeros(0)))
    assert empty["probing_time_s"] is None  # an agent without an estimate


def test_metres_per_pixel_is_the_median_over_the_frames_that_have_both() -> None:
    """The scale of the metric values: the median of error_m / error_px over the frames with a
    finite error_m and a non-zero error_px (a zoom change halves it for the last 20 frames)."""
    error = np.r_[np.full(40, 3.0), np.full(80, 0.5)]
    ep = _episode(error)
    ep.error_m[40:] *= 0.5  # after the zoom change: half the metres per pixel
    ep.error_m[:5] = np.inf
    ep.true_error_px[-3:] = ep.error_m[-3:] = 0.0  # on the goal: 0 m / 0 px
    m = episode_metrics(ALIGN, ep)
    assert m["accuracy_m"] == pytest.approx(m["accuracy_px"] * M_PER_PX / 2, rel=1e-9)
    ep.error_m[:] = np.nan  # no frame has both: no metric values, and no warning
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(episode_metrics(ALIGN, ep)["accuracy_m"])


def test_failed_and_empty_episodes_are_failures() -> None:
    failed = episode_metrics(ALIGN, _episode(np.ones(10), failed="RuntimeError: boom"))
    assert failed == {"success": False, "failed": "RuntimeError: boom"}
    assert episode_metrics(ALIGN, _episode(np.ones(1))) == {"success": False, "failed": "no steps"}
    two = episode_metrics(ALIGN, _episode(np.array([2.0, 0.5])))  # the shortest measured
    assert two["success"] and two["accuracy_px"] == pytest.approx(1.25)
    slow = episode_metrics(ALIGN, _episode(np.array([2.0, 0.5, 0.7]), fps=1.0))
    assert slow["accuracy_px"] == 0.7  # at 1 frame per second, the last second is one frame
    lost = episode_metrics(ALIGN, _episode(np.r_[np.ones(40), np.inf]))
    assert not lost["success"] and lost["final_true_error_px"] == np.inf


def test_a_row_aggregates_its_seeds() -> None:
    """A row: success rate, mean accuracy and precision, median settling and probing time,
    median and 95th percentile of the final error, per-seed values in seed order, the failed
    episodes' errors, the thesis's entry."""
    t = np.arange(150) / FPS
    episodes, settles, finals = [], [], []
    jac = np.r_[np.full(6, np.nan), np.full(144, 0.1)]
    for seed, tau in enumerate((0.3, 0.4, 0.5)):
        error = 50.0 * np.exp(-t / tau)
        if seed == 2:
            error = np.r_[error[:120], np.full(30, 2.0)]  # never settles, fails
        episodes.append(_episode(error, seed=10 + seed, jacobian_error=jac * (seed + 1)))
        settles.append(np.ceil(tau * np.log(1 / 0.03) * FPS) / FPS if seed < 2 else None)
        finals.append(float(error[-1]))
    episodes.append(_episode(np.ones(150), seed=13, failed="RuntimeError: boom"))
    row = summarize(POSITION, episodes)
    per = [episode_metrics(POSITION, ep) for ep in episodes[:3]]
    assert row["seeds"] == [10, 11, 12, 13]
    assert row["success_rate"] == pytest.approx(2 / 4)
    assert row["per_seed"]["success"] == [True, True, False, False]
    assert row["per_seed"]["final_true_error_px"] == [*finals, None]
    assert row["per_seed"]["settling_time_s"][2:] == [None, None]
    np.testing.assert_allclose(row["per_seed"]["settling_time_s"][:2], settles[:2], atol=1e-9)
    assert row["settling_time_s"] == pytest.approx(np.mean(settles[:2]), abs=1e-9)  # median
    for field in ("accuracy_px", "precision_px"):
        assert row[field] == pytest.approx(np.mean([p[field] for p in per]))
        assert row[field.replace("px", "m")] == pytest.approx(row[field] * M_PER_PX, rel=1e-9)
    assert row["final_true_error_px"] == pytest.approx(np.median(finals))
    assert row["final_true_error_p95_px"] == pytest.approx(np.percentile(finals, 95))
    assert row["final_true_error_m"] == pytest.approx(np.median(finals) * M_PER_PX)
    assert row["probing_time_s"] == pytest.approx(6 / FPS)
    assert row["failures"] == ["RuntimeError: boom"]
    assert row["thesis"] == thesis_entry("micro-position", "rls-gauss-newton", 1.0)
    assert row["thesis"]["source"] == "thesis Table 5.3"
    other = Run("micro-position", "x", {}, "rls-gauss-newton", "position", "noise 2 px", 1.0)
    assert summarize(other, episodes)["thesis"] is None  # only the default condition
    align = summarize(ALIGN, episodes)
    assert align["settling_time_s"] is None  # no settling time for alignment rows


def test_a_row_names_its_run_and_survives_no_episodes() -> None:
    """A row carries its run's identity, its env kwargs as JSON lists; without episodes (or
    with only failed ones) its numbers are None and its success rate 0."""
    run = Run(
        "zoom-change",
        "uvs_gym/MicroPosition-v0",
        {"zoom": 1.0, "zoom_schedule": ((1.0, 4.0),), "camera_bump": (2.0, 0.01)},
        "rls-optimal",
        "position",
        condition="default",
        reference="square",
    )
    for episodes in ([], [_episode(np.ones(10), failed="boom")]):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # no mean or percentile of nothing
            row = summarize(run, episodes)
        assert (row["task"], row["env_id"], row["agent"]) == (
            "zoom-change",
            "uvs_gym/MicroPosition-v0",
            "rls-optimal",
        )
        assert (row["condition"], row["reference"]) == ("default", "square")
        assert row["env_kwargs"] == {
            "zoom": 1.0,
            "zoom_schedule": [[1.0, 4.0]],
            "camera_bump": [2.0, 0.01],
        }
        assert row["success_rate"] == 0.0
        for field in ("accuracy_px", "precision_m", "settling_time_s", "final_true_error_p95_px"):
            assert row[field] is None, field
