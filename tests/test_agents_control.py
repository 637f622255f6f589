"""Agents in closed loop on PA10ShapeAlign-v0, SB3's evaluate_policy, IBVS models, bad input."""

from __future__ import annotations

import dataclasses
import pickle
from types import SimpleNamespace
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit

import agents
from agents import GaussNewtonAgent, IBVSAgent, OptimalAgent, RLSEstimator
from agents.controllers import MAX_GAP, ModelFreeAgent, target_jump
from agents.estimators import BroydenEstimator, KalmanEstimator, probe_covariance
from agents.flip import SWEEP_RATE, displacement_basis
from agents.ibvs import INTERACTIONS
from agents.jumps import JumpGuard
from agents.latency import LatencyWarning
from agents.probing import CONFIRM_FRAMES
from uvs_gym.calibration import Calibration
from uvs_gym.envs.micro_position import MicroPositionEnv
from uvs_gym.profile import ServoingProfile
from uvs_gym.vision.camera import project_points, skew

ENV_ID = "uvs_gym/PA10ShapeAlign-v0"
MICRO = "uvs_gym/MicroPosition-v0"
SEEDS = range(5)
IBVS_STEPS = 600  # 20 s: the thesis's Lambda = 0.3/s takes about 16 s to bring 66 px under 0.5


def _episode(
    name: str, seed: int, steps: int = 300, params: dict | None = None, **env_kwargs: Any
) -> tuple[float, int | None]:
    """(final true error in px, first step with success) of one closed-loop episode."""
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=steps, **env_kwargs)
    obs, info = env.reset(seed=seed)
    agent = agents.make(name, env, **(params or {}))
    agent.reset(obs, info)
    first = None
    for k in range(steps):
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        if first is None and info["is_success"]:
            first = k + 1
        if terminated or truncated:
            break
    env.close()
    return float(info["true_error_px"]), first


@pytest.mark.parametrize(
    ("name", "limit_px", "steps", "env_kwargs"),
    [
        ("ibvs", 1.0, IBVS_STEPS, {}),  # thesis 5.1.1 A: below 1 px
        ("rls-gauss-newton", 1.5, 300, {}),  # thesis 5.1.1 B: below 1.5 px
        ("broyden-gauss-newton", 1.5, 300, {}),
        ("kalman-gauss-newton", 1.5, 300, {}),
        ("rls-optimal", 1.5, 300, {}),
        ("ibvs", 1.0, IBVS_STEPS, {"calibration_error": 0.1}),
    ],
)
def test_closed_loop_shape_alignment(
    name: str, limit_px: float, steps: int, env_kwargs: dict
) -> None:
    finals = [_episode(name, seed, steps, **env_kwargs)[0] for seed in SEEDS]
    assert np.all(np.isfinite(finals)), finals
    assert max(finals) < limit_px, finals


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_ibvs_interaction_choices_converge(interaction: str) -> None:
    final, first = _episode("ibvs", 0, IBVS_STEPS, params={"interaction": interaction})
    assert final < 1.0 and first is not None


def test_features_lost_or_done_is_never_an_exception_with_a_bad_jacobian() -> None:
    env = gym.make(ENV_ID, terminate_on_success=False)
    obs, info = env.reset(seed=0)
    J_bad = np.ones((6, 3)) + 1e-9 * np.eye(6, 3)  # rank ~1: pinv amplifies noise
    agent = GaussNewtonAgent(
        RLSEstimator(), 0.6, J0=J_bad, dt=env.unwrapped.dt, action_space=env.action_space
    )
    agent.reset(obs, info)
    for _ in range(60):
        a = agent.act(obs, info)
        assert np.all(np.isfinite(a)) and env.action_space.contains(a)
        obs, _, terminated, _, info = env.step(a)
        if terminated:
            break


# -- SB3 -------------------------------------------------------------------------------------
@pytest.mark.parametrize("name", agents.AGENT_NAMES)
def test_evaluate_policy_runs_every_agent_on_a_dummy_vec_env(name: str) -> None:
    from stable_baselines3.common.evaluation import evaluate_policy
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    def make_env() -> gym.Env:
        return Monitor(gym.make(ENV_ID, max_episode_steps=40))

    vec = DummyVecEnv([make_env, make_env])
    vec.seed(0)
    agent = agents.make(name, make_env())
    rewards, lengths = evaluate_policy(
        agent, vec, n_eval_episodes=4, return_episode_rewards=True, warn=False
    )
    assert len(rewards) == 4 and np.all(np.isfinite(rewards))
    assert all(0 < n <= 40 for n in lengths)
    vec.close()


def test_predict_batches_keep_one_state_per_env_and_match_act() -> None:
    envs = [gym.make(ENV_ID) for _ in range(2)]
    starts = [env.reset(seed=s) for s, env in enumerate(envs)]
    proto = agents.make("rls-gauss-newton", envs[0])
    singles = [agents.make("rls-gauss-newton", envs[0]) for _ in envs]
    for agent, (obs, info) in zip(singles, starts, strict=True):
        agent.reset(obs, info)
    obs_list = [o for o, _ in starts]
    state = None
    episode_start = np.ones(2, dtype=bool)
    for _ in range(25):
        batch = {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}
        actions, state = proto.predict(batch, state, episode_start)
        assert actions.shape == (2, 3) and state is not None and len(state) == 2
        for i, (agent, env) in enumerate(zip(singles, envs, strict=True)):
            np.testing.assert_allclose(actions[i], agent.act(obs_list[i]), rtol=0, atol=0)
            obs_list[i] = env.step(actions[i])[0]
        episode_start = np.zeros(2, dtype=bool)
    # episode_start resets that env's state only: env 0 starts again (still frames, then the
    # first probe), exactly as a fresh agent would from that observation; env 1 goes on.
    fresh = agents.make("rls-gauss-newton", envs[0])
    fresh.reset(obs_list[0])
    episode_start = np.array([True, False])
    moved = False
    for _ in range(10):
        batch = {k: np.stack([o[k] for o in obs_list]) for k in obs_list[0]}
        actions, state = proto.predict(batch, state, episode_start)
        np.testing.assert_allclose(actions[0], fresh.act(obs_list[0]), rtol=0, atol=0)
        np.testing.assert_allclose(actions[1], singles[1].act(obs_list[1]), rtol=0, atol=0)
        obs_list = [env.step(a)[0] for env, a in zip(envs, actions, strict=True)]
        episode_start = np.zeros(2, dtype=bool)
        moved = moved or bool(np.any(actions[0]))
    assert moved  # probing by now
    single, _ = proto.predict({k: v[0] for k, v in batch.items()})
    assert single.shape == (3,)


# -- IBVS models -----------------------------------------------------------------------------
def _random_rotation(rng: np.random.Generator) -> np.ndarray:
    Q, R = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(R))
    return Q if np.linalg.det(Q) > 0 else -Q


def test_ibvs_perspective_jacobian_matches_finite_differences() -> None:
    """J_I T J_R (eq. 3.19, 3.22, 3.24) against moving points with a robot-frame screw."""
    rng = np.random.default_rng(0)
    K = np.array([[900.0, 0, 320], [0, 950.0, 240], [0, 0, 1]])
    R, t, Z = _random_rotation(rng), np.array([0.1, -0.2, 1.5]), 1.5
    # Points at depth Z in the camera, expressed in the robot frame.
    cam = np.column_stack([rng.uniform(-0.3, 0.3, (4, 2)), np.full(4, Z)])
    robot_pts = (cam - t) @ R  # p = R^T (p_cam - t)
    calib = Calibration(K=K, R=R, t=t, depth_m=Z, robot_jacobian=lambda q: np.eye(6))
    agent = IBVSAgent(calib)
    s = project_points(cam, K).ravel()
    J = agent.jacobian(np.zeros(6), s, s)
    screw = rng.normal(size=6) * [0.1, 0.1, 0.1, 0.2, 0.2, 0.2]
    h = 1e-6
    moved = robot_pts + h * (screw[:3] + robot_pts @ skew(screw[3:]).T)  # V + Omega x p
    s_moved = project_points(moved @ R.T + t, K).ravel()
    np.testing.assert_allclose((s_moved - s) / h, J @ screw, rtol=1e-4, atol=1e-3)


