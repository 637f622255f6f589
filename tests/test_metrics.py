"""Tests of the thesis's performance metrics (uvs_gym.metrics)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.typing import ArrayLike

from uvs_gym.metrics import TRACKING_SUCCESS_PX, accuracy_precision, settling_time, tracking_success

TAU = 0.4
TS = TAU * math.log(1 / 0.03)  # 3 % settling time of 1 - exp(-t / tau)


def test_accuracy_precision_of_norms() -> None:
    assert accuracy_precision([[3.0, 4.0], [0.0, 0.0]]) == pytest.approx((2.5, 2.5))
    assert accuracy_precision([3.0, 4.0]) == pytest.approx((3.5, 0.5))
    assert accuracy_precision([-3.0, 3.0]) == pytest.approx((3.0, 0.0))  # norms of scalars
    assert accuracy_precision([0.0, 2.0]) == pytest.approx((1.0, 1.0))  # population std
    acc, prec = accuracy_precision(np.tile([1.0, -2.0, 2.0], (50, 1)))
    assert acc == pytest.approx(3.0)
    assert prec == pytest.approx(0.0, abs=1e-12)
    assert isinstance(acc, float) and isinstance(prec, float)


@pytest.mark.parametrize(
    "bad", [[], np.zeros((0, 2)), [1.0, np.nan], [[np.inf, 0.0]], np.ones((2, 2, 2))]
)
def test_accuracy_precision_bad_inputs(bad: ArrayLike) -> None:
    with pytest.raises(ValueError):
        accuracy_precision(bad)


def test_first_order_step_settles_at_tau_ln_33() -> None:
    dt = 1e-3
    t = np.arange(0.0, 10 * TAU, dt)
    y = 1.0 - np.exp(-t / TAU)
    ts = settling_time(t, y, final=1.0)
    assert ts is not None and abs(ts - TS) <= dt
    ts_default = settling_time(
        np.arange(0.0, 25 * TAU, dt), 1.0 - np.exp(-np.arange(0.0, 25 * TAU, dt) / TAU)
    )
    assert ts_default is not None and abs(ts_default - TS) <= dt
    # absolute time, any step size and sign, and vector responses (norms of differences)
    assert settling_time(t + 100.0, 5.0 - 70.8 * y, final=5.0 - 70.8) == pytest.approx(100.0 + ts)
    yv = np.array([3.0, -1.0]) + np.outer(y, [50.0, 50.0])
    assert settling_time(t, yv, final=[53.0, 49.0]) == pytest.approx(ts)


def test_wider_band_settles_earlier() -> None:
    t = np.arange(0.0, 10 * TAU, 1e-3)
    y = 1.0 - np.exp(-t / TAU)
    ts = settling_time(t, y, band=0.05, final=1.0)
    assert ts is not None and abs(ts - TAU * math.log(20.0)) <= 1e-3


def test_late_excursion_settles_late_and_unsettled_is_none() -> None:
    t = np.arange(500) * 0.01
    y = 1.0 - np.exp(-t / TAU)
    y[300:320] += 0.1  # leaves the 3 % band between 3.0 and 3.2 s
    ts = settling_time(t, y, final=1.0)
    assert ts == t[320]
    assert settling_time(t, y, final=1.2) is None  # ends outside the band around 1.2
    z = y.copy()
    z[-1] = 0.5
    assert settling_time(t, z, final=1.0) is None
    assert settling_time(t, z) == pytest.approx(t[-1])  # final = y[-1]: only the last sample


def test_settling_time_bad_inputs() -> None:
    t = np.linspace(0.0, 1.0, 11)
    y = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ValueError, match="increasing"):
        settling_time(t[::-1], y)
    with pytest.raises(ValueError, match="increasing"):
        settling_time(np.r_[t[:5], t[4:10]], y)
    with pytest.raises(ValueError, match="y must"):
        settling_time(t, y[:-1])
    with pytest.raises(ValueError, match="y must"):
        settling_time(t, np.ones((11, 2, 2)))
    with pytest.raises(ValueError, match="t must"):
        settling_time(np.ones((11, 1)), y)
    for band in (0.0, 1.0, -0.1, math.nan):
        with pytest.raises(ValueError, match="band"):
            settling_time(t, y, band=band)
    with pytest.raises(ValueError, match="final"):
        settling_time(t, y, final=[1.0, 1.0])
    with pytest.raises(ValueError, match="finite"):
        settling_time(t, np.r_[y[:-1], np.nan])
    with pytest.raises(ValueError, match="step"):
        settling_time(t, np.ones(11))


def test_settling_is_the_sample_after_the_last_one_outside_the_band() -> None:
    """Within the band means |y - final| <= band x step: a sample exactly on its edge is in
    (0.25 of a unit step, exact in floating point); a response in the band from its second
    sample settles there; a single sample never settles."""
    t = np.array([0.0, 1.0, 2.0, 3.0])
    assert settling_time(t, [0.0, 0.75, 1.0, 1.0], band=0.25) == 1.0  # on the edge: in
    assert settling_time(t, [0.0, 0.74, 1.0, 1.0], band=0.25) == 2.0  # just outside
    assert settling_time(t, [0.0, 1.0, 1.0, 1.0]) == 1.0
    assert settling_time([0.0], [1.0], final=0.0) is None
    with pytest.raises(ValueError, match="t must"):
        settling_time([], [])


def test_metrics_compute_in_double_precision() -> None:
    """float32 errors are cast to float64 first: the same numbers as their float64 copy."""
    errors = np.random.default_rng(0).uniform(0.0, 10.0, (1000, 2)).astype(np.float32)
    assert accuracy_precision(errors) == accuracy_precision(errors.astype(np.float64))
    # a float32 response whose middle sample is just outside the 3 % band in float64 (in it,
    # were its deviation computed in float32)
    y = np.array(
        [[0.4686945378780365, -8.22128677368164], [9.56859016418457, 1.034793734550476]]
        + [[9.638854026794434, 1.4279119968414307]],
        np.float32,
    )
    assert settling_time([0.0, 1.0, 2.0], y) == 2.0


def test_errors_name_the_argument() -> None:
    with pytest.raises(ValueError, match=r"^errors must be finite"):
        accuracy_precision([1.0, np.inf])
    with np.errstate(over="ignore"), pytest.raises(ValueError, match=r"^y - final must be finite"):
        settling_time([0.0, 1.0], [-1e308, 0.0], final=1e308)  # overflows to inf


def test_tracking_success_is_a_completed_lap_tracked_within_the_bound() -> None:
    lap = np.r_[np.full(10, 50.0), np.full(40, 2.0)]  # the approach, then the lap
    on = np.r_[np.zeros(10, bool), np.ones(40, bool)]
    assert tracking_success(lap, on, completed=True)
    assert not tracking_success(lap, on, completed=False)  # lost or cut short
    assert not tracking_success(lap, None, completed=True)  # every frame: 11.6 px
    assert tracking_success(lap, None, completed=True, bound_px=12.0)
    assert not tracking_success(np.r_[lap[:-1], np.inf], on, completed=True)  # lost on the lap
    assert not tracking_success(lap, np.zeros(50, bool), completed=True)  # no lap frames
    assert TRACKING_SUCCESS_PX == 10.0


@pytest.mark.parametrize(
    ("errors", "on_path", "bound", "match"),
    [
        ([], None, 10.0, "errors_px"),
        ([[1.0, 2.0]], None, 10.0, "errors_px"),
        ([1.0, 2.0], [True], 10.0, "on_path"),
        ([1.0, 2.0], None, 0.0, "bound_px"),
        ([1.0, 2.0], None, np.nan, "bound_px"),
    ],
)
def test_tracking_success_rejects_bad_input(
    errors: ArrayLike, on_path: ArrayLike | None, bound: float, match: str
) -> None:
    with pytest.raises(ValueError, match=match):
        tracking_success(errors, on_path, True, bound)
