"""PA10ShapeAlign6D-v0 and the canonical-frame correspondence of bitangent points."""

from __future__ import annotations

import pickle

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.flip import displacement_basis, outside, tilt_direction
from agents.runner import run_episode
from agents.subgoal import in_plane_turn, turn_limited_goal
from tests.conftest import INFO_KEYS, checker_warnings, load_script
from uvs_gym.calibration import Calibration
from uvs_gym.sim.shapes import three_concavity_shape
from uvs_gym.vision import (
    bitangents,
    canonical_mismatch,
    cyclic_mismatches,
    order_by_canonical_frame,
    shape_contour,
)

ENV_ID = "uvs_gym/PA10ShapeAlign6D-v0"
STEPS = 600  # 20 s: the episodes measured below (the study's; the registered limit is 60 s)
OUTLINE = three_concavity_shape().outline * 1e3  # mm
TANGENTS = (bitangents(OUTLINE * 10) / 10).reshape(-1, 2)  # the plate's 6 points, in order


def random_view(rng: np.random.Generator, max_turn: float) -> np.ndarray:
    """A homography: an in-plane turn within +-max_turn rad, a scale, a shift, perspective."""
    a = rng.uniform(-max_turn, max_turn)
    H = np.eye(3)
    H[:2, :2] = rng.uniform(0.5, 2.0) * np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    H[:2, 2] = rng.uniform(-100, 100, 2)
    H[2, :2] = rng.uniform(-1e-3, 1e-3, 2)  # per mm: up to +-12 % across the 240 mm plate
    return H


def apply(H: np.ndarray, points: np.ndarray) -> np.ndarray:
    h = np.column_stack([points, np.ones(len(points))]) @ H.T
    return h[:, :2] / h[:, 2:]


# -- the correspondence -----------------------------------------------------------------------
def test_the_order_survives_homographies_and_turns_up_to_180_deg() -> None:
    """The plate's points seen through random views, listed from a random bitangent (as
    `bitangents` would after a turn), are put back in the taught order."""
    rng = np.random.default_rng(0)
    for _ in range(200):
        truth = apply(random_view(rng, np.pi), TANGENTS)
        shift = int(rng.integers(3))
        seen = np.roll(truth, -2 * shift, axis=0) + rng.normal(0, 0.3, truth.shape)  # 0.3 px
        ordered, mismatch = order_by_canonical_frame(seen, TANGENTS)
        np.testing.assert_allclose(ordered, truth, atol=1.5)
        assert mismatch < 5e-3
        assert np.sort(cyclic_mismatches(seen, TANGENTS))[1] > 20 * max(mismatch, 1e-4)