def _perspective_scene(depth_scale: float = 1.0) -> tuple[Calibration, np.ndarray, np.ndarray]:
    """A fixed camera (K, R, t) watching three points (robot frame) on the end effector, whose
    joint velocities are its screw (J_R = I); the calibration's per-point depths are the true
    ones of the points where they are now, times ``depth_scale``. Returns (calibration, the
    points (3, 3), which the calibration's depths follow, and the goal features s*)."""
    rng = np.random.default_rng(4)
    K = np.array([[900.0, 0, 320], [0, 950.0, 240], [0, 0, 1]])
    R, t = _random_rotation(rng), np.array([0.1, -0.2, 1.5])
    cam = np.column_stack([rng.uniform(-0.2, 0.2, (3, 2)), rng.uniform(1.3, 1.7, 3)])
    points = (cam - t) @ R  # p = R^T (p_cam - t)
    goal = project_points(cam + [0.02, -0.015, 0.05], K).ravel()
    calib = Calibration(
        K=K,
        R=R,
        t=t,
        depth_m=1.5,
        robot_jacobian=lambda q: np.eye(6),
        point_depths=lambda q, p: depth_scale * (points @ R.T + t)[:, 2],
    )
    return calib, points, goal


def test_ibvs_mean_interaction_is_the_mean_of_current_and_desired() -> None:
    """``interaction="mean"``: J_I = (J_I(s) + J_I(s*)) / 2 (thesis 3.1), for s != s*."""
    calib, points, goal = _perspective_scene()
    s = project_points(points @ calib.R.T + calib.t, calib.K).ravel()
    J = {i: IBVSAgent(calib, interaction=i).jacobian(np.zeros(6), s, goal) for i in INTERACTIONS}
    assert np.linalg.norm(J["current"] - J["desired"]) > 0.01 * np.linalg.norm(J["current"])
    np.testing.assert_allclose(J["mean"], 0.5 * (J["current"] + J["desired"]), rtol=1e-12)
    np.testing.assert_allclose(J["current"], IBVSAgent(calib).jacobian(np.zeros(6), s, s))
    np.testing.assert_allclose(J["desired"], IBVSAgent(calib).jacobian(np.zeros(6), goal, goal))


def _ibvs_error_after(depth_scale: float, frames: int, gain: float, T: float) -> float:
    """||s - s*|| / ||s_0 - s*|| after ``frames`` of IBVS on the perspective scene."""
    calib, points, goal = _perspective_scene(depth_scale)
    agent = IBVSAgent(calib, gain=gain)
    errors = []
    for k in range(frames + 1):
        s = project_points(points @ calib.R.T + calib.t, calib.K).ravel()
        errors.append(np.linalg.norm(s - goal))
        obs = {"observation": np.zeros(6), "achieved_goal": s, "desired_goal": goal}
        if k == 0:
            agent.reset(obs)
        u = agent.act(obs)  # the screw (V, Omega) of the points, robot frame
        points += T * (u[:3] + np.cross(u[3:], points))  # p_dot = V + Omega x p (eq. 3.6)
    return float(errors[-1] / errors[0])


def test_ibvs_with_the_right_depths_decays_at_the_gain_and_wrong_ones_slower() -> None:
    """Three points, six axes: with the true depths J_I is exact and the error decays as
    e_dot = -Lambda e (eq. 3.26); with the depths halved its translational columns are twice
    too large, the commanded translation half too small, and the error measurably slower."""
    gain, T, frames = 2.0, 1 / 30, 30
    expected = (1 - gain * T) ** frames  # exp(-Lambda t) per frame, 0.13 after 1 s
    right = _ibvs_error_after(1.0, frames, gain, T)
    wrong = _ibvs_error_after(0.5, frames, gain, T)
    assert right == pytest.approx(expected, rel=0.05), (right, expected)
    assert wrong > 1.5 * right, (right, wrong)


def test_ibvs_orthographic_microscope_model_and_convergence() -> None:
    rng = np.random.default_rng(1)
    R, pixel = _random_rotation(rng), 6.18e-6
    stage = np.vstack([np.eye(3), np.zeros((3, 3))])  # x-y-z stages: translation only
    calib = Calibration(
        K=np.array([[1.0, 0, 320], [0, 1.0, 240], [0, 0, 1]]),
        R=R,
        t=np.zeros(3),
        depth_m=0.1,
        pixel_size_m=pixel,
        robot_jacobian=lambda q: stage,
    )
    space = spaces.Box(-1e-3, 1e-3, (3,), np.float64)
    agent = IBVSAgent(calib, gain=2.0, action_space=space)
    s = np.array([300.0, 200.0, 350.0, 260.0])
    J = agent.jacobian(np.zeros(3), s, s)
    np.testing.assert_allclose(J, np.tile(R[:2] / pixel, (2, 1)))  # (1/dP) [R_x; R_y] V
    # A weak-perspective plant with that model: the error decays at the gain's rate.
    q, target, T = np.zeros(3), s + np.array([50.0, 50.0, 50.0, 50.0]), 1 / 33
    agent.reset({"observation": q, "achieved_goal": s, "desired_goal": target})
    for _ in range(200):
        u = agent.act({"observation": q, "achieved_goal": J @ q + s, "desired_goal": target})
        assert space.contains(u)
        q = q + T * u
    assert np.linalg.norm(J @ q + s - target) < 0.1


def test_ibvs_feed_forward_follows_a_moving_target() -> None:
    """The tracking form of eq. 3.26: with the target's motion fed forward, IBVS on an exact
    model follows a target at constant velocity with no lag; without it, it lags by v / gain."""
    rng = np.random.default_rng(3)
    R, pixel, T = _random_rotation(rng), 6.18e-6, 1 / 33
    stage = np.vstack([np.eye(3), np.zeros((3, 3))])
    calib = Calibration(
        K=np.eye(3),
        R=R,
        t=np.zeros(3),
        depth_m=0.1,
        pixel_size_m=pixel,
        robot_jacobian=lambda q: stage,
    )
    velocity = np.array([30.0, -20.0])  # px/s
    lags = {}
    for feedforward in (True, False):
        agent = IBVSAgent(calib, gain=2.0, feedforward=feedforward, dt=T)
        J = agent.jacobian(np.zeros(3), np.zeros(2), np.zeros(2))
        q, start = np.zeros(3), np.array([300.0, 200.0])
        for k in range(200):
            target = start + velocity * k * T
            obs = {"observation": q, "achieved_goal": J @ q + start, "desired_goal": target}
            if k == 0:
                agent.reset(obs)
            q = q + T * agent.act(obs)
        lags[feedforward] = float(np.linalg.norm(J @ q + start - (start + velocity * 200 * T)))
    speed = float(np.linalg.norm(velocity))
    assert lags[True] < 1e-6 * speed, lags
    assert lags[False] == pytest.approx(speed / 2.0, rel=0.1), lags  # v / gain
    with pytest.raises(ValueError, match="dt"):
        IBVSAgent(calib, feedforward=True)


def _stage_calibration(jacobian: np.ndarray | None = None) -> Calibration:
    """An orthographic microscope over x-y-z stages (translation only), 6.18 um per pixel."""
    stage = np.vstack([np.eye(3), np.zeros((3, 3))]) if jacobian is None else jacobian
    return Calibration(
        K=np.eye(3),
        R=np.eye(3),
        t=np.zeros(3),
        depth_m=0.1,
        pixel_size_m=6.18e-6,
        robot_jacobian=lambda q: stage,
    )


def test_ibvs_gain_is_the_thesis_lambda_a_matrix_or_refused() -> None:
    """Default gain: the thesis's Lambda = 0.3/s (5.1.1). A matrix gain multiplies J^+ e as a
    matrix; a gain <= 0, non-finite or of more than two dimensions is refused."""
    calib = _stage_calibration()
    obs = {"observation": np.zeros(3), "achieved_goal": np.zeros(2), "desired_goal": np.ones(2)}
    agent = IBVSAgent(calib)
    assert float(agent.gain) == 0.3
    J = agent.jacobian(np.zeros(3), np.zeros(2), np.ones(2))
    step = -np.linalg.pinv(J) @ (obs["achieved_goal"] - obs["desired_goal"])
    agent.reset(obs)
    np.testing.assert_allclose(agent.act(obs), 0.3 * step)
    G = np.array([[1.0, 0.5, 0.0], [0.0, 2.0, 0.0], [0.3, 0.0, 1.0]])
    matrix = IBVSAgent(calib, gain=G)
    matrix.reset(obs)
    np.testing.assert_allclose(matrix.act(obs), G @ step)
    for bad in (0.0, -1.0, np.nan, np.inf, np.ones((3, 3, 3))):
        with pytest.raises(ValueError, match="gain"):
            IBVSAgent(calib, gain=bad)


