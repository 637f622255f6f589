"""The PA10 camera bumped mid-episode (``camera_bump``): the view moves, the calibration not."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
import pytest

import agents
import uvs_gym
from agents.runner import run_episode

gym.register_envs(uvs_gym)
ALIGN, TRAJECTORY = "uvs_gym/PA10ShapeAlign-v0", "uvs_gym/PA10Trajectory-v0"
BUMP = (0.5, 10.0, 0.02)


def dark_centroid(image: np.ndarray) -> np.ndarray:
    ys, xs = np.nonzero(cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) < 128)
    return np.array([xs.mean(), ys.mean()])


def outline_centroid(u: object) -> np.ndarray:
    px = u.task.outline_pixels(u.data).astype(np.float32)  # type: ignore[attr-defined]
    m = cv2.moments(px)
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])


def test_the_camera_moves_at_the_bump_and_the_calibration_does_not() -> None:
    env = gym.make(ALIGN, camera_bump=BUMP, render_mode="rgb_array", render_overlay=False)
    still = gym.make(ALIGN)
    env.reset(seed=3)
    still.reset(seed=3)
    u, home = env.unwrapped, env.unwrapped.task.camera
    calibration = u.calibration
    zero = np.zeros(3)
    for _ in range(14):  # 0.47 s: before the bump
        env.step(zero)
        still.step(zero)
    assert u.task.camera is home
    np.testing.assert_array_equal(
        u.task.true_features(u.data), still.unwrapped.task.true_features(still.unwrapped.data)
    )
    _, _, _, _, info = env.step(zero)  # frame 15, t = 0.5 s: bumped
    moved = u.task.camera
    assert moved is not home
    # a 10 deg turn about the optical axis and 2 cm along its x axis, as documented
    turn = np.rad2deg(np.arctan2(*(moved.R @ home.R.T)[[1, 0], 0]))
    assert turn == pytest.approx(-10.0)
    np.testing.assert_allclose(moved.position - home.position, 0.02 * home.R[0], atol=1e-12)
    assert u.calibration is calibration and np.array_equal(calibration.R, home.R)
    # model features and rendering both come from the bumped camera
    gap = np.linalg.norm(info["true_error_px"] - still.step(zero)[4]["true_error_px"])
    assert gap > 5.0
    assert np.linalg.norm(dark_centroid(env.render()) - outline_centroid(u)) < 0.5
    env.reset(seed=3)  # the next episode starts with the camera at home again
    assert u.task.camera is home
    np.testing.assert_array_equal(u.model.cam_pos[u.model.camera(home.name).id], home.position)
    env.close()
    still.close()


@pytest.mark.parametrize(
    ("value", "error", "match"),
    [
        ((1.0, 10.0), TypeError, "three numbers"),
        ("soon", TypeError, "three numbers"),
        ((1.0, "10", 0.02), TypeError, "rotation_deg"),
        ((0.0, 10.0, 0.02), ValueError, "time_s"),
        ((1.0, 100.0, 0.02), ValueError, "within"),
        ((1.0, 10.0, np.inf), ValueError, "finite"),
    ],
)
def test_bad_camera_bumps_are_refused(value: object, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        gym.make(ALIGN, camera_bump=value)


def test_a_model_free_agent_aligns_again_after_the_bump() -> None:
    env = gym.make(
        ALIGN, camera_bump=(8.0, 10.0, 0.02), terminate_on_success=False, max_episode_steps=600
    )
    ep = run_episode(env, agents.make("rls-gauss-newton", env), seed=100)
    e, t = np.asarray(ep.true_error_px), np.asarray(ep.time_s)
    assert e[(t > 7.0) & (t < 8.0)].max() < 1.0  # aligned before the bump
    assert e[(t > 8.0) & (t < 8.2)].min() > 10.0  # knocked off by it
    assert e[-30:].max() < 1.0  # aligned again, the calibration never updated


def test_the_tracker_finds_the_marker_again_after_the_bump() -> None:
    # 35 px of image motion: beyond the tracker's 20 px search, within its re-acquisition
    env = gym.make(TRAJECTORY, camera_bump=(1.5, 25.0, 0.06), features="pixels", n_p=1.0)
    obs, _ = env.reset(seed=2)
    u = env.unwrapped
    for _ in range(90):
        obs, _, terminated, _, info = env.step(np.zeros(3))
        assert not terminated and info["features_valid"]
        error = np.abs(obs["achieved_goal"] - u.task.true_features(u.data)).max()
    assert u.task.camera is not u.task.home and error < 0.5
    env.close()


def test_the_study_reports_re_settling_after_the_bump() -> None:
    from agents.study.execute import run_all
    from agents.study.plan import build_plan
    from agents.study.report import camera_bump_table
    from agents.study.summary import summarize

    runs = build_plan(("camera-bump",), ("rls-gauss-newton",))
    assert [list(r.env_kwargs["camera_bump"]) for r in runs] == [[8.0, 10.0, 0.02]]  # TOML: a list
    (episodes,) = run_all(runs, [100])
    row = summarize(runs[0], episodes)
    assert row["success_rate"] == 1.0
    assert 0.5 < row["settling_time_s"] < 12.0  # counted from the bump, not the reset
    assert "| rls-gauss-newton | 100 % [21, 100] |" in camera_bump_table([row])  # Wilson, 1 of 1


def test_an_episode_that_ends_before_the_bump_has_not_settled_again() -> None:
    from agents.study.plan import build_plan
    from agents.study.summary import episode_metrics

    (run,) = build_plan(("camera-bump",), ("rls-gauss-newton",))
    env = gym.make(run.env_id, **run.env_kwargs, max_episode_steps=100)  # ends at 3.3 s
    ep = run_episode(env, agents.make("rls-gauss-newton", env), seed=100)
    metrics = episode_metrics(run, ep)
    assert metrics["settling_time_s"] is None and not metrics["success"]