def test_the_order_survives_the_bitangent_pipeline_on_viewed_outlines() -> None:
    """From the viewed outline itself, listed from any of its bitangents (`bitangents` starts
    at the deepest concavity it sees, which a view need not keep): the canonical frame gives
    back the plate's order."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        H = random_view(rng, np.pi)
        found = np.roll(bitangents(apply(H, OUTLINE)), int(rng.integers(3)), axis=0)
        ordered, _ = order_by_canonical_frame(found, TANGENTS)
        np.testing.assert_allclose(ordered, apply(H, TANGENTS), atol=0.5)


def test_the_mismatch_is_a_projective_invariant_and_bad_input_is_refused() -> None:
    rng = np.random.default_rng(2)
    H = random_view(rng, np.pi)
    assert canonical_mismatch(apply(H, TANGENTS), TANGENTS) < 1e-12
    assert canonical_mismatch(np.roll(TANGENTS, 2, axis=0), TANGENTS) > 1e-2
    with pytest.raises(ValueError, match="k >= 3 bitangents"):
        order_by_canonical_frame(TANGENTS[:4], TANGENTS[:4])
    with pytest.raises(ValueError, match="6 tangent points and taught 8"):
        canonical_mismatch(TANGENTS, np.vstack([TANGENTS, TANGENTS[:2] + 5]))
    with pytest.raises(ValueError, match="finite"):
        order_by_canonical_frame(np.full((6, 2), np.nan), TANGENTS)
    with pytest.raises(ValueError, match="collinear"):
        order_by_canonical_frame(np.column_stack([np.arange(6.0), np.zeros(6)]), TANGENTS)


# -- the contract -----------------------------------------------------------------------------
@pytest.mark.parametrize("features", ["model", "pixels"])
def test_env_checkers(features: str) -> None:
    assert checker_warnings(ENV_ID, features=features) == []


def test_spaces_info_and_the_six_joint_calibration() -> None:
    env = gym.make(ENV_ID, noise_px=0.0)
    obs, info = env.reset(seed=3)
    assert set(info) == INFO_KEYS and env.observation_space.contains(obs)
    assert env.action_space.shape == (6,)
    np.testing.assert_allclose(env.action_space.high, [1, 1, 2, 2, 2 * np.pi, 2 * np.pi])
    assert obs["achieved_goal"].shape == obs["desired_goal"].shape == (12,)
    assert env.spec is not None and env.spec.max_episode_steps == 1800
    u = env.unwrapped
    cal = u.calibration
    assert isinstance(cal, Calibration)
    q = obs["observation"]
    assert cal.jacobian(q).shape == (6, 6)
    assert np.linalg.matrix_rank(cal.jacobian(q)) == 6
    # the calibration's per-point depths are those of the plate's tangent points
    camera_points = u.task._to_world(u.data, u.task._tangents) @ u.camera.R.T + u.camera.t
    np.testing.assert_allclose(cal.depths(q, obs["achieved_goal"]), camera_points[:, 2], atol=1e-9)
    assert u.true_jacobian().shape == (12, 6)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert set(info) == INFO_KEYS
    perturbed = gym.make(ENV_ID, calibration_error=0.1).unwrapped
    perturbed.reset(seed=3)
    ratio = perturbed.calibration.depths(q, obs["achieved_goal"]) / camera_points[:, 2]
    assert ratio[0] in (pytest.approx(0.9), pytest.approx(1.1))
    env.close()


def test_the_taught_pose_is_tilted_and_turned() -> None:
    """The goals differ from the start in all six degrees of freedom: turned within +-90 deg
    about the plate's normal, its normal tilted by up to 25 deg, its centre shifted."""
    env = gym.make(ENV_ID, noise_px=0.0)
    u = env.unwrapped
    body = u.task.scene.plate_body
    centre0, axes0 = u.robot.pose(u.task.start, body)
    turns, tilts, shifts = [], [], []
    for seed in range(30):
        env.reset(seed=seed)
        centre, axes = u.robot.pose(u.task.taught_q, body)
        tilts.append(np.rad2deg(np.arccos(np.clip(axes[:, 2] @ axes0[:, 2], -1, 1))))
        u_seen = axes[:, 0] - (axes[:, 0] @ axes0[:, 2]) * axes0[:, 2]  # u in the start's plane
        turns.append(np.rad2deg(np.arctan2(u_seen @ axes0[:, 1], u_seen @ axes0[:, 0])))
        shifts.append(np.abs(centre - centre0))
    assert max(tilts) < 25.0 + 1e-6 and max(tilts) > 15.0
    assert max(np.abs(turns)) < 90.0 + 25.0 and max(np.abs(turns)) > 60.0  # the tilt adds a bit
    assert np.all(np.max(shifts, axis=0) > 0.02)
    env.close()


def test_seeded_determinism_and_pickle() -> None:
    actions = np.random.default_rng(0).uniform(-0.05, 0.05, (60, 6))

    def rollout(env: gym.Env) -> list:
        out = [env.reset(seed=42)]
        out += [env.step(a) for a in actions]
        return out

    env_a, env_b = gym.make(ENV_ID), gym.make(ENV_ID)
    ra = rollout(env_a)
    assert pickle.dumps(ra) == pickle.dumps(rollout(env_b))
    clone = pickle.loads(pickle.dumps(env_a.unwrapped))
    assert pickle.dumps(rollout(clone)) == pickle.dumps(ra)
    assert not np.allclose(env_a.reset(seed=43)[0]["desired_goal"], ra[0][0]["desired_goal"])


def test_reset_options_and_bad_input() -> None:
    env = gym.make(ENV_ID, noise_px=0.0)
    u = env.unwrapped
    start = u.task.start
    goal = start + np.deg2rad([1, -1, 2, 2, -3, 15])
    obs, _ = env.reset(seed=0, options={"start_q": goal, "goal_q": goal})
    np.testing.assert_allclose(obs["achieved_goal"], obs["desired_goal"], atol=1e-9)
    obs, info = env.reset(seed=1, options={"goal_q": goal})
    np.testing.assert_allclose(obs["observation"], start, atol=1e-12)
    assert info["true_error_px"] > 20.0
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"teach_motion": (0, 0, 0, 1)})
    with pytest.raises(ValueError, match="goal_q"):
        env.reset(options={"goal_q": start + [0, 0.5, 0, 0, 0, 0]})  # 0.4 m away: out of view
    with pytest.raises(ValueError, match=r"start_q=.*6 finite numbers"):
        env.reset(options={"start_q": start[:3]})
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match=r"unknown argument.*teach"):
        gym.make(ENV_ID, teach_motion=1)
    env.close()