def test_ibvs_actions_are_clipped_and_tiny_singular_values_cut() -> None:
    """The action space's bounds clip IBVS's velocities; a direction of J whose singular value
    is below rcond (1e-6) x the largest is not inverted (no 1e8 x command along it)."""
    obs = {"observation": np.zeros(3), "achieved_goal": np.zeros(2), "desired_goal": np.ones(2)}
    space = spaces.Box(-1e-6, 1e-6, (3,), np.float64)
    clipped = IBVSAgent(_stage_calibration(), gain=2.0, action_space=space)
    clipped.reset(obs)
    np.testing.assert_array_equal(np.abs(clipped.act(obs)[:2]), 1e-6)
    nearly = np.vstack([np.diag([1.0, 1e-8, 1.0]), np.zeros((3, 3))])  # y barely moves
    agent = IBVSAgent(_stage_calibration(nearly), gain=2.0)
    agent.reset(obs)
    u = agent.act(obs)
    assert u[1] == 0.0 and u[0] != 0.0
    with pytest.raises(ValueError, match="dt"):
        IBVSAgent(_stage_calibration(), feedforward=True, dt=0.0)
    with pytest.raises(ValueError, match="dt"):
        IBVSAgent(_stage_calibration(), feedforward=True, dt=np.inf)


@pytest.mark.parametrize("vector", [False, True])
def test_ibvs_from_make_servos_with_each_episodes_calibration(vector: bool) -> None:
    """``calibration_error`` draws a calibration at each reset: the agent ``make`` built before
    the first reset servos with the current episode's (the first sub-env's, for a vector
    env), not the nominal one it saw when built; a source that returns no Calibration is
    refused."""
    kwargs = {"calibration_error": 0.1, "zoom": 1.0}
    env: Any = (
        gym.make_vec("uvs_gym/MicroPosition-v0", 2, vectorization_mode="sync", **kwargs)
        if vector
        else gym.make("uvs_gym/MicroPosition-v0", **kwargs)
    )
    agent = agents.make("ibvs", env)
    scales = set()
    for seed in range(4):
        obs, info = env.reset(seed=seed)
        current = env.get_attr("calibration")[0] if vector else env.unwrapped.calibration
        if vector:
            obs = {k: v[0] for k, v in obs.items()}
        agent.reset(obs, info)
        assert agent.calibration is current
        after = agents.make("ibvs", env)  # built now, when the current one is the env's
        after.reset(obs, info)
        np.testing.assert_array_equal(agent.act(obs, info), after.act(obs, info))
        scales.add(round(current.K[0, 0] / env_nominal(env, vector).K[0, 0], 6))
    assert scales == {0.9, 1.1}
    env.close()
    with pytest.raises(ValueError, match="a function returning one"):
        IBVSAgent(lambda index: "K")  # type: ignore[arg-type, return-value]


def test_ibvs_on_a_batch_servos_each_sub_env_with_its_own_calibration() -> None:
    """``predict`` on a vector env: each sub-env's episode is servoed with that sub-env's
    current calibration (``calibration_error`` draws one per sub-env and reset), as an agent
    made for the sub-env alone would."""
    n = 4
    venv = gym.make_vec(
        "uvs_gym/MicroPosition-v0", n, vectorization_mode="sync", calibration_error=0.1, zoom=1.0
    )
    batch = agents.make("ibvs", venv)
    for seed in (0, 10):
        obs, _ = venv.reset(seed=seed)
        scales = {round(e.unwrapped.calibration.K[0, 0], 6) for e in venv.envs}
        assert len(scales) == 2  # the sub-envs' calibrations differ
        alone = [agents.make("ibvs", sub) for sub in venv.envs]
        state, start = None, np.ones(n, bool)
        for frame in range(3):  # the episodes' start, then frames of the episodes under way
            actions, state = batch.predict(obs, state, episode_start=start)
            for i, agent in enumerate(alone):
                one = {k: v[i] for k, v in obs.items()}
                if frame == 0:
                    agent.reset(one)
                np.testing.assert_array_equal(actions[i], agent.act(one), err_msg=f"env {i}")
            obs, *_ = venv.step(actions)
            start = np.zeros(n, bool)
    venv.close()


def env_nominal(env: Any, vector: bool) -> Calibration:
    return (env.envs[0] if vector else env).unwrapped.task.calibration()


def test_ibvs_feed_forward_skips_a_target_jump() -> None:
    """A target step far off the last smooth one (a zoom change, ``jump_px``) is not fed
    forward: on that frame IBVS acts as without feed-forward."""
    calib, T = _stage_calibration(), 1 / 33
    with_ff = IBVSAgent(calib, gain=2.0, feedforward=True, dt=T)
    without = IBVSAgent(calib, gain=2.0)
    obs = {"observation": np.zeros(3), "achieved_goal": np.zeros(2), "desired_goal": np.ones(2)}
    for agent in (with_ff, without):
        agent.reset(obs)
        agent.act(obs)
    jumped = {**obs, "desired_goal": np.array([60.0, 1.0])}  # 59 px in one frame
    np.testing.assert_array_equal(with_ff.act(jumped), without.act(jumped))
    smooth = {**jumped, "desired_goal": np.array([61.0, 1.0])}  # 1 px: fed forward
    assert np.any(with_ff.act(smooth) != without.act(smooth))


# -- model-free details ----------------------------------------------------------------------
def _obs(q: np.ndarray, s: np.ndarray, sd: np.ndarray) -> dict[str, np.ndarray]:
    return {"observation": q, "achieved_goal": s, "desired_goal": sd}


def test_estimate_held_on_frames_without_valid_features() -> None:
    J = np.array([[300.0, 0, 0], [0, 200.0, 0], [0, 0, 100.0], [10.0, 20.0, 30.0]])
    agent = GaussNewtonAgent(RLSEstimator(min_step=1e-6), 0.6, J0=J)
    q, sd = np.zeros(3), np.zeros(4)
    agent.reset(_obs(q, J @ q + 5, sd))
    for k in range(10):
        q = q + 0.01 * np.array([1.0, -1.0, 0.5]) * (1 + k % 3)
        agent.act(_obs(q, 1.1 * J @ q + 5, sd), {"features_valid": False})
    assert agent.estimator.n_updates == 0
    for _ in range(3):
        q = q + 0.01
        agent.act(_obs(q, 1.1 * J @ q + 5, sd), {"features_valid": True})
    assert agent.estimator.n_updates > 0


def test_gauss_newton_and_optimal_laws_and_dynamic_term() -> None:
    J = np.array([[300.0, 10, 0], [0, 200.0, 5], [1, 0, 100.0], [10.0, 20.0, 30.0]])
    T = 0.05
    gn = GaussNewtonAgent(BroydenEstimator(), 0.6, J0=J, dt=T, predictor=False)
    opt = OptimalAgent(BroydenEstimator(), 0.9, 0.05, J0=J, dt=T, predictor=False)
    q, sd0, s = np.zeros(3), np.zeros(4), np.array([5.0, -3.0, 2.0, 1.0])
    sd1 = sd0 + np.array([1.0, 1.0, 0.0, -1.0])  # the target moved by sd1 - sd0 in one frame
    for agent in (gn, opt):
        agent.reset(_obs(q, s, sd0))
        agent.act(_obs(q, s, sd0))
    u_gn = gn.act(_obs(q, s, sd1))
    e_pred = (s - sd1) - (sd1 - sd0)  # e_k + de/dt h_t with de/dt = -(s*_k - s*_{k-1})/h_t
    np.testing.assert_allclose(u_gn, -0.6 * np.linalg.pinv(J) @ e_pred)  # eq. 3.39
    u_opt = opt.act(_obs(q, s, sd1))
    sd_next = 2 * sd1 - sd0
    A = T * J.T @ (0.9 * np.eye(4)) @ (T * J) + 0.05 * np.eye(3)
    expected = -np.linalg.solve(A, T * J.T @ (0.9 * np.eye(4)) @ (s - sd_next))  # eq. 3.42
    np.testing.assert_allclose(u_opt, expected, rtol=1e-9)
    # Matrix weights: the same law with Q, L as matrices (and a diagonal given as a vector).
    opt_m = OptimalAgent(
        BroydenEstimator(), 0.9 * np.eye(4), [0.05] * 3, J0=J, dt=T, predictor=False
    )
    opt_m.reset(_obs(q, s, sd0))
    opt_m.act(_obs(q, s, sd0))
    np.testing.assert_allclose(opt_m.act(_obs(q, s, sd1)), expected, rtol=1e-9)


