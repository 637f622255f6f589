"""PA10ShapeAlign-v0 with ``distractors=N``: look-alike plates fixed in view, never near the
tool plate's start or goal, and the pixel pipeline recognising the taught plate among them."""

from __future__ import annotations

import cv2
import gymnasium as gym
import mujoco
import numpy as np
import pytest

from tests.conftest import checker_warnings
from tests.test_shape_align import true_jacobian_step
from uvs_gym.envs.distractors import CLEARANCE_PX

ENV_ID = "uvs_gym/PA10ShapeAlign-v0"
NEAR_TOP_LEFT = (0.05, 0.03, 0.0, 1.0)  # a teach motion that brings the plate onto look-alike 0


def outline_at(env: gym.Env, q: np.ndarray) -> np.ndarray:
    """The tool plate's outline (px) with the actuated joints at ``q``."""
    u = env.unwrapped
    data = mujoco.MjData(u.model)
    u.task.robot.reset(data, q)
    mujoco.mj_kinematics(u.model, data)
    return u.task.outline_pixels(data)


def gap_px(a: np.ndarray, b: np.ndarray) -> float:
    """Smallest distance (px) between two closed outlines; negative if they overlap."""

    def outside(points: np.ndarray, poly: np.ndarray) -> float:
        contour = poly.astype(np.float32).reshape(-1, 1, 2)
        return min(-cv2.pointPolygonTest(contour, (float(x), float(y)), True) for x, y in points)

    return min(outside(a[::8], b), outside(b[::8], a))


@pytest.mark.parametrize("features", ["model", "pixels"])
def test_env_checkers_with_distractors(features: str) -> None:
    assert checker_warnings(ENV_ID, features=features, distractors=2) == []


def test_distractors_are_fixed_in_view_and_massless() -> None:
    env = gym.make(ENV_ID, distractors=4, render_mode="rgb_array", render_overlay=False)
    plain = gym.make(ENV_ID)
    env.reset(seed=0)
    u = env.unwrapped
    fixed = [i for i in range(u.model.ngeom) if u.model.geom(i).name.startswith("fixed")]
    assert len(fixed) == 4 and not any(u.model.geom_bodyid[fixed])  # on the world body
    assert u.model.nbody == plain.unwrapped.model.nbody
    np.testing.assert_array_equal(u.model.body_mass, plain.unwrapped.model.body_mass)
    before = u.data.geom_xpos[fixed].copy()
    for _ in range(10):
        env.step(np.array([0.1, -0.2, 0.3]))
    np.testing.assert_array_equal(u.data.geom_xpos[fixed], before)  # the arm moves, they stay
    dark = cv2.cvtColor(env.render(), cv2.COLOR_RGB2GRAY) < 128
    for i, px in enumerate(u.task.distractors.outlines):
        assert u.camera.in_image(px, CLEARANCE_PX)
        inside = np.zeros(dark.shape, np.uint8)
        cv2.fillPoly(inside, [np.round(px).astype(np.int32)], 1)
        inside = cv2.erode(inside, np.ones((3, 3), np.uint8))  # off the antialiased edge
        shown = dark[inside.astype(bool)].mean()  # the rendering shows it where projected
        assert shown > (0.75 if i == 3 else 0.995), (i, shown)  # the 4th: behind the forearm
    env.close()


@pytest.mark.parametrize("seed", range(16))
def test_distractors_keep_clear_of_the_plate_at_start_and_goal(seed: int) -> None:
    env = gym.make(ENV_ID, distractors=4, noise_px=0.0)
    env.reset(seed=seed)
    task = env.unwrapped.task
    start = outline_at(env, env.unwrapped.robot.encoders(env.unwrapped.data))
    goal = outline_at(env, task.taught_q)
    for px in task.distractors.outlines:
        assert gap_px(start, px) > CLEARANCE_PX - 1.0
        assert gap_px(goal, px) > CLEARANCE_PX - 1.0
    env.close()


def test_a_start_or_goal_on_a_distractor_is_refused() -> None:
    plain = gym.make(ENV_ID, noise_px=0.0)
    plain.reset(seed=0, options={"teach_motion": NEAR_TOP_LEFT})  # fine without look-alikes
    near = plain.unwrapped.task.taught_q
    env = gym.make(ENV_ID, distractors=1)
    with pytest.raises(ValueError, match="look-alike"):
        env.reset(options={"teach_motion": NEAR_TOP_LEFT})
    with pytest.raises(ValueError, match="look-alike"):
        env.reset(options={"start_q": near})
    with pytest.raises(ValueError, match="look-alike"):
        env.reset(options={"goal_q": near})
    with pytest.raises(ValueError, match="distractors=4: look-alike 0 is not"):
        gym.make(ENV_ID, distractors=4, K=[[700.0, 0, 160], [0, 1400.0, 120], [0, 0, 1]])


@pytest.mark.parametrize("count", [2, 4])
def test_pixel_pipeline_picks_the_taught_plate_over_an_episode(count: int) -> None:
    """Every frame of a servoed episode measures the tool plate (within 1.5 px of its true
    midpoints, the pipeline's accuracy; a look-alike is over 50 px away), until the goal."""
    env = gym.make(ENV_ID, distractors=count, features="pixels", noise_px=0.0, latency_frames=0)
    obs, info = env.reset(seed=3)
    u = env.unwrapped
    assert u.task.distractors.taught is not None  # taught at the goal, in reset
    for _ in range(45):
        np.testing.assert_allclose(obs["achieved_goal"], u.task.true_features(u.data), atol=1.5)
        obs, _, terminated, _, info = env.step(true_jacobian_step(env, obs))
        assert info["features_valid"]
        if terminated:
            break
    assert info["is_success"]
    env.close()


@pytest.mark.parametrize(
    ("value", "error", "match"),
    [
        (-1, ValueError, "distractors=-1 must be >= 0"),
        (5, ValueError, "distractors=5 must be <= 4"),
        (2.0, TypeError, "distractors=2.0 must be an integer"),
        ("2", TypeError, "distractors='2' must be an integer"),
        (True, TypeError, "distractors=True must be an integer"),
        (None, TypeError, "distractors=None must be an integer"),
    ],
)
def test_bad_distractors_are_refused(value: object, error: type, match: str) -> None:
    with pytest.raises(error, match=match):
        gym.make(ENV_ID, distractors=value)


def test_numpy_integer_distractors_and_zero_change_nothing() -> None:
    a, b = gym.make(ENV_ID, distractors=np.int64(0)), gym.make(ENV_ID)
    assert a.unwrapped.model.ngeom == b.unwrapped.model.ngeom
    np.testing.assert_array_equal(
        a.reset(seed=5)[0]["desired_goal"], b.reset(seed=5)[0]["desired_goal"]
    )