# -- features ---------------------------------------------------------------------------------
def test_model_and_pixel_features_agree() -> None:
    """Over seeded starts and goals (turned up to 90 deg, tilted up to 25 deg) and a motion,
    the pipeline's ordered points on the rendering match the model's projection: rms below
    0.5 px, every coordinate within 1.5 px (a wrong order would be off by tens of px)."""
    env = gym.make(ENV_ID, features="pixels", latency_frames=0, terminate_on_success=False)
    u = env.unwrapped
    residuals = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        residuals.append(obs["desired_goal"] - u.task.desired(0.0)[1])
        for _ in range(10):
            true = u.task.true_features(u.data)
            residuals.append(obs["achieved_goal"] - true)
            found = bitangents(shape_contour(u.camera_image()))
            for shift in (1, 2):  # whichever bitangent the pipeline lists first
                residuals.append(u.task.from_segments(np.roll(found, shift, axis=0)) - true)
            obs, *_ = env.step(np.array([0.02, -0.02, 0.05, 0.03, -0.1, 0.2]))
    r = np.array(residuals)
    assert np.sqrt(np.mean(r**2)) < 0.5 and np.abs(r).max() < 1.5
    env.close()


def test_a_model_free_agent_aligns_the_plate() -> None:
    """RLS Gauss-Newton, from the agents' factory, ends below 1 px (model mode, seed 27). With
    the arm's planar defaults (no ``PA10_6DOF`` settings: Kp = 0.6/s, forgetting 0.96, no
    turn-limited sub-goal) it ends 5.6 px off (measured)."""
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=STEPS)
    episode = run_episode(env, agents.make("rls-gauss-newton", env), 27)
    assert episode.failed is None and episode.true_error_px[0] > 50.0
    assert episode.final_true_error_px < 1.0
    env.close()


def test_the_optimal_law_moves_the_tilts_with_its_six_dof_weight() -> None:
    """Seed 4 (model mode): rls-optimal with the 6-DOF default L = 4 ends 0.26 px off; with
    the planar arm's L = 400 the tilts (2-12 px/rad) barely move and it ends 8.8 px off."""
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=STEPS)
    six_dof = run_episode(env, agents.make("rls-optimal", env), 4)
    planar = run_episode(env, agents.make("rls-optimal", env, l=400.0), 4)
    assert six_dof.final_true_error_px < 0.5 and planar.final_true_error_px > 3.0
    env.close()


def test_the_planar_transport_aligns_where_the_estimate_left_in_place_does_not() -> None:
    """Seed 362 (model mode): RLS Gauss-Newton with its estimate carried along by the plate's
    homography fields (``planar_points``, the 6-DOF default) ends 0.12 px off; the same agent
    with the estimate left where it was learnt, 12.9 px (measured)."""
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=STEPS)
    carried = run_episode(env, agents.make("rls-gauss-newton", env), 362)
    left = run_episode(env, agents.make("rls-gauss-newton", env, planar_points=False), 362)
    assert carried.final_true_error_px < 0.5 and left.final_true_error_px > 5.0
    env.close()


def test_the_sub_goal_limits_the_turn_left_to_the_law() -> None:
    """The turn-limited goal is s* turned about its centroid so that max_turn is left, and
    s* itself within it; the turn is recovered from rotated, shifted and scaled points."""
    rng = np.random.default_rng(4)
    for _ in range(50):
        goal = rng.uniform(50, 250, 12)
        phi = rng.uniform(-np.pi * 0.95, np.pi * 0.95)
        c, s_ = np.cos(phi), np.sin(phi)
        points = goal.reshape(-1, 2)
        seen = ((points - points.mean(0)) @ np.array([[c, s_], [-s_, c]]) * 0.8 + 7.0).ravel()
        assert in_plane_turn(seen, goal) == pytest.approx(phi, abs=1e-9)
        limited = turn_limited_goal(seen, goal, np.deg2rad(20))
        left = in_plane_turn(seen, limited)
        assert abs(left) == pytest.approx(min(abs(phi), np.deg2rad(20)), abs=1e-9)
        np.testing.assert_allclose(limited.reshape(-1, 2).mean(0), points.mean(0), atol=1e-9)
    assert turn_limited_goal(goal, goal, 0.1) is goal


def test_sb3_runs_its_shipped_model_on_the_6dof_task() -> None:
    """The shipped 6-DOF policy brings the six tangent points most of the way: from about
    200 px to below 10 % of the start error in 5 s (it does not reach 1 px)."""
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=150)
    episode = run_episode(env, agents.make("sb3", env), seed=1)
    assert episode.failed is None and not episode.features_lost
    assert episode.true_error_px[-1] < 0.1 * episode.true_error_px[0]