def test_extended_laws_follow_a_target_at_constant_velocity_exactly() -> None:
    """On the target and moving with it: the extended Gauss-Newton and the tracking form of the
    optimal law (L weighs u - u_ff) command exactly the target's velocity J^+ v; the thesis's
    optimal law, which weighs u itself, commands less."""
    J = np.array([[300.0, 10], [0, 200.0], [1, 0], [10.0, 20.0]])
    T, step = 0.05, np.array([1.0, -0.5, 0.2, 0.3])  # the target's step per frame
    expected = np.linalg.pinv(J) @ (step / T)
    made = {
        "gn": GaussNewtonAgent(BroydenEstimator(), 4.0, True, J0=J, dt=T, jump_px=None),
        "opt": OptimalAgent(BroydenEstimator(), 0.9, 50.0, J0=J, dt=T, jump_px=None),
        "opt-thesis": OptimalAgent(
            BroydenEstimator(), 0.9, 50.0, J0=J, dt=T, jump_px=None, predictor=False
        ),
    }
    for name, agent in made.items():
        q = np.zeros(2)
        sd = np.zeros(4)
        agent.reset(_obs(q, J @ q, sd))
        for _ in range(4):  # s = J q stays on the target while q moves with it
            u = agent.act(_obs(q, J @ q, sd))
            q, sd = q + expected * T, sd + J @ expected * T
        if name == "opt-thesis":
            assert np.linalg.norm(u) < 0.9 * np.linalg.norm(expected), (u, expected)
        else:
            np.testing.assert_allclose(u, expected, rtol=1e-9, err_msg=name)


def test_any_step_of_the_target_is_a_velocity() -> None:
    """s* moving by 1 px in every coordinate (or by any other step) enters the law as its
    dynamic term: u = -Kp J^+ (e_k + de/dt h_t) with de/dt = -(s*_k - s*_{k-1}) / h_t."""
    kp, T = 0.5, 0.05
    for step in ([1.0, 1.0], [0.0, 1.0], [-1.0, 2.0]):
        agent = GaussNewtonAgent(BroydenEstimator(), kp, J0=np.eye(2), dt=T, predictor=False)
        q, s, sd = np.zeros(2), np.array([10.0, -4.0]), np.zeros(2)
        agent.reset(_obs(q, s, sd))
        agent.act(_obs(q, s, sd))
        sd1 = sd + np.array(step)
        np.testing.assert_allclose(agent.act(_obs(q, s, sd1)), -kp * (s - sd1 - np.array(step)))


# -- bad input -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def env() -> gym.Env:
    return gym.make(ENV_ID)


@pytest.mark.parametrize("name", agents.AGENT_NAMES)
def test_bad_observations_raise(env: gym.Env, name: str) -> None:
    obs, info = env.reset(seed=0)
    agent = agents.make(name, env)
    agent.reset(obs, info)
    bad_nan = {**obs, "achieved_goal": np.where(np.arange(6) == 2, np.nan, obs["achieved_goal"])}
    bad_inf = {**obs, "observation": np.array([0.0, np.inf, 0.0])}
    bad_shape = {**obs, "achieved_goal": obs["achieved_goal"][:4]}
    bad_q = {**obs, "observation": np.zeros(4)}
    for bad in (bad_nan, bad_inf, bad_shape, bad_q, {"observation": obs["observation"]}):
        with pytest.raises(ValueError):
            agent.act(bad, info)
        with pytest.raises(ValueError):
            agent.predict(bad)
    with pytest.raises(ValueError):
        agent.predict({k: np.stack([v, v]) for k, v in bad_nan.items()})


@pytest.mark.parametrize(
    "J0",
    [np.zeros((6, 3)), np.ones((6, 3)), np.diag([1e6, 1e-9, 1e-12]).repeat(2, axis=0)],
)
@pytest.mark.parametrize("law", ["gn", "opt"])
def test_singular_estimates_give_finite_bounded_actions(
    env: gym.Env, J0: np.ndarray, law: str
) -> None:
    space = env.action_space
    est = RLSEstimator()
    agent = (
        GaussNewtonAgent(est, 0.6, J0=J0, action_space=space)
        if law == "gn"
        else OptimalAgent(est, 1.0, 0.0, J0=J0, action_space=space)
    )
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    agent.reset(obs)
    for scale in (1.0, 1e3, 1e150):
        o = {**obs, "achieved_goal": obs["achieved_goal"] + scale * rng.normal(size=6)}
        a = agent.act(o)
        assert a.dtype == space.dtype and np.all(np.isfinite(a)) and space.contains(a)


def test_unknown_names_and_parameters_raise(env: gym.Env) -> None:
    with pytest.raises(ValueError, match="rls-gauss-newton"):
        agents.make("pid", env)
    with pytest.raises(ValueError, match="forgetting"):
        agents.make("rls-gauss-newton", env, gain=1.0)
    with pytest.raises(ValueError, match="interaction"):
        agents.make("ibvs", env, kp=1.0)
    with pytest.raises(ValueError):
        agents.make("ibvs", env, interaction="sideways")
    with pytest.raises(ValueError):
        agents.make("rls-optimal", env, forgetting=2.0)


def test_factory_defaults_per_task(env: gym.Env) -> None:
    assert set(agents.AGENT_NAMES) == {  # the public agent names
        "rls-gauss-newton",
        "rls-optimal",
        "broyden-gauss-newton",
        "kalman-gauss-newton",
        "ibvs",
        "rls-gauss-newton-thesis",
        "rls-optimal-thesis",
        "screw-gauss-newton",
        "sb3",
        "sb3-residual",
    }
    assert set(agents.CLASSICAL_AGENTS) == set(agents.AGENT_NAMES) - {"sb3", "sb3-residual"}
    assert "sb3-residual" not in agents.STUDY_AGENTS  # until a model is shipped for every ID
    gn = agents.make("rls-gauss-newton", env)
    assert isinstance(gn, GaussNewtonAgent) and gn.kp == 0.6  # thesis 5.1.1
    assert isinstance(gn.estimator, RLSEstimator) and gn.estimator.forgetting == 0.96
    assert gn.dt == pytest.approx(1 / 30)
    assert agents.make("rls-gauss-newton", env, kp=0.2).kp == 0.2
    assert not gn.feedforward and gn.feature_delay == 1  # a static goal; one frame of latency
    assert gn.predictor and not agents.make("rls-gauss-newton-thesis", env).predictor
    assert isinstance(agents.make("kalman-gauss-newton", env).estimator, KalmanEstimator)
    ibvs = agents.make("ibvs", env)
    assert isinstance(ibvs, IBVSAgent) and float(ibvs.gain) == 0.3  # thesis 5.1.1
    box = spaces.Box(-1e-3, 1e-3, (2,), np.float32)
    for zoom, kp, q, weight_l in ((1, 4.0, 0.9, 0.05), (4, 2.0, 0.6, 0.4)):  # thesis Tables 5.3-5.4
        profile = ServoingProfile("micro-stage", "position", ("X", "Y"), "m", 1 / 33, 3, zoom)
        micro = SimpleNamespace(servoing_profile=profile, action_space=box)
        m_gn = agents.make("rls-gauss-newton", micro)
        m_opt = agents.make("rls-optimal", micro)
        assert isinstance(m_gn, GaussNewtonAgent) and m_gn.kp == kp and not m_gn.feedforward
        assert m_gn.feature_delay == 3 and m_gn.settle_frames == 5  # latency + 2
        # L of Table 5.4 is per (um per frame)^2: ours per (m/s)^2, x (T / 1 um)^2.
        assert isinstance(m_opt, OptimalAgent) and m_opt.q == q
        assert m_opt.l == pytest.approx(weight_l * (1 / 33 / 1e-6) ** 2)
        assert agents.factory.micro_l(weight_l, 1 / 33) == pytest.approx(m_opt.l)
        # A moving target: the tracking schedule, and the thesis's gains for the -thesis law.
        tracking = SimpleNamespace(
            servoing_profile=dataclasses.replace(profile, task="trajectory"), action_space=box
        )
        t_gn = agents.make("rls-gauss-newton", tracking)
        assert t_gn.kp == 4.0 and t_gn.feedforward and t_gn.predictor
        assert agents.make("rls-gauss-newton-thesis", tracking).kp == kp


