"""The plate model (agents.screw): its kinematics, its derivatives, the online fit and the agent."""

import gymnasium as gym
import numpy as np
import pytest

import agents
import uvs_gym  # noqa: F401 (registers the IDs)
from agents.factory import image_centre
from agents.runner import run_episode
from agents.screw import (
    FOCAL_RANGE,
    GOAL_APART_RAD,
    GOAL_PX,
    GOAL_RATIO,
    REFIT_FRAMES,
    REFIT_RATIO,
    PlateModel,
    ScrewEstimator,
    exp_twist,
    skew,
)


def _expm(A: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring a Taylor series (test reference)."""
    k = max(0, int(np.ceil(np.log2(max(np.linalg.norm(A), 1e-300)))) + 4)
    B = A / 2**k
    E, term = np.eye(len(A)), np.eye(len(A))
    for i in range(1, 30):
        term = term @ B / i
        E = E + term
    for _ in range(k):
        E = E @ E
    return E


@pytest.mark.parametrize("w", [[0.3, -0.5, 0.8], [0.0, 0.0, 0.0], [1e-3, 0.0, 2.0]])
def test_exp_twist_is_the_exponential_of_the_twist(w: list[float]) -> None:
    w_, v = np.array(w), np.array([0.1, 0.4, -0.2])
    theta = np.array([-2.0, 0.05, 1.3])
    R, t = exp_twist(w_, v, theta)
    for k, th in enumerate(theta):
        twist = np.zeros((4, 4))
        twist[:3, :3], twist[:3, 3] = skew(w_) * th, v * th
        g = _expm(twist)
        np.testing.assert_allclose(R[k], g[:3, :3], atol=1e-12)
        np.testing.assert_allclose(t[k], g[:3, 3], atol=1e-12)


def _plate() -> tuple[PlateModel, np.ndarray]:
    """A plate about 1 m in front of a camera of f = 800 px, tilted 10 deg, with 6 points,
    moved by an arm of 6 revolute joints (three positioning, a wrist at the plate): its J's
    singular values span 4.5-1600 px/rad, as the PA10's do."""
    model = PlateModel(6, 12)
    pts = np.array([[150, 100], [190, 105], [200, 140], [165, 150], [140, 130], [175, 120.0]])
    W = np.array([[0, 1, 0], [1, 0, 0], [1, 0, 0], [0, 1, 0], [1, 0, 0], [0, 0, 1.0]])
    anchors = np.array(
        [[0.3, 0, 1.8], [0, 0.3, 1.5], [0, -0.2, 1.3], [0, 0, 1.2], [0, 0, 1.05], [0, 0, 1.0]]
    )
    V = np.cross(anchors, W)  # a revolute joint through ``anchor``: v = -w x anchor
    p = model.pack(800.0, [165.0, 115.0], [0.15, -0.1, 1.0], W, V, pts.ravel())
    return model, p


def _probe(step: float = 0.01) -> np.ndarray:
    """Probe moves (40 x 6 joint offsets): after 5 still frames, each joint in turn out
    by ``step`` rad and held, 5 frames apart (``agents.probing`` moves one axis at a time)."""
    probe = np.zeros((40, 6))
    for i in range(6):
        probe[5 + 5 * i :, i] = step
    return probe


def test_the_analytic_derivative_matches_a_numeric_one() -> None:
    rng = np.random.default_rng(1)
    model, p = _plate()
    dq = rng.normal(0, 0.3, (7, 6))
    pred, A = model.predict_with_jacobian(p, dq)
    np.testing.assert_allclose(pred, model.predict(p, dq).ravel(), atol=1e-9)
    numeric = np.empty_like(A)
    for k in range(p.size):
        h = 1e-6 * max(1.0, abs(p[k]))
        q = p.copy()
        q[k] += h
        numeric[:, k] = (model.predict(q, dq).ravel() - pred) / h
    assert np.max(np.abs(A - numeric)) < 1e-4 * np.max(np.abs(numeric))


def test_the_linear_start_of_a_frontal_plate_is_its_true_screws() -> None:
    """Noise-free probe moves of the test plate made frontal (b = (0, 0, 1)) at its own f
    and c: the first guess (least squares on the first-order motion, eq. 3.7, 3.12) is
    every joint's screw (w, v) to 1 % of its norm. Its error is of first order in the step
    (the motion's second-order part): 40 % at the probe's 0.01 rad (the wrist's screws are
    weakly seen), 0.04 % at the 1e-5 rad here."""
    model, p = _plate()
    f, c, _, W, V, s_r = model.unpack(p)
    frontal = model.pack(f, c, [0.0, 0.0, 1.0], W, V, s_r)
    dq = _probe(1e-5)
    s = model.predict(frontal, dq)
    _, _, b, W0, V0, s0 = model.unpack(model.linear_start(f, c, dq, s, s[0]))
    np.testing.assert_array_equal(b, [0.0, 0.0, 1.0])
    np.testing.assert_array_equal(s0, s[0])
    screws, guess = np.hstack([W, V]), np.hstack([W0, V0])
    error = np.linalg.norm(guess - screws, axis=1) / np.linalg.norm(screws, axis=1)
    assert np.all(error < 0.01), error


def test_the_fit_recovers_the_camera_and_the_jacobian_from_noisy_levels() -> None:
    rng = np.random.default_rng(2)
    model, p = _plate()
    est = ScrewEstimator()
    n_probe = 40
    probe = _probe()
    path = probe[-1] + np.cumsum(rng.normal(0, 0.02, (160, 6)), axis=0)
    dq = np.vstack([probe, path])
    s = model.predict(p, dq) + rng.normal(0, 0.2, (len(dq), 12))
    for k in range(n_probe):
        est.observe(dq[k], s[k])
    est.match_noise(0.2)
    est.start(np.ones((12, 6)), None)
    for k in range(n_probe, len(dq)):
        est.observe(dq[k], s[k])
        est.update(dq[k] - dq[k - 1], s[k] - s[k - 1])
    J_true = model.jacobian(p, dq[-1])
    assert np.linalg.norm(est.J - J_true) < 0.02 * np.linalg.norm(J_true)
    fitted = est.params
    assert fitted is not None and abs(np.exp(fitted[0]) - 800.0) < 40.0


def test_restart_keeps_only_the_last_frame_and_bad_input_is_refused() -> None:
    est = ScrewEstimator()
    for k in range(3):
        est.observe(np.zeros(6) + k, np.arange(12.0))
    est.reset(np.ones((12, 6)))
    est.restart()
    assert len(est._q) == 1 and est._q[0][0] == 2
    with pytest.raises(ValueError, match="q"):
        est.observe(np.full(6, np.nan), np.arange(12.0))
    with pytest.raises(ValueError, match="sizes"):
        est.observe(np.zeros(5), np.arange(12.0))
    with pytest.raises(ValueError, match="planar_points"):
        est.transport(np.eye(12))
    with pytest.raises(ValueError, match="3 points"):
        PlateModel(6, 4)
    for bad in (
        {"max_frames": 10},
        {"max_iterations": 0},
        {"tolerance": -1.0},
        {"focal_guesses": ()},
    ):
        with pytest.raises(ValueError):
            ScrewEstimator(**bad)


def test_the_screw_agent_aligns_the_six_dof_plate_where_rls_takes_the_mirror() -> None:
    env = gym.make("uvs_gym/PA10ShapeAlign6D-v0", terminate_on_success=False, max_episode_steps=600)
    screw = run_episode(env, agents.make("screw-gauss-newton", env), 335)
    rls = run_episode(env, agents.make("rls-gauss-newton", env), 335)
    assert screw.failed is None and screw.true_error_px[-1] < 0.5
    assert rls.true_error_px[-1] > 1.0


def _fitted(
    max_cond: float = 2e3, path: int = 60
) -> tuple[ScrewEstimator, PlateModel, np.ndarray, np.ndarray]:
    """An estimator fed a probe and ``path`` frames of the test plate (0.2 px noise); past
    100 its followed starts are done."""
    rng = np.random.default_rng(3)
    model, p = _plate()
    probe = _probe()
    dq = np.vstack([probe, probe[-1] + np.cumsum(rng.normal(0, 0.02, (path, 6)), axis=0)])
    s = model.predict(p, dq) + rng.normal(0, 0.2, (len(dq), 12))
    est = ScrewEstimator(max_cond=max_cond)
    for k in range(40):
        est.observe(dq[k], s[k])
    est.start(np.full((12, 6), 3.0) + np.eye(12, 6), None)
    for k in range(40, len(dq)):
        est.observe(dq[k], s[k])
        est.update(dq[k] - dq[k - 1], s[k] - s[k - 1])
    return est, model, p, dq


def test_move_to_gives_the_model_jacobian_at_the_encoders_now() -> None:
    est, model, _, dq = _fitted()
    params = est.params
    assert params is not None
    q_now = dq[-1] + np.array([0.1, -0.05, 0.0, 0.2, 0.0, -0.1])
    est.move_to(q_now)
    np.testing.assert_allclose(est.J, model.jacobian(params, q_now - dq[0]), rtol=1e-9)
    assert not np.allclose(est.J, model.jacobian(params, dq[-1] - dq[0]), rtol=1e-3)


def test_a_fitted_jacobian_worse_conditioned_than_max_cond_is_not_used() -> None:
    est, _, _, _ = _fitted(max_cond=10.0)  # the plate's J has a condition number of 100-360
    J0 = np.full((12, 6), 3.0) + np.eye(12, 6)
    np.testing.assert_array_equal(est.J, J0)
    assert est.n_rejected > 0 and est.n_updates == 0
    good, _, _, _ = _fitted()
    assert good.n_updates > 0 and not np.allclose(good.J, J0)


def test_the_factory_puts_the_principal_point_prior_at_the_image_centre() -> None:
    env = gym.make("uvs_gym/PA10ShapeAlign6D-v0")
    agent = agents.make("screw-gauss-newton", env)
    est = agent.estimator
    assert isinstance(est, ScrewEstimator)
    np.testing.assert_array_equal(est.principal_point, [160.0, 120.0])
    assert image_centre(gym.make("uvs_gym/MicroPosition-v0")) == (320.0, 240.0)
    assert image_centre(object()) is None
    moved = agents.make("screw-gauss-newton", env, principal_point=[150.0, 110.0]).estimator
    np.testing.assert_array_equal(moved.principal_point, [150.0, 110.0])


GOAL = np.array([0.05, -0.1, 0.08, 0.3, -0.25, 0.6])  # the test plate's goal offset


def test_the_plate_poses_of_a_goal_are_its_own_and_the_mirror_a_local_minimum() -> None:
    model, p = _plate()
    s_goal = model.predict(p, GOAL[None])[0]
    reached = [model.reach(p, GOAL + 0.2, points) for points in model.plate_poses(p, s_goal)]
    errors = [np.linalg.norm(model.predict(p, x[None])[0] - s_goal) for x in reached]
    own, mirror = np.argsort(errors)
    np.testing.assert_allclose(reached[own], GOAL, atol=1e-6)
    assert errors[own] < 1e-6
    stays, px = model.solve(p, reached[mirror], s_goal)
    assert np.max(np.abs(stays - reached[mirror])) < 0.05 and 1.0 < px < 2.0
    assert np.max(np.abs(reached[mirror] - GOAL)) > 1.0  # another pose: 1.8 rad away


def test_the_joint_goal_leads_out_of_the_mirror_and_nowhere_from_the_goals_basin() -> None:
    est, model, p, _ = _fitted(path=100)
    s_goal = model.predict(p, GOAL[None])[0]
    mirror = model.reach(p, GOAL, model.plate_poses(p, s_goal)[1])
    if np.max(np.abs(mirror - GOAL)) < 0.1:  # the poses' order is OpenCV's: take the other
        mirror = model.reach(p, GOAL, model.plate_poses(p, s_goal)[0])
    goal = est.joint_goal(mirror, s_goal)
    assert goal is not None and np.max(np.abs(goal - GOAL)) < 0.05
    assert est.joint_goal(GOAL + 0.05, s_goal) is None
    assert ScrewEstimator().joint_goal(GOAL, s_goal) is None  # nothing fitted yet
    with pytest.raises(ValueError, match="s_goal"):
        est.joint_goal(GOAL, s_goal[:10])


def test_a_far_goal_predicted_only_marginally_better_is_not_taken() -> None:
    """The true plate model (as a perfect fit), the law at the mirrored tilt of GOAL and a
    goal image 2 px off the plate's reach (orthogonal to J there): the law's own minimum
    is 2.1 px, the goal's basin 1.8 rad away 2.0 px, not GOAL_RATIO times better: no joint
    goal. The same goal reached exactly (0 px) is taken."""
    model, p = _plate()
    est = ScrewEstimator()
    est.observe(np.zeros(6), model.predict(p, np.zeros((1, 6)))[0])
    est._p = p.copy()  # fitted exactly
    s_goal = model.predict(p, GOAL[None])[0]
    reached = [model.reach(p, GOAL + 0.2, points) for points in model.plate_poses(p, s_goal)]
    mirror = max(
        reached, key=lambda x: float(np.linalg.norm(model.predict(p, x[None])[0] - s_goal))
    )
    J = model.jacobian(p, GOAL)
    r = np.random.default_rng(0).normal(size=12)
    off = r - J @ np.linalg.lstsq(J, r, rcond=None)[0]  # no joint motion reaches it
    marginal = s_goal + 2.0 * off / np.linalg.norm(off)
    own, own_px = model.solve(p, mirror, marginal)
    far, far_px = model.solve(p, GOAL, marginal)
    assert own_px > GOAL_PX and GOAL_RATIO * own_px < far_px < own_px
    assert np.max(np.abs(far - own)) > 10 * GOAL_APART_RAD
    assert est.joint_goal(mirror, marginal) is None
    goal = est.joint_goal(mirror, s_goal)
    assert goal is not None and np.max(np.abs(goal - GOAL)) < 1e-6


class _GoalOnce(agents.RLSEstimator):
    """RLS that names one joint goal, the first time it is asked."""

    def __init__(self, goal: np.ndarray) -> None:
        super().__init__()
        self.goal: np.ndarray | None = goal

    def joint_goal(self, q: np.ndarray, s_goal: np.ndarray) -> np.ndarray | None:
        goal, self.goal = self.goal, None
        return goal


def test_the_agent_moves_to_a_joint_goal_at_its_rate_then_servos() -> None:
    J0 = np.array([[100.0, 0.0], [0.0, 100.0]])
    agent = agents.GaussNewtonAgent(_GoalOnce(np.array([0.5, -0.2])), kp=2.0, J0=J0)

    def obs(q: list[float]) -> dict[str, np.ndarray]:  # features that J0 moves
        return {
            "observation": np.array(q),
            "achieved_goal": np.array([10.0, 0.0]) + J0 @ q,
            "desired_goal": np.zeros(2),
        }

    agent.reset(obs([0.0, 0.0]))
    np.testing.assert_allclose(agent.act(obs([0.0, 0.0])), [1.0, -0.4])  # 2/s x (goal - q)
    np.testing.assert_allclose(agent.act(obs([0.3, -0.1])), [0.4, -0.2])
    law = -2.0 * np.linalg.solve(J0, [59.0, -19.0])  # reached: eq. 3.39 on e = s - s*
    np.testing.assert_allclose(agent.act(obs([0.49, -0.19])), law)


def test_the_fitted_focal_length_is_held_within_the_guesses_range() -> None:
    """An iteration never leaves ``FOCAL_RANGE`` times the guesses' range (through the affine
    limit, f -> inf, the fit would flip the plane's tilt and J with it): from one guess of
    4000 px, 1000-16000 px, though the test plate's camera has 800 (unbounded, the fit
    ends at 770)."""
    rng = np.random.default_rng(5)
    model, p = _plate()
    probe = _probe()
    dq = np.vstack([probe, probe[-1] + np.cumsum(rng.normal(0, 0.02, (60, 6)), axis=0)])
    s = model.predict(p, dq) + rng.normal(0, 0.2, (len(dq), 12))
    est = ScrewEstimator(focal_guesses=(4000.0,))
    for k in range(40):
        est.observe(dq[k], s[k])
    est.start(np.ones((12, 6)), None)
    focal = []
    for k in range(40, len(dq)):
        est.observe(dq[k], s[k])
        est.update(dq[k] - dq[k - 1], s[k] - s[k - 1])
        fitted = est.params
        assert fitted is not None
        focal.append(float(np.exp(fitted[0])))
    tol = 1 + 1e-9
    assert 4000.0 / FOCAL_RANGE / tol <= min(focal) and max(focal) <= 4000.0 * FOCAL_RANGE * tol


def test_a_fit_stuck_far_above_the_noise_starts_again_from_every_guess() -> None:
    est, model, p, dq = _fitted(path=100)
    assert not est._rivals  # its starts are no longer followed
    wrong = p.copy()
    wrong[5 + 6 * 6 :] += np.tile([30.0, -20.0], 6)  # another reference image: not this plate
    for k in range(REFIT_FRAMES):
        q = dq[-1] + 0.01 * (k + 1)
        est.observe(q, model.predict(wrong, q[None])[0])
        est.update(np.full(6, 0.01), np.zeros(12))
    assert est._rivals  # every focal guess is followed again


def test_a_fit_at_twice_the_held_noise_does_not_start_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """0.45 px noise on the levels, the fit held to 0.2 px: its rms residual (0.43 px) is
    above the noise but within REFIT_RATIO times it (0.6 px; its square is 0.36, not
    REFIT_RATIO x 0.2**2 = 0.12), so over 20 more frames at rest after the probe (two
    REFIT_FRAMES) the fit is made once, at the start, and never again."""
    rng = np.random.default_rng(3)
    model, p = _plate()
    dq = np.vstack([_probe(), np.repeat(_probe()[-1:], 2 * REFIT_FRAMES, axis=0)])
    s = model.predict(p, dq) + rng.normal(0, 0.45, (len(dq), 12))
    est = ScrewEstimator(focal_guesses=(800.0,))
    fits: list[int] = []
    first_fit = est._first_fit

    def counted() -> None:  # the frame count at each fit from every guess
        fits.append(len(est._q))
        first_fit()

    monkeypatch.setattr(est, "_first_fit", counted)
    for k in range(40):
        est.observe(dq[k], s[k])
    est.match_noise(0.2)
    est.start(np.ones((12, 6)), None)
    for k in range(40, len(dq)):
        est.observe(dq[k], s[k])
        est.update(dq[k] - dq[k - 1], s[k] - s[k - 1])
    params = est.params
    assert params is not None
    rms = float(np.sqrt(np.mean((model.predict(params, dq - dq[0]) - s) ** 2)))
    assert np.sqrt(REFIT_RATIO) * 0.2 < rms < REFIT_RATIO * 0.2  # where the two differ
    assert fits == [40]