def test_a_stall_at_the_mirrored_tilt_is_swept_through() -> None:
    """Seed 16 (model mode): without the sweep RLS Gauss-Newton stalls 2.7 px off, its
    plate's normal 38 deg from the goal's where the taught tilt is 16 deg (the mirror); with
    it, 0.2 px."""
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=STEPS)
    u = env.unwrapped
    body = u.task.scene.plate_body
    finals, normals_off = [], []
    for flip_px in (None, 1.5):
        agent = agents.make("rls-gauss-newton", env, flip_px=flip_px)
        episode = run_episode(env, agent, 16)
        goal = u.robot.pose(u.task.taught_q, body)[1][:, 2]
        start = u.robot.pose(u.task.start, body)[1][:, 2]
        end = u.robot.pose(episode.q[-1], body)[1][:, 2]
        finals.append(episode.final_true_error_px)
        normals_off.append((np.arccos(end @ goal), np.arccos(start @ goal)))
    (off, tilt), _ = normals_off
    assert finals[0] > 1.5 and off > 1.5 * tilt  # stalled at the mirror
    assert finals[1] < 1.0 and agent._state.memory["tilt sweep"].phase == "done"
    env.close()


def test_displacements_of_similarities_affinities_and_the_tilt_direction() -> None:
    """A similarity's point motion lies in the 4-D basis, a stretch only in the affine one, a
    projective (perspective) motion in neither; the sweep's direction moves no similarity and
    is, among those directions, the one that cuts the non-affine error fastest."""
    rng = np.random.default_rng(5)
    points = rng.uniform(50, 250, (6, 2))
    s = points.ravel()
    sim, aff = displacement_basis(s, False), displacement_basis(s, True)
    c = points - points.mean(0)
    turn = np.column_stack([-c[:, 1], c[:, 0]]).ravel() + 3.0
    stretch = (c * [1.3, 1.0]).ravel()
    H = np.array([[1.0, 0, 0], [0, 1, 0], [2e-3, 1e-3, 1]])
    h = np.column_stack([points, np.ones(6)]) @ H.T
    perspective = (h[:, :2] / h[:, 2:] - points).ravel()
    assert np.linalg.norm(outside(sim, turn)) < 1e-9
    assert np.linalg.norm(outside(sim, stretch)) > 1.0 > 1e6 * np.linalg.norm(outside(aff, stretch))
    assert np.linalg.norm(outside(aff, perspective)) > 1.0  # px
    J = np.column_stack([sim @ rng.normal(size=4) for _ in range(4)] + [stretch, perspective])
    e = 0.01 * perspective + sim @ rng.normal(size=4)
    v = tilt_direction(sim, aff, J, e)
    assert np.linalg.norm(sim.T @ J @ v) < 1e-9 and abs(np.linalg.norm(v) - 1) < 1e-12
    null = np.linalg.svd(sim.T @ J)[2][4:].T  # every direction that moves no similarity
    others = null @ rng.normal(size=(2, 20))
    others /= np.linalg.norm(others, axis=0)
    rate = outside(aff, J @ others).T @ outside(aff, e)  # d/dt of ||non-affine e||^2 / 2
    assert outside(aff, J @ v) @ outside(aff, e) <= rate.min() + 1e-9 < 0.0


def test_the_true_jacobian_reference_reads_the_truth_and_the_cli_refuses_bad_input(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """scripts/held_out_6dof.py: its reference row servoes rls-gauss-newton's law on the env's
    true Jacobian. On seed 46 the estimate stalls 2.9 px off while the truth aligns (measured),
    so a reference that read anything but the truth at every frame would fail here."""
    script = load_script("held_out_6dof")
    env = gym.make(ENV_ID, terminate_on_success=False, max_episode_steps=script.STEPS)
    reference = script.make_agent(script.REFERENCE, env)
    estimated = run_episode(env, agents.make("rls-gauss-newton", env), 46)
    true = run_episode(env, reference, 46)
    assert estimated.final_true_error_px > 2.0 and true.final_true_error_px < 1.0
    np.testing.assert_array_equal(reference.estimator.J, env.unwrapped.true_jacobian())
    env.close()
    for argv, message in (
        (["--seeds", "5", "5"], "is empty"),
        (["--agents", "nobody"], "unknown agent 'nobody'"),
        (["--agents"], "no agents"),
    ):
        with pytest.raises(SystemExit):
            script.main(argv)
        assert message in capsys.readouterr().err