def test_factory_reads_the_profile_never_the_spec() -> None:
    """gym.make, the class in a TimeLimit, and a pickled copy: the same agent, the same actions;
    an env without a profile is refused, not served generic gains."""
    made = gym.make(MICRO, zoom=4.0)
    built = TimeLimit(MicroPositionEnv(zoom=4.0), 200)
    pickled = pickle.loads(pickle.dumps(built))
    assert built.spec is None and pickled.spec is None
    runs = []
    for e in (made, built, pickled):
        agent = agents.make("rls-gauss-newton", e)
        assert agent.kp == 2.0  # the 4X gain (Table 5.3), whatever the env was built with
        obs, info = e.reset(seed=3)
        actions = []
        for _ in range(40):
            actions.append(agent.act(obs, info))
            obs, *_, info = e.step(actions[-1])
        runs.append(np.array(actions))
    np.testing.assert_array_equal(runs[0], runs[1])
    np.testing.assert_array_equal(runs[0], runs[2])
    bare = SimpleNamespace(action_space=made.action_space, unwrapped=SimpleNamespace(dt=0.03))
    with pytest.raises(ValueError, match="servoing profile"):
        agents.make("rls-gauss-newton", bare)


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"platform": "ur5"}, "platform"),
        ({"task": "grasp"}, "task"),
        ({"axis_unit": "deg"}, "axis_unit"),
        ({"axes": ()}, "axes"),
        ({"camera_period_s": 0.0}, "camera_period_s"),
        ({"latency_frames": -1}, "latency_frames"),
        ({"latency_frames": 1.5}, "latency_frames"),
        ({"zoom": 2.0}, "zoom"),  # a zoom on the PA10
    ],
)
def test_servoing_profile_refuses_what_it_cannot_mean(change: dict, match: str) -> None:
    fields = {
        "platform": "pa10",
        "task": "align",
        "axes": ("S2", "E1", "W1"),
        "axis_unit": "rad",
        "camera_period_s": 1 / 30,
        "latency_frames": 1,
        "zoom": None,
    }
    ServoingProfile(**fields)  # valid as given
    with pytest.raises(ValueError, match=match):
        ServoingProfile(**{**fields, **change})


def test_recipes_are_checked_against_the_constructors() -> None:
    from agents.factory import Recipe

    assert "forgetting" in agents.factory.PARAMS["rls-optimal"]  # the estimator's
    assert "l" in agents.factory.PARAMS["rls-optimal"]  # the controller's
    assert "predictor" not in agents.factory.PARAMS["rls-optimal-thesis"]  # fixed by the name
    with pytest.raises(ValueError, match="no constructor"):
        Recipe(GaussNewtonAgent, RLSEstimator, {"forgeting": 0.9})
    with pytest.raises(ValueError, match="both"):
        Recipe(OptimalAgent, KalmanEstimator)  # q is the optimal weight and Kalman's noise


# -- micro stage and trajectories ------------------------------------------------------------


def _micro_episode(name: str, seed: int, steps: int, **env_kwargs: Any) -> tuple[Any, ...]:
    """(true errors px, times s, agent) of one MicroPosition episode of ``steps`` steps."""
    env = gym.make(MICRO, terminate_on_success=False, max_episode_steps=steps, **env_kwargs)
    obs, info = env.reset(seed=seed)
    agent = agents.make(name, env)
    agent.reset(obs, info)
    errors, times = [info["true_error_px"]], [info["time_s"]]
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        errors.append(info["true_error_px"])
        times.append(info["time_s"])
        if terminated or truncated:
            break
    env.close()
    return np.array(errors), np.array(times), agent


@pytest.mark.parametrize(
    ("zoom", "steps"),
    [(1.0, 70), (4.0, 90)],  # settled by 0.9 s and 1.8 s (3 % band), plus margin
)
@pytest.mark.parametrize("name", ["rls-gauss-newton", "rls-optimal"])
def test_micro_positioning_settles_within_1_px(name: str, zoom: float, steps: int) -> None:
    """Thesis 5.2.2 (Tables 5.3-5.4): a 50 x 50 px step at 1X and 4X, settled below 1 px."""
    finals = [_micro_episode(name, seed, steps, zoom=zoom)[0][-1] for seed in SEEDS]
    assert max(finals) < 1.0, finals


def test_micro_zoom_change_rls_gauss_newton_settles_again() -> None:
    """1X -> 4X after the step has settled: the one-frame jump of s* (and s one frame later)
    neither kicks the stage nor corrupts the estimate; the error stays and ends below 1 px."""
    for seed in SEEDS:
        errors, times, agent = _micro_episode(
            "rls-gauss-newton", seed, 110, zoom=1.0, zoom_schedule=[(1.5, 4.0)]
        )
        after = errors[times >= 1.5]
        assert len(errors) == 111 and np.all(np.isfinite(errors)), seed
        assert after.max() < 2.0 and after[-1] < 1.0, (seed, after.max(), after[-1])
        state = agent.copy_state()
        assert state.memory["jump guard"].n_target_jumps == 1
        assert state.memory["jump guard"].n_feature_jumps == 1


def test_micro_zoom_change_mid_step_rls_re_adapts() -> None:
    """The zoom changes while the stage moves: RLS restarts on the feature jump, re-learns the
    4x larger Jacobian along the motion, and the step settles again within 1 px."""
    errors, _, agent = _micro_episode(
        "rls-gauss-newton", 0, 60, zoom=1.0, zoom_schedule=[(0.6, 4.0)]
    )
    assert errors[-1] < 1.0, errors[-10:]
    sv = np.linalg.svd(agent.estimator.J, compute_uv=False)
    assert sv[0] > 3.0 / 6.18e-6, sv  # the 4X scale (1 / 1.55 um/px) along the motion


def test_pa10_circle_tracking_beats_the_thesis() -> None:
    """Thesis 5.1.2, Table 5.1: RLS-Gauss-Newton's mean tracking error on the circle's lap
    frames below the thesis's 7.65 px."""
    means = []
    for seed in SEEDS:
        env = gym.make("uvs_gym/PA10Trajectory-v0", trajectory="circle")
        obs, info = env.reset(seed=seed)
        agent = agents.make("rls-gauss-newton", env)
        agent.reset(obs, info)
        lap = []
        while True:
            obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
            if info["on_trajectory"]:
                lap.append(info["true_error_px"])
            if terminated or truncated:
                break
        env.close()
        assert not info["features_lost"] and len(lap) > 200
        means.append(float(np.mean(lap)))
    assert max(means) < 7.65, means


def test_model_free_arguments_are_checked_and_named() -> None:
    """Each bad argument of the model-free agents raises a ValueError naming it."""
    J0, est = np.eye(2), RLSEstimator()
    space = spaces.Box(-1.0, 1.0, (2,), np.float64)
    cases: list[tuple[dict[str, Any], str]] = [
        ({"dt": 0.0}, "dt"),
        ({"dt": np.inf}, "dt"),
        ({"probe_frames": 0}, "probe_frames"),
        ({"probe_frames": True}, "probe_frames"),
        ({"settle_frames": -1}, "settle_frames"),
        ({"feature_delay": -1}, "feature_delay"),
        ({"feature_delay": 1.5}, "feature_delay"),
        ({"predictor": "yes"}, "predictor"),
        ({"probe_px": -1.0}, "probe_px"),
        ({"min_step_px": np.nan}, "min_step_px"),
        ({"jump_px": -5.0}, "jump_px"),
        ({"jump_ratio": np.inf}, "jump_ratio"),
        ({"jump_ratio": True}, "jump_ratio"),
        ({"J0": None, "probe_speed": [0.1, 0.0]}, "probe_speed"),
        ({"J0": None, "probe_speed": [0.1, np.nan]}, "probe_speed"),
        ({"J0": None}, "give J0, probe_speed or action_space"),
    ]
    for kwargs, name in cases:
        with pytest.raises(ValueError, match=f"^{name}"):
            GaussNewtonAgent(est, **{"J0": J0, **kwargs})
    with pytest.raises(ValueError, match=r"^estimator must"):
        GaussNewtonAgent("rls", J0=J0)  # type: ignore[arg-type]
    for kp in (0.0, -1.0, np.nan, np.ones((2, 2, 2))):
        with pytest.raises(ValueError, match=r"^kp must"):
            GaussNewtonAgent(est, kp=kp, J0=J0)
    with pytest.raises(ValueError, match=r"^feedforward must"):
        GaussNewtonAgent(est, feedforward="no", J0=J0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"^q must"):
        OptimalAgent(est, q=0.0, J0=J0)
    with pytest.raises(ValueError, match=r"^l must"):
        OptimalAgent(est, l=-1.0, J0=J0)
    OptimalAgent(est, l=0.0, J0=J0)  # L = 0 is allowed (no effort weight)
    agent = GaussNewtonAgent(est, kp=np.ones(3), J0=J0)  # a (3,) gain for 2 axes
    with pytest.raises(ValueError, match=r"^kp must be a finite scalar"):
        agent.reset(_obs(np.zeros(2), np.zeros(2), np.ones(2)))
        agent.act(_obs(np.zeros(2), np.zeros(2), np.ones(2)))
    probing = GaussNewtonAgent(est, action_space=space)  # probes at 10 % of the bound
    np.testing.assert_allclose(probing.probe_speed, [0.1, 0.1])


