"""Jacobian estimators on synthetic systems (thesis eq. 3.47, 3.50, 3.54-3.55; Qian & Su)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from agents import BroydenEstimator, KalmanEstimator, RLSEstimator, probe_jacobian
from agents.estimators import JacobianEstimator, condition_number, probe_covariance
from agents.probing import PROBE_SNR, Probe

M, N = 6, 3


def _estimators() -> list[JacobianEstimator]:
    return [
        RLSEstimator(forgetting=0.96, min_step=1e-9),
        BroydenEstimator(alpha=1.0, min_step=1e-9),
        KalmanEstimator(q=1.0, r=1e-4, min_step=1e-9),
    ]


def _spd(P: np.ndarray) -> bool:
    return bool(np.allclose(P, P.T, atol=0) and np.linalg.eigvalsh(P)[0] > 0)


def test_rls_equals_weighted_least_squares_in_closed_form() -> None:
    rng = np.random.default_rng(0)
    lam, p0 = 0.96, 2.0
    J0 = rng.normal(size=(M, N))
    est = RLSEstimator(forgetting=lam, p0=p0, min_step=1e-12)
    est.reset(J0)
    H, Y = [], []
    for k in range(1, 61):
        h = rng.normal(size=N)
        de, de_dt, dt = rng.normal(size=M), rng.normal(size=M), 0.03
        est.update(h, de, de_dt, dt)
        H.append(h)
        Y.append(de - de_dt * dt)  # Delta e - de/dt h_t (eq. 3.53)
        w = lam ** (k - 1 - np.arange(k))  # lambda^(k-i), eq. 3.51
        A = (np.array(H).T * w) @ np.array(H) + lam**k * np.eye(N) / p0
        B = (np.array(Y).T * w) @ np.array(H) + lam**k * J0 / p0
        J_closed = np.linalg.solve(A, B.T).T  # A symmetric: J = B A^-1
        np.testing.assert_allclose(est.J, J_closed, atol=1e-9, rtol=0)
        assert est.P is not None
        np.testing.assert_allclose(est.P, np.linalg.inv(A), rtol=1e-9, atol=1e-12)


def test_rls_started_from_a_probe_equals_a_batch_fit_of_probe_and_updates() -> None:
    """Started from a probe (``start``: J0 = DS DQ^+, P0 = (DQ^T DQ)^-1, eq. 3.55 with
    lambda = 1), RLS is the exponentially weighted least-squares fit of all the data, the
    probe's moves included (eq. 3.51): solved here as one weighted lstsq on the stacked rows,
    with P = (H^T W H)^-1 from the singular values of the weighted rows."""
    rng = np.random.default_rng(7)
    lam = 0.9
    J_true = rng.normal(size=(M, N))
    DQ = rng.normal(size=(N + 2, N))  # five probe moves
    DS = DQ @ J_true.T + 0.1 * rng.normal(size=(N + 2, M))
    est = RLSEstimator(forgetting=lam, min_step=1e-12)
    est.start(probe_jacobian(DQ, DS), probe_covariance(DQ, floor=0.0))
    H, Y = list(DQ), list(DS)
    for k in range(1, 41):
        h = rng.normal(size=N) * rng.uniform(0.1, 3.0)
        y = J_true @ h + rng.normal(size=M)  # noisy: no J fits every row
        est.update(h, y)
        H.append(h)
        Y.append(y)
        w = np.sqrt(lam ** np.r_[np.full(len(DQ), k), k - 1 - np.arange(k)])[:, None]
        J_batch = np.linalg.lstsq(w * np.array(H), w * np.array(Y), rcond=None)[0].T
        _, sv, Vt = np.linalg.svd(w * np.array(H), full_matrices=False)
        np.testing.assert_allclose(est.J, J_batch, rtol=1e-8, atol=1e-10)
        assert est.P is not None
        np.testing.assert_allclose(est.P, (Vt.T / sv**2) @ Vt, rtol=1e-8, atol=1e-12)


def test_broyden_satisfies_the_secant_equation_after_each_update() -> None:
    rng = np.random.default_rng(1)
    est = BroydenEstimator(alpha=1.0, min_step=1e-9)
    est.reset(rng.normal(size=(M, N)))
    for _ in range(30):
        h, de, de_dt, dt = rng.normal(size=N), rng.normal(size=M), rng.normal(size=M), 0.03
        J = est.update(h, de, de_dt, dt)
        np.testing.assert_allclose(J @ h + de_dt * dt, de, atol=1e-9)  # eq. 3.47


def test_broyden_relaxed_step_moves_a_fraction_of_the_way() -> None:
    rng = np.random.default_rng(2)
    J0 = rng.normal(size=(M, N))
    est = BroydenEstimator(alpha=0.5, min_step=1e-9)
    est.reset(J0)
    h, de = rng.normal(size=N), rng.normal(size=M)
    J = est.update(h, de)
    np.testing.assert_allclose(J @ h, 0.5 * (J0 @ h + de), atol=1e-9)


@pytest.mark.parametrize("index", range(3))
def test_converges_to_a_constant_jacobian_under_persistent_excitation(index: int) -> None:
    rng = np.random.default_rng(3)
    J_true = rng.normal(scale=300.0, size=(M, N))
    est = _estimators()[index]
    est.reset(J_true + rng.normal(scale=100.0, size=(M, N)))
    for _ in range(400):
        h = rng.normal(scale=0.01, size=N)
        est.update(h, J_true @ h + rng.normal(scale=0.01, size=M))
    rel = np.linalg.norm(est.J - J_true) / np.linalg.norm(J_true)
    assert rel < 0.02, rel


@pytest.mark.parametrize("index", range(3))
def test_tracks_a_slowly_changing_jacobian(index: int) -> None:
    rng = np.random.default_rng(4)
    Ja, Jb = rng.normal(scale=300.0, size=(M, N)), rng.normal(scale=100.0, size=(M, N))
    est = _estimators()[index]
    est.reset(Ja)
    errors = []
    for k in range(1000):
        J_true = Ja + np.sin(k / 150.0) * Jb  # changes by ~0.7 px/rad per step
        h = rng.normal(scale=0.01, size=N)
        est.update(h, J_true @ h + rng.normal(scale=0.01, size=M))
        errors.append(np.linalg.norm(est.J - J_true) / np.linalg.norm(J_true))
    drift = np.linalg.norm(Jb) / np.linalg.norm(Ja)  # the change a frozen estimate would miss
    assert max(errors[200:]) < 0.3 * drift, (max(errors[200:]), drift)


@pytest.mark.parametrize("index", range(3))
def test_zero_motion_holds_the_estimate(index: int) -> None:
    rng = np.random.default_rng(5)
    est = _estimators()[index]
    J0 = rng.normal(size=(M, N))
    est.reset(J0)
    for _ in range(200):
        est.update(np.zeros(N), rng.normal(size=M))  # no motion, pixel noise only
    np.testing.assert_array_equal(est.J, J0)
    assert est.n_updates == 0
    if est.P is not None:
        assert _spd(est.P)


@pytest.mark.parametrize("index", range(3))
@pytest.mark.parametrize("scale", [1e-8, 1e8, 1e150])
def test_noise_and_huge_motion_keep_everything_finite(index: int, scale: float) -> None:
    rng = np.random.default_rng(6)
    est = _estimators()[index]
    est.min_step = 1e-300
    est.reset(rng.normal(scale=100.0, size=(M, N)))
    for _ in range(300):
        est.update(rng.normal(scale=scale, size=N), rng.normal(scale=scale, size=M))
        assert np.all(np.isfinite(est.J))
        assert condition_number(est.J) <= est.max_cond
        if est.P is not None:
            assert np.all(np.isfinite(est.P)) and _spd(est.P)
            assert np.linalg.eigvalsh(est.P)[-1] <= 1e3 * est.p0 * (1 + 1e-9)  # p_max


def test_no_excitation_does_not_wind_up_the_covariance() -> None:
    est = RLSEstimator(forgetting=0.96, p0=1.0, min_step=1e-6)
    est.reset(np.ones((M, N)) + np.eye(M, N))
    rng = np.random.default_rng(7)
    for _ in range(2000):  # one axis excited, two never: P grows 1/lambda per step there
        est.update(np.array([rng.normal(), 0.0, 0.0]), rng.normal(size=M))
    assert est.P is not None and _spd(est.P)
    assert np.linalg.eigvalsh(est.P)[-1] <= 1e3 * (1 + 1e-9)


def test_small_steps_accumulate_into_one_secant() -> None:
    rng = np.random.default_rng(8)
    J_true = rng.normal(size=(M, N))
    est = BroydenEstimator(min_step=1.0)
    est.reset(np.zeros((M, N)) + np.eye(M, N))
    h = np.array([0.3, 0.0, 0.0])
    for _ in range(3):  # 0.3, 0.6, 0.9 < 1: held
        est.update(h, J_true @ h)
    assert est.n_updates == 0
    est.update(h, J_true @ h)  # 1.2 >= 1: one update over the whole secant
    assert est.n_updates == 1
    np.testing.assert_allclose(est.J @ (4 * h), J_true @ (4 * h), atol=1e-12)


@pytest.mark.parametrize("index", range(3))
def test_ill_conditioned_update_falls_back_to_the_last_good_estimate(index: int) -> None:
    est = _estimators()[index]
    J0 = np.eye(M, N)
    est.reset(J0)
    P_before = est.P
    h = np.array([1.0, 0.0, 0.0])
    for _ in range(5):  # claims the first axis moves nothing: J would lose rank
        est.update(h, np.zeros(M))
    J = est.J
    assert np.all(np.isfinite(J)) and condition_number(J) <= est.max_cond
    if index == 1:  # Broyden's exact step zeroes the column: rejected, J0 kept
        np.testing.assert_array_equal(J, J0)
        assert est.n_rejected == 5
    if P_before is not None and est.n_rejected:
        assert est.P is not None and _spd(est.P)


def test_bad_arguments_raise() -> None:
    est = RLSEstimator()
    with pytest.raises(RuntimeError):
        est.update(np.ones(N), np.ones(M))
    with pytest.raises(ValueError):
        est.reset(np.full((M, N), np.nan))
    est.reset(np.eye(M, N))
    with pytest.raises(ValueError):
        est.update(np.array([np.nan, 0, 0]), np.ones(M))
    with pytest.raises(ValueError):
        est.update(np.ones(N + 1), np.ones(M))
    with pytest.raises(ValueError):
        est.update(np.ones(N), np.ones(M), de_dt=np.ones(M))  # no dt
    with pytest.raises(ValueError):
        est.reset(np.eye(M, N), P0=-np.eye(N))
    for bad in (
        lambda: RLSEstimator(forgetting=1.5),
        lambda: BroydenEstimator(alpha=0.0),
        lambda: KalmanEstimator(r=-1.0),
        lambda: RLSEstimator(min_step=float("nan")),
    ):
        with pytest.raises(ValueError):
            bad()


def test_probe_jacobian_recovers_the_columns() -> None:
    rng = np.random.default_rng(9)
    J = rng.normal(size=(M, N))
    dq = np.diag([0.01, 0.02, 0.04]) + 1e-4 * rng.normal(size=(N, N))  # a little cross motion
    np.testing.assert_allclose(probe_jacobian(dq, dq @ J.T), J, atol=1e-9)
    P0 = probe_covariance(dq)
    assert _spd(P0)
    np.testing.assert_allclose(P0, np.linalg.inv(dq.T @ dq), rtol=1e-6)
    with pytest.raises(ValueError):
        probe_jacobian(dq, np.ones((N + 1, M)))


@pytest.mark.parametrize("told", [1, 0])
def test_probe_schedule_moves_each_axis_in_turn_on_a_lagged_plant(told: int) -> None:
    """A linear plant whose camera lags one frame: the probe reads J exactly, told the lag
    (on its schedule) or told none (it measures the lag, and its last read waits one frame
    more for the last move, agents.latency)."""
    rng = np.random.default_rng(10)
    J, T = rng.normal(scale=300.0, size=(M, N)), 1 / 30
    speed = np.array([0.1, 0.2, 0.6])
    probe = Probe(speed, delay=told)
    q, seen = np.zeros(N), [np.zeros(M)]
    commands = []
    while (u := probe.step(q, seen[0])) is not None:
        commands.append(u)
        q = q + u * T
        seen = [seen[-1], J @ q]  # one frame of latency
        seen = seen[-2:]
    still = probe.delay + probe.still_frames  # held still first, to measure the noise
    later = 1 - told  # the last read waits for the frame of latency it was not told
    assert len(commands) == still + N * (probe.move_frames + probe.settle_frames) + later
    assert probe.measured == 1
    assert not np.any(commands[:still])
    assert probe.noise_px < 1e-9  # a noise-free plant (told 0: the fit's residual, rounding only)
    moving = np.array([np.flatnonzero(c) for c in commands if np.any(c)]).ravel()
    np.testing.assert_array_equal(moving, np.repeat(np.arange(N), probe.move_frames))
    J0, P0 = probe.result()
    np.testing.assert_allclose(J0, J, rtol=1e-9, atol=1e-9)
    assert _spd(P0)


@pytest.mark.parametrize("sigma", [0.2, 2.0])
def test_probe_measures_the_noise_and_moves_well_above_it(sigma: float) -> None:
    """Still frames give sigma; a probe move too small for it is repeated faster, so every
    column of J0 moves the features PROBE_SNR times the noise of a difference."""
    rng = np.random.default_rng(11)
    J, T = rng.normal(scale=300.0, size=(M, N)), 1 / 30
    probe = Probe(np.full(N, 0.01), target_px=1.0, max_speed=np.full(N, 10.0), delay=1)
    q, line = np.zeros(N), [J @ np.zeros(N)] * 2
    while (u := probe.step(q, line[0] + rng.normal(0, sigma, M))) is not None:
        q = q + u * T
        line = [line[1], J @ q]
    assert probe.noise_px == pytest.approx(sigma, rel=0.35)
    needed = PROBE_SNR * sigma * np.sqrt(2 * M)
    assert probe.needed_px == pytest.approx(max(1.0, PROBE_SNR * probe.noise_px * np.sqrt(2 * M)))
    moved = np.linalg.norm(np.array(probe.ds), axis=1)
    assert np.all(moved > 0.6 * needed), (moved, needed)
    J0, _ = probe.result()
    assert np.linalg.norm(J0 - J) / np.linalg.norm(J) < 0.35


def test_kalman_equals_the_full_filter_on_vec_j() -> None:
    """Kalman on x = vec(J) (row-major) with C = I_m (x) h^T, Q = q I, R = r I: the full
    m n x m n filter, run here with Kronecker products, gives the same J and the block
    covariance I_m (x) P."""
    rng = np.random.default_rng(11)
    q, r = 0.3, 0.05
    J0 = rng.normal(size=(M, N))
    est = KalmanEstimator(q=q, r=r, p0=2.0, min_step=1e-12)
    est.reset(J0)
    x, S = J0.ravel(), 2.0 * np.eye(M * N)
    for _ in range(30):
        h, y = rng.normal(size=N), rng.normal(size=M)
        est.update(h, y)
        C = np.kron(np.eye(M), h[None, :])
        S = S + q * np.eye(M * N)
        K = S @ C.T @ np.linalg.inv(C @ S @ C.T + r * np.eye(M))
        x = x + K @ (y - C @ x)
        S = (np.eye(M * N) - K @ C) @ S
        np.testing.assert_allclose(est.J, x.reshape(M, N), rtol=1e-9, atol=1e-12)
        assert est.P is not None
        np.testing.assert_allclose(np.kron(np.eye(M), est.P), S, rtol=1e-9, atol=1e-12)


def test_kalman_is_matched_to_the_probe_and_the_noise_unless_given() -> None:
    """Defaults: q = 1, r = 0.08 px^2, P0 = 1e4 I. After probing: r = 2 sigma^2 from the
    measured noise, q = (1 % of rms(J0))^2, P0 = r (DQ^T DQ)^-1; a given q or r is kept, and
    ``p_max`` bounds the covariance."""
    J0 = np.arange(1.0, M * N + 1).reshape(M, N)
    default = KalmanEstimator()
    assert (default.q, default.r) == (1.0, 0.08)
    default.reset(J0)
    np.testing.assert_array_equal(default.P, 1e4 * np.eye(N))
    cov = probe_covariance(np.diag([2.0, 3.0, 4.0]))
    matched = KalmanEstimator()
    matched.match_noise(0.0)  # no noise measured: r unchanged
    assert matched.r == 0.08
    matched.match_noise(0.3)
    matched.start(J0, cov)
    assert matched.r == pytest.approx(2 * 0.3**2)
    assert matched.q == pytest.approx((0.01 * np.sqrt(np.mean(J0**2))) ** 2)
    np.testing.assert_allclose(matched.P, matched.r * cov, rtol=1e-12)
    given = KalmanEstimator(q=2.0, r=0.5)
    given.match_noise(0.3)
    given.start(J0, None)
    assert (given.q, given.r) == (2.0, 0.5)
    np.testing.assert_array_equal(given.P, 1e4 * np.eye(N))
    bounded = KalmanEstimator(p_max=5.0)
    bounded.reset(J0)
    assert np.linalg.eigvalsh(bounded.P)[-1] == pytest.approx(5.0)


def test_broyden_step_is_relaxed_by_its_signal_to_noise_ratio() -> None:
    """After ``match_noise(sigma)``: alpha_k = alpha ||J h||^2 / (||J h||^2 + 20 n^2), n^2 =
    2 m sigma^2 the noise of a feature difference; without noise the step is eq. 3.50."""
    rng = np.random.default_rng(12)
    J0, h, y = rng.normal(size=(M, N)), rng.normal(size=N), rng.normal(size=M)
    full = J0 + np.outer(y - J0 @ h, h) / (h @ h)  # eq. 3.50
    for sigma in (0.0, 0.7):
        est = BroydenEstimator(alpha=0.8, min_step=1e-12)
        est.match_noise(sigma)
        est.reset(J0)
        motion = float(np.sum((J0 @ h) ** 2))
        alpha = 0.8 * motion / (motion + 20 * 2 * M * sigma**2)
        np.testing.assert_allclose(est.update(h, y), J0 + alpha * (full - J0), rtol=1e-12)
        assert est.P is None
    with pytest.raises(ValueError, match="alpha"):
        BroydenEstimator(alpha=1.5)


def test_restart_keeps_j_and_resets_the_covariance_and_the_pending_step() -> None:
    """A sensor jump: J is kept, P goes back to P0 and a step too small to use is dropped."""
    for est in (RLSEstimator(min_step=1.0), KalmanEstimator(q=1.0, r=1.0, min_step=1.0)):
        with pytest.raises(RuntimeError):
            est.restart()
        J0 = np.eye(M, N)
        est.start(J0, np.eye(N))
        P0 = est.P
        est.update(np.array([2.0, 0.0, 0.0]), np.ones(M))  # an update: J, P move
        est.update(np.array([0.0, 0.5, 0.0]), 5 * np.ones(M))  # too small: pending
        J = est.J
        est.restart()
        np.testing.assert_array_equal(est.J, J)
        np.testing.assert_array_equal(est.P, P0)
        est.update(np.array([0.0, 0.6, 0.0]), np.zeros(M))  # 0.6 < 1: the 0.5 is gone
        assert est.n_updates == 1
    broyden = BroydenEstimator()
    broyden.start(np.eye(M, N), np.eye(N))  # Broyden has no covariance
    assert broyden.P is None
    broyden.restart()
    np.testing.assert_array_equal(broyden.J, np.eye(M, N))


def test_probe_covariance_of_an_axis_that_did_not_move_is_finite_and_huge() -> None:
    """An axis the probe never moved: DQ^T DQ is singular; the floor (1e-12 x trace) keeps P
    positive definite, its eigenvalue along that axis 1 / (1e-12 trace), on any scale."""
    for scale in (1.0, 1e-5):  # radians on the arm, metres on the stage
        dq = scale * np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [1.0, 1.0, 0.0]])
        P = probe_covariance(dq)
        assert _spd(P)
        trace = float(np.trace(dq.T @ dq))
        assert np.linalg.eigvalsh(P)[-1] == pytest.approx(1 / (1e-12 * trace), rel=1e-6)


def test_estimator_errors_name_the_argument() -> None:
    bad = np.array([[1.0, np.nan]])
    for call, name in (
        (lambda: probe_jacobian(bad, np.ones((1, 2))), "dq"),
        (lambda: probe_jacobian(np.ones((1, 2)), bad), "ds"),
        (lambda: probe_covariance(bad), "dq"),
        (lambda: KalmanEstimator(q=-1.0), "q"),
        (lambda: KalmanEstimator(r=0.0), "r"),
        (lambda: KalmanEstimator(p0=0.0), "p0"),
        (lambda: KalmanEstimator().start(bad, None), "J0"),
    ):
        with pytest.raises(ValueError, match=f"^{name} must"):
            call()
    for dq, ds in ((np.ones(3), np.ones((3, 2))), (np.ones((3, 2)), np.ones(3))):
        with pytest.raises(ValueError, match="same k"):
            probe_jacobian(dq, ds)


def test_rls_defaults_bounds_and_forgetting_range() -> None:
    """P0 = p0 I with p0 = 1e4 by default; the covariance is capped at 1e3 x the largest
    eigenvalue of P0 (or ``p_max``) when the data excite one axis only; forgetting in (0, 1]."""
    est = RLSEstimator()
    est.reset(np.eye(M, N))
    np.testing.assert_array_equal(est.P, 1e4 * np.eye(N))
    for p_max, cap in ((None, 1e3 * 4.0), (50.0, 50.0)):
        est = RLSEstimator(forgetting=0.5, p_max=p_max, min_step=1e-12)
        est.reset(np.eye(M, N), np.diag([1.0, 2.0, 4.0]))
        for _ in range(30):  # only the first axis moves: P winds up along the others
            est.update(np.array([1.0, 0.0, 0.0]), np.ones(M))
        assert np.linalg.eigvalsh(est.P)[-1] == pytest.approx(cap)
    RLSEstimator(forgetting=1.0)  # no forgetting: allowed
    for bad in (0.0, 1.01):
        with pytest.raises(ValueError, match="forgetting"):
            RLSEstimator(forgetting=bad)
    with pytest.raises(ValueError, match=r"^p0 must"):
        RLSEstimator(p0=0.0)


def test_condition_number_is_the_ratio_of_the_extreme_singular_values() -> None:
    J = np.zeros((M, N))
    J[:N, :N] = np.diag([2.0, 10.0, 0.5])
    assert condition_number(J) == pytest.approx(20.0)
    J[2, 2] = 0.0  # rank-deficient: inf, without dividing by zero
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert condition_number(J) == np.inf
        assert condition_number(np.zeros((M, N))) == np.inf


def test_update_checks_its_inputs_counts_and_guards_exactly() -> None:
    """Wrong shapes or values raise naming the argument; ``n_updates`` counts the accepted
    updates; a step of exactly ``min_step`` is used; a J of condition exactly ``max_cond`` is
    kept; an overflowing update is refused without a warning; after an accumulated secant
    the next step stands on its own."""
    est = BroydenEstimator(min_step=1.0, max_cond=10.0)
    est.reset(np.eye(M, N))
    for args, name in (
        ((np.ones(N + 1), np.ones(M)), "dq"),
        ((np.ones(N), np.ones(M + 1)), "de"),
        ((np.ones(N), np.ones(M), np.ones(M + 1), 0.1), "de_dt"),
        ((np.ones(N), np.ones(M), np.ones(M), 0.0), "dt"),
    ):
        with pytest.raises(ValueError, match=f"^{name} must"):
            est.update(*args)
    with pytest.raises(ValueError, match=r"^J0 must"):
        est.reset(np.full((M, N), np.nan))
    h = np.array([1.0, 0.0, 0.0])  # exactly min_step
    J = est.update(h, 10.0 * np.eye(M, N)[:, 0])  # J becomes diag(10, 1, 1): condition 10
    assert est.n_updates == 1 and condition_number(J) == 10.0
    e2 = np.eye(M, N)[:, 1]
    est.update(np.array([0.0, 0.5, 0.0]), 0.5 * e2)  # pending
    est.update(np.array([0.0, 0.6, 0.0]), 0.6 * e2)  # 1.1: one update over both
    est.update(np.array([0.0, 0.0, 2.0]), 2.0 * np.eye(M, N)[:, 2])  # its own step only
    assert est.n_updates == 3
    np.testing.assert_allclose(est.J @ [0.0, 0.0, 2.0], 2.0 * np.eye(M, N)[:, 2])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est.update(np.array([1e10, 0.0, 0.0]), np.full(M, 1.7e308))  # overflows: refused
    assert est.n_rejected == 1 and est.n_updates == 3


def test_reset_checks_j0_and_p0_and_starts_clean() -> None:
    """Before ``reset`` there is no covariance and no count; J0 must be a non-empty matrix
    (1 x 1 is one), P0 an n x n positive definite matrix (one eigenvalue <= 0 is refused);
    integer input is taken as float; guard thresholds must be > 0, named in the error."""
    est = RLSEstimator()
    assert est.P is None and est.n_updates == 0 and est.n_rejected == 0
    est.reset(np.eye(M, N, dtype=int))
    assert est.J.dtype == np.float64
    est.reset(np.ones((1, 1)))
    for J0 in (np.ones(N), np.zeros((0, N))):
        with pytest.raises(ValueError, match="J0"):
            est.reset(J0)
    for P0, match in (
        (np.eye(N + 1), r"^P0 must have shape"),
        (np.diag([-1.0, 1.0, 1.0]), "positive definite"),
        (np.diag([0.0, 1.0, 1.0]), "positive definite"),
    ):
        with pytest.raises(ValueError, match=match):
            est.reset(np.eye(M, N), P0)
    for name in ("min_step", "max_cond", "p_max"):
        with pytest.raises(ValueError, match=f"^{name} must"):
            RLSEstimator(**{name: 0.0})