def test_integral_gain_adds_the_accumulated_error() -> None:
    """``ki``: the law sees e + ki * integral(e dt) (the PI tracking gain of the arm); on a
    plant that does not move, the command grows by ki e T per frame."""
    J0, T, kp, ki = np.array([[2.0, 0.0], [0.0, 4.0]]), 1 / 30, 0.5, 3.0
    agent = GaussNewtonAgent(RLSEstimator(), kp, J0=J0, dt=T, ki=ki)
    q, s, sd = np.zeros(2), np.array([10.0, -4.0]), np.zeros(2)
    agent.reset(_obs(q, s, sd))
    e = s - sd
    for k in range(1, 4):
        expected = -kp * np.linalg.pinv(J0) @ (e + ki * k * T * e)
        np.testing.assert_allclose(agent.act(_obs(q, s, sd)), expected, rtol=1e-12)


def test_optimal_law_defaults_weights_and_cut_off() -> None:
    """Eq. 3.42 with the defaults Q = L = I; a weight of the wrong size is refused at the
    first action, naming it; with L = 0 a direction of J below rcond x its largest singular
    value gets no command (the least-squares solve and the feed-forward cut it alike)."""
    J0, T = np.array([[2.0, 0.0], [0.0, 4.0]]), 1 / 30
    q, s, sd = np.zeros(2), np.array([10.0, -4.0]), np.zeros(2)
    agent = OptimalAgent(RLSEstimator(), J0=J0, dt=T)
    assert (agent.q, agent.l) == (1.0, 1.0)
    agent.reset(_obs(q, s, sd))
    A = T * J0.T @ (T * J0) + np.eye(2)
    np.testing.assert_allclose(agent.act(_obs(q, s, sd)), -np.linalg.solve(A, T * J0.T @ s))
    for kwargs, name in (({"q": np.ones(3)}, "q"), ({"l": np.ones(3)}, "l")):
        bad = OptimalAgent(RLSEstimator(), J0=J0, dt=T, **kwargs)
        bad.reset(_obs(q, s, sd))
        with pytest.raises(ValueError, match=f"^{name} must"):
            bad.act(_obs(q, s, sd))
    # the second axis barely moves a feature: T J^T J + L (L = 0) is cut at 1e-10, and with
    # L = I the feed-forward's J^+ at 1e-8 (numpy's default cut-offs would invert both)
    for effort, tiny, step in ((0.0, 2e-5, np.zeros(2)), (1.0, 2e-8, np.array([0.0, 0.5]))):
        agent = OptimalAgent(RLSEstimator(), l=effort, J0=np.diag([2.0, tiny]), dt=T)
        agent.reset(_obs(q, s, sd))
        agent.act(_obs(q, s, sd))
        u = agent.act(_obs(q, s, sd + step))
        assert abs(u[1]) < 1e-3 and abs(u[0]) > 1e-3, u


def test_a_long_dropout_predicts_from_the_oldest_encoders_kept() -> None:
    """Features invalid for longer than the encoder history (feature_delay + MAX_GAP + 1
    frames): the prediction s + J (theta_k - theta_seen) uses the oldest reading kept."""
    J0, T, d = np.eye(2), 1 / 30, 1
    agent = GaussNewtonAgent(RLSEstimator(), 1.0, J0=J0, dt=T, feature_delay=d)
    s, sd = np.array([5.0, 5.0]), np.zeros(2)
    qs = [np.array([0.01 * k, -0.02 * k]) for k in range(41)]
    agent.reset(_obs(qs[0], s, sd), {"features_valid": True})
    agent.act(_obs(qs[0], s, sd), {"features_valid": True})
    for k in range(1, 41):
        u = agent.act(_obs(qs[k], s, sd), {"features_valid": False})
    oldest = qs[40 - (d + MAX_GAP)]  # the history holds the last d + MAX_GAP + 1 frames
    np.testing.assert_allclose(u, -(s - sd + J0 @ (qs[40] - oldest)), rtol=1e-12)
    agent.act(_obs(qs[40], s + 1.0, sd), {"features_valid": True})  # no secant spans the gap
    np.testing.assert_array_equal(agent.estimator.J, J0)
    for gap in (MAX_GAP + d, MAX_GAP + d + 1):  # the last frame kept, and one beyond
        agent.reset(_obs(qs[0], s, sd), {"features_valid": True})
        agent.act(_obs(qs[0], s, sd), {"features_valid": True})
        for k in range(1, gap):
            agent.act(_obs(qs[k], s, sd), {"features_valid": False})
        agent.act(_obs(qs[gap], s + 1.0, sd), {"features_valid": True})
        updates = agent.estimator.n_updates
        assert updates == (1 if gap <= MAX_GAP + d else 0), (gap, updates)


def _jump_limit(agent: ModelFreeAgent) -> float:
    """The agent's feature-jump threshold for the current episode."""
    guard = next(stage for stage in agent.stages if isinstance(stage, JumpGuard))
    return guard.limit_px(agent._state, agent._n_features)


def test_thresholds_follow_the_measured_noise() -> None:
    """With a measured pixel noise sigma, a feature difference has noise n = sigma sqrt(2 m)
    (m features): the jump threshold is at least 4 n, min_step the joint step moving the
    features at least 3 n (or min_step_px) along J0's most sensitive axis."""
    J0 = np.array([[20.0, 0.0], [0.0, 5.0], [1.0, 0.0], [0.0, 1.0]])  # m = 4, n = 2
    agent = GaussNewtonAgent(RLSEstimator(), J0=J0, min_step_px=5.0)
    agent.reset(_obs(np.zeros(2), np.zeros(4), np.zeros(4)))
    state = agent._state
    state.noise_px = 2.0
    state.excitation(J0)
    n = 2.0 * np.sqrt(2 * 4)
    assert _jump_limit(agent) == pytest.approx(4 * n)
    assert state.estimator.min_step == pytest.approx(3 * n / np.linalg.norm(J0[:, 0]))
    state.noise_px = 0.0
    state.excitation(J0)
    assert _jump_limit(agent) == 5.0
    assert state.estimator.min_step == pytest.approx(5.0 / np.hypot(20, 1))
    small = GaussNewtonAgent(RLSEstimator(), J0=np.diag([0.5, 0.2]), min_step_px=5.0)
    small.reset(_obs(np.zeros(2), np.zeros(2), np.zeros(2)))
    assert small.estimator.min_step == pytest.approx(10.0)  # 5 px / 0.5 px per unit
    blind = GaussNewtonAgent(RLSEstimator(), J0=np.zeros((2, 2)), min_step_px=5.0)
    blind.reset(_obs(np.zeros(2), np.zeros(2), np.zeros(2)))  # no axis moves a feature
    assert blind.estimator.min_step == RLSEstimator().min_step  # left as it was


def _feature_jumps(agent: GaussNewtonAgent, frames: list[tuple[np.ndarray, np.ndarray]]) -> int:
    """Feed (encoders, features) frames with a static goal at 0; the feature jumps counted."""
    agent.reset(_obs(frames[0][0], frames[0][1], np.zeros(2)))
    for q, s in frames:
        agent.act(_obs(q, s, np.zeros(2)))
    return agent._state.memory["jump guard"].n_feature_jumps


def test_a_feature_jump_is_an_innovation_above_its_threshold() -> None:
    """A jump of the features is an innovation ||Delta e - J h_theta|| above jump_px +
    jump_ratio ||J h_theta|| (exactly on it is not one); the motion J predicts never counts,
    however large; each jump counts once, and its update is skipped."""
    J0 = np.array([[10.0, 0.0], [0.0, 10.0]])
    moves = [(np.array([k, -k], float), J0 @ [k, -k] + 100.0) for k in range(6)]
    agent = GaussNewtonAgent(RLSEstimator(), J0=J0, jump_px=1.0, jump_ratio=0.01)
    assert _feature_jumps(agent, moves) == 0  # 14 px per frame, all predicted by J
    q5, s5 = moves[-1]
    on_edge = [*moves, (q5, s5 + [4.0, 0.0])]  # 4 px with no motion: exactly jump_px
    assert _feature_jumps(GaussNewtonAgent(RLSEstimator(), J0=J0, jump_px=4.0), on_edge) == 0
    two = [*moves, (q5, s5 + 20.0), (q5, s5 + 20.0), (q5, s5 + 40.0), (q5, s5 + 40.0)]
    agent = GaussNewtonAgent(RLSEstimator(), J0=J0)
    assert _feature_jumps(agent, two) == 2
    np.testing.assert_array_equal(agent.estimator.J, J0)  # both updates skipped
    back_to_back = [*moves, (q5, s5 + 20.0), (q5, s5 + 40.0)]  # the frame after one is data
    assert _feature_jumps(GaussNewtonAgent(RLSEstimator(), J0=J0), back_to_back) == 1


def test_gauss_newton_default_gain_and_cut_off() -> None:
    """Kp = 0.6/s by default (the thesis's PA10 gain, 5.1.1); a direction of J below rcond x
    its largest singular value gets no command."""
    q, s, sd = np.zeros(2), np.array([10.0, -4.0]), np.zeros(2)
    agent = GaussNewtonAgent(RLSEstimator(), J0=np.eye(2))
    assert agent.kp == 0.6
    agent.reset(_obs(q, s, sd))
    np.testing.assert_allclose(agent.act(_obs(q, s, sd)), -0.6 * s)
    cut = GaussNewtonAgent(RLSEstimator(), J0=np.diag([2.0, 2e-8]))
    cut.reset(_obs(q, s, sd))
    u = cut.act(_obs(q, s, sd))
    assert u[1] == 0.0 and u[0] != 0.0


def test_an_info_without_the_validity_flag_means_valid_features() -> None:
    """``features_valid`` missing from ``info`` (a plain env): the features are used."""
    J0 = np.eye(2)
    frames = [(np.array([k, 0.0]), np.array([2.0 * k, 0.0])) for k in range(4)]  # J = 2 I
    estimates = []
    for info in (None, {}, {"features_valid": True}):
        agent = GaussNewtonAgent(RLSEstimator(), J0=J0)
        agent.reset(_obs(frames[0][0], frames[0][1], np.zeros(2)), info)
        for q, s in frames:
            agent.act(_obs(q, s, np.zeros(2)), info)
        estimates.append(agent.estimator.J)
    assert agent.estimator.n_updates > 0
    np.testing.assert_array_equal(estimates[0], estimates[1])
    np.testing.assert_array_equal(estimates[0], estimates[2])


# -- probing, and the hand-over to the estimator ---------------------------------------------
def _probe_actions(
    agent: GaussNewtonAgent | OptimalAgent,
    J: np.ndarray,
    frames: int,
    dt: float,
    wiggle: Any = lambda k: 0.0,
    moves: bool = True,
    invalid: tuple[int, ...] = (),
    latency: int = 0,
) -> list[np.ndarray]:
    """The first ``frames`` actions of an episode on the plant s_k = J q_{k-latency} + 50
    (q += u dt per frame, unless not ``moves``; the start before frame 0), the features of
    frame k offset by ``wiggle(k)`` px; on the frames ``invalid`` they are not valid (and
    1000 px off)."""
    q = np.zeros(J.shape[1])
    sd = np.zeros(J.shape[0])
    actions: list[np.ndarray] = []
    history = [q.copy()]
    for k in range(frames):
        shown = history[max(k - latency, 0)]
        obs = _obs(q.copy(), J @ shown + 50.0 + wiggle(k) + 1000.0 * (k in invalid), sd)
        info = {"features_valid": k not in invalid}
        if k == 0:
            agent.reset(obs, info)
        actions.append(agent.act(obs, info))
        if moves:
            q = q + actions[-1] * dt
        history.append(q.copy())
    return actions


def test_the_probe_runs_at_the_agents_speed_schedule_and_latency() -> None:
    """The agent's probe: still for feature_delay + 5 frames (the noise measured after the
    latency), then each axis in turn at probe_speed (a scalar for every axis) for probe_frames
    frames and still for settle_frames; then the estimator starts from the probe's J0 and its
    covariance (DQ^T DQ)^-1. The plant has no latency: the probe measures 0 frames against the
    2 told, holds still CONFIRM_FRAMES more to confirm it, warns, and the episode keeps the
    encoders over 0 frames (agents.latency)."""
    J, dt, d, speed = np.array([[100.0, 0.0], [0.0, 50.0]]), 0.1, 2, 0.3
    agent = GaussNewtonAgent(
        RLSEstimator(),
        action_space=spaces.Box(-1.0, 2.0, (2,), np.float64),
        probe_speed=speed,
        probe_frames=3,
        settle_frames=1,
        feature_delay=d,
        dt=dt,
    )
    x, y = [speed, 0.0], [0.0, speed]
    expected = [[0.0, 0.0]] * (d + 5) + [x, x, x, [0.0, 0.0], y, y, y, [0.0, 0.0]]
    expected += [[0.0, 0.0]] * CONFIRM_FRAMES
    with pytest.warns(LatencyWarning, match="delay of 0 frames; the agent was told 2"):
        actions = _probe_actions(agent, J, len(expected) + 1, dt)
    np.testing.assert_allclose(actions[:-1], expected, atol=1e-15)
    assert agent._state.started and np.any(actions[-1] != 0)  # servoing
    np.testing.assert_allclose(agent.estimator.J, J, rtol=1e-9, atol=1e-9)
    dq = np.eye(2) * 3 * speed * dt  # each axis moved 3 frames at 0.3 for 0.1 s
    np.testing.assert_allclose(agent.estimator.P, probe_covariance(dq), rtol=1e-9)
    # the encoders are kept over the latency and the longest gap a secant may span
    assert agent._state.delay == 0 and agent._state.q_hist.maxlen == 0 + MAX_GAP + 1


def test_a_probe_too_small_to_see_grows_up_to_the_high_bound() -> None:
    """A probe move below probe_px is repeated 10x faster at most, up to |high| of the action
    space per axis (2 here, though low is -1), and then taken whatever it moved."""
    J, dt = np.array([[10.0, 0.0], [0.0, 10.0]]), 0.1
    agent = GaussNewtonAgent(
        RLSEstimator(),
        action_space=spaces.Box(-1.0, 2.0, (2,), np.float64),
        probe_px=1e3,  # never reached
        settle_frames=1,
        dt=dt,
    )
    x, y, zero = (lambda v: [v, 0.0]), (lambda v: [0.0, v]), [0.0, 0.0]
    expected = [zero] * 5 + [x(0.2), x(0.2), zero, x(2.0), x(2.0), zero]
    expected += [y(0.2), y(0.2), zero, y(2.0), y(2.0), zero]
    actions = _probe_actions(agent, J, len(expected) + 1, dt)
    np.testing.assert_allclose(actions[:-1], expected, atol=1e-15)
    assert agent._state.started  # done: each axis's last move was at its bound
    dq = np.eye(2) * 2 * 2.0 * dt
    np.testing.assert_allclose(agent.estimator.J, J, rtol=1e-9)
    np.testing.assert_allclose(agent.estimator.P, probe_covariance(dq), rtol=1e-9)


@pytest.mark.parametrize("estimator", ["rls", "broyden", "kalman"])
def test_after_probing_the_estimator_and_thresholds_follow_the_probes_noise(
    estimator: str,
) -> None:
    """The pixel noise the probe measured on its still frames (after the latency) reaches
    the estimator (Broyden's sigma, Kalman's r = 2 sigma^2 and P0 = r (DQ^T DQ)^-1) and the
    thresholds: jump_px = max(jump_px, 4 n), min_step from max(min_step_px, 3 n) with
    n = sigma sqrt(2 m)."""
    J, dt, d = np.array([[100.0, 0.0], [0.0, 100.0]]), 0.1, 1
    made = {"rls": RLSEstimator(), "broyden": BroydenEstimator(), "kalman": KalmanEstimator()}
    agent = GaussNewtonAgent(
        made[estimator], probe_speed=0.3, min_step_px=1.0, feature_delay=d, dt=dt
    )

    def wiggle(k: int) -> float:  # +-a on the still frames after the latency: sigma = 1 px
        if k < d:
            return 40.0  # before the latency: not part of the noise
        return np.sqrt(0.5) * (-1.0) ** k if k < d + 5 else 0.0

    frames = d + 5 + 2 * 5 + 1  # still, two blocks of 2 + 3 frames, the hand-over
    actions = _probe_actions(agent, J, frames, dt, wiggle, latency=d)
    assert agent._state.started and np.any(actions[-1] != 0)
    est, sigma, n = agent.estimator, 1.0, 1.0 * np.sqrt(2 * 2)
    np.testing.assert_allclose(est.J, J, rtol=1e-9)
    P0 = probe_covariance(np.eye(2) * 2 * 0.3 * dt)
    if estimator == "rls":
        np.testing.assert_allclose(est.P, P0, rtol=1e-9)
    elif estimator == "broyden":
        assert est.sigma_px == pytest.approx(sigma)
    else:
        assert est.r == pytest.approx(2 * sigma**2)
        np.testing.assert_allclose(est.P, 2 * sigma**2 * P0, rtol=1e-9)
    assert _jump_limit(agent) == pytest.approx(max(5.0, 4 * n))
    assert est.min_step == pytest.approx(max(1.0, 3 * n) / 100.0)


def test_a_probe_that_moved_nothing_leaves_the_estimators_default_covariance() -> None:
    """Encoders that never change (a blocked robot): the probe's J0 is zero and its
    covariance infinite, so the estimator starts from J0 with its own default P0."""
    agent = GaussNewtonAgent(RLSEstimator(p0=7.0), probe_speed=0.3, settle_frames=1)
    actions = _probe_actions(agent, np.eye(2), 5 + 2 * 3 + 1, 0.1, moves=False)
    assert agent._state.started
    np.testing.assert_array_equal(agent.estimator.J, np.zeros((2, 2)))
    np.testing.assert_array_equal(agent.estimator.P, 7.0 * np.eye(2))
    np.testing.assert_array_equal(actions[-1], np.zeros(2))  # J = 0: nothing to servo on


def test_a_target_jump_is_measured_from_the_last_smooth_step() -> None:
    """target_jump: the step s*_k - s*_{k-1} against the last smooth one (zero at first),
    beyond jump_px + 2 x its length; a smooth step is kept as the reference, a candidate jump
    is not (the next step decides it, agents.controllers.target_step_kind); jump_px None
    never jumps."""
    memory = SimpleNamespace(prev_step=None, pending_step=None)
    assert not target_jump(np.array([3.0, 4.0]), memory, 5.0)  # |step - 0| = 5: not above
    np.testing.assert_array_equal(memory.prev_step, [3.0, 4.0])
    assert not target_jump(np.array([3.0, 18.9]), memory, 5.0)  # 14.9 < 5 + 2 x 5: kept
    np.testing.assert_array_equal(memory.prev_step, [3.0, 18.9])
    assert target_jump(np.array([3.0, 62.5]), memory, 5.0)  # 43.6 > 5 + 2 x 19.1: a jump
    np.testing.assert_array_equal(memory.prev_step, [3.0, 18.9])  # ... not kept
    assert not target_jump(np.array([3.0, 19.0]), memory, 5.0)  # measured from [3, 18.9]
    first = SimpleNamespace(prev_step=None, pending_step=None)
    assert target_jump(np.array([0.0, 5.1]), first, 5.0) and first.prev_step is None
    never = SimpleNamespace(prev_step=None, pending_step=None)
    for step in ([0.0, 100.0], [-300.0, 0.0]):
        assert not target_jump(np.array(step), never, None)
        np.testing.assert_array_equal(never.prev_step, step)


def test_the_probe_reads_a_block_only_on_a_frame_with_valid_features() -> None:
    """A frame without valid features where a block's change is due: the probe waits still
    for the next valid one (the invalid frame's features are never read)."""
    J, dt = np.array([[100.0, 0.0], [0.0, 50.0]]), 0.1
    agent = GaussNewtonAgent(RLSEstimator(), probe_speed=0.3, settle_frames=1, dt=dt)
    x, y, zero = [0.3, 0.0], [0.0, 0.3], [0.0, 0.0]
    expected = [zero] * 5 + [x, x, zero, zero, y, y, zero]  # frame 8 is not valid: waits
    actions = _probe_actions(agent, J, len(expected) + 1, dt, invalid=(2, 8))
    np.testing.assert_allclose(actions[:-1], expected, atol=1e-15)
    assert agent._state.started
    np.testing.assert_allclose(agent.estimator.J, J, rtol=1e-9)


@pytest.mark.parametrize("delay", [0, 2])
def test_a_target_jump_is_no_velocity_and_holds_the_stage_over_the_latency(delay: int) -> None:
    """s* jumping by 50 px in one frame: for the feature_delay frames in which the features
    still show the old optics the stage is held (zero velocity), then the law servoes on the
    new s* with no dynamic term; each jump is counted."""
    J, kp = np.diag([2.0, 4.0]), 0.5
    agent = GaussNewtonAgent(BroydenEstimator(), kp, J0=J, feature_delay=delay)
    q, s, sd = np.zeros(2), np.array([10.0, -4.0]), np.zeros(2)
    agent.reset(_obs(q, s, sd))
    for _ in range(2):
        agent.act(_obs(q, s, sd))
    for jumps in (1, 2):
        sd = sd + np.array([50.0, 1.0])
        held = [agent.act(_obs(q, s, sd)) for _ in range(delay)]
        assert not np.any(held)  # zero velocity (none held without latency)
        u = agent.act(_obs(q, s, sd))
        np.testing.assert_allclose(u, -kp * np.linalg.solve(J, s - sd), rtol=1e-12)
        assert agent._state.memory["jump guard"].n_target_jumps == jumps
        agent.act(_obs(q, s, sd))  # the target still again


def _square(size: float, turn_deg: float, shift: tuple[float, float]) -> np.ndarray:
    """Four points: a square of half-width ``size`` about (200, 200), turned and shifted."""
    a = np.deg2rad(turn_deg)
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * size
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (corners @ R.T + 200.0 + np.array(shift)).ravel()


def test_max_turn_servoes_a_static_target_on_the_goal_turned_to_within_it() -> None:
    """Points turned 90 deg from a static goal, max_turn_deg = 30: the law servoes on the
    goal turned by 60 deg about its centroid; on a moving target on s* itself. Features that
    are not x, y pairs are refused."""
    kp, T = 0.5, 0.05
    sd, s = _square(50.0, 0.0, (0.0, 0.0)), _square(50.0, 90.0, (10.0, 5.0))
    agent = GaussNewtonAgent(
        BroydenEstimator(), kp, J0=np.eye(8), dt=T, max_turn_deg=30, predictor=False
    )
    agent.reset(_obs(np.zeros(8), s, sd))
    u = agent.act(_obs(np.zeros(8), s, sd))
    np.testing.assert_allclose(u, -kp * (s - _square(50.0, 60.0, (0.0, 0.0))), atol=1e-9)
    sd1 = sd + 0.5  # the target moves: the dynamic law on s*
    u = agent.act(_obs(np.zeros(8), s, sd1))
    np.testing.assert_allclose(u, -kp * (s - sd1 - 0.5), atol=1e-9)
    odd = GaussNewtonAgent(BroydenEstimator(), kp, J0=np.eye(3), max_turn_deg=30)
    with pytest.raises(ValueError, match="turn-limited goal needs point features"):
        odd.reset(_obs(np.zeros(3), s[:3], sd[:3]))


@pytest.mark.parametrize("make", [GaussNewtonAgent, OptimalAgent])
def test_flip_sweeps_once_the_error_stays_non_affine(make: Any) -> None:
    """An error that stays wholly non-affine (6 px) for AVERAGE_FRAMES frames at a static
    target, flip_px = 1: the agent leaves its law for the tilt sweep at SWEEP_RATE while it
    servoes the similarity part of the error at the law's gain (Kp, 1/s for the optimal law,
    which has none); until then, and with flip_px None, the law."""
    rng = np.random.default_rng(3)
    J = rng.normal(0.0, 50.0, (8, 6))
    sd = _square(50.0, 0.0, (0.0, 0.0))
    e = np.array([3.0, 0.0, -3.0, 0.0, 3.0, 0.0, -3.0, 0.0])  # no affine map explains it
    q, s = np.zeros(6), sd + e
    sweeps, plain = make(BroydenEstimator(), J0=J, flip_px=1.0), make(BroydenEstimator(), J0=J)
    for agent in (sweeps, plain):
        agent.reset(_obs(q, s, sd))
    for _ in range(14):
        np.testing.assert_allclose(sweeps.act(_obs(q, s, sd)), plain.act(_obs(q, s, sd)))
    u = sweeps.act(_obs(q, s, sd))
    flip = sweeps._state.memory["tilt sweep"]
    assert flip.phase == "sweep" and not np.allclose(u, plain.act(_obs(q, s, sd)))
    assert float(flip.v @ u) == pytest.approx(SWEEP_RATE)  # along the tilt
    sim = displacement_basis(s, False)
    kp = getattr(sweeps, "kp", 1.0)
    np.testing.assert_allclose(sim.T @ J @ u, -kp * sim.T @ e, atol=1e-9)
    wrong = GaussNewtonAgent(BroydenEstimator(), np.ones(3), J0=J, flip_px=1.0)  # 3 of 6
    with pytest.raises(ValueError, match=r"^kp must be a finite scalar"):
        wrong.reset(_obs(q, s, sd))  # refused when the episode starts, not at the sweep
