"""Learning from images: ``uvs_gym.wrappers.ImageObservation`` (the raw camera view, no
overlay, at a small size, in the goal Dict) and SB3 on it (docs/images.md)."""

from __future__ import annotations

import warnings
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import uvs_gym
from tests.conftest import ROOT
from uvs_gym.wrappers import ImageObservation

POINT_ID = "uvs_gym/MicroPosition-v0"
SHAPE_ID = "uvs_gym/PA10ShapeAlign-v0"


def make(
    env_id: str = POINT_ID, image_size: Any = (84, 84), delayed: bool = True, **kwargs: Any
) -> ImageObservation:
    kwargs = {"render_mode": "rgb_array", "render_overlay": False, **kwargs}
    return ImageObservation(gym.make(env_id, **kwargs), image_size, delayed)


@pytest.mark.parametrize("env_id", [POINT_ID, SHAPE_ID])
def test_the_image_key_is_channel_last_uint8_at_image_size(env_id: str) -> None:
    env = make(env_id, image_size=(96, 64))  # (W, H), as every size of the envs
    inner = env.env.unwrapped.observation_space
    space = env.observation_space
    assert isinstance(space, spaces.Dict)
    assert space["image"] == spaces.Box(0, 255, (64, 96, 3), dtype=np.uint8)
    assert {k: v for k, v in space.spaces.items() if k != "image"} == inner.spaces
    obs, _ = env.reset(seed=0)
    step, *_ = env.step(env.action_space.sample())
    for o in (obs, step):
        assert o["image"].dtype == np.uint8 and o["image"].shape == (64, 96, 3)
        assert space.contains(o)
        assert o["image"].std() > 0  # a picture, not a blank
    env.close()


def test_the_image_is_the_raw_camera_view_without_the_overlay() -> None:
    full = make(POINT_ID, image_size=(640, 480), latency_frames=0)  # the sensor's own size
    small = make(POINT_ID, latency_frames=0)
    raw = full.env.unwrapped
    for env in (full, small):
        env.reset(seed=4)
        env.action_space.seed(4)
    for _ in range(3):
        action = full.action_space.sample()
        obs, *_ = full.step(action)
        obs_small, *_ = small.step(action)
        view = raw.view("sensor", overlay=False)
        np.testing.assert_array_equal(obs["image"], view)
        np.testing.assert_array_equal(obs["image"], raw.camera_image())
        area = cv2.resize(view, (84, 84), interpolation=cv2.INTER_AREA)
        np.testing.assert_array_equal(obs_small["image"], area)
        # the overlay draws s (dots) and s* (crosses) over a few px around each: the image
        # differs from it there, and nowhere else
        marked = raw.view("sensor", overlay=True)
        rows, cols = np.nonzero(np.any(marked != obs["image"], axis=2))
        points = np.concatenate([obs["achieved_goal"], obs["desired_goal"]]).reshape(-1, 2)
        near = np.hypot(cols[:, None] - points[:, 0], rows[:, None] - points[:, 1])
        reach = 2 * (480 // 48) + 4  # the cross's length at 480 rows
        assert len(rows) > 0 and np.all(near.min(axis=1) <= reach)
        assert np.all(near.min(axis=0) <= 3)  # every mark is drawn
    full.close()
    small.close()


@pytest.mark.parametrize("latency", [0, 2, 3])
def test_the_image_is_the_frame_the_features_were_measured_on(latency: int) -> None:
    """Latency and dropouts delay and hold the image as they do the features: with exact
    (noise-free) features, the frame whose features ``achieved_goal`` holds is the image."""
    env = make(POINT_ID, latency_frames=latency, dropout_prob=0.4, noise_px=0.0)
    current = make(POINT_ID, latency_frames=latency, dropout_prob=0.4, noise_px=0.0, delayed=False)
    raw = env.unwrapped

    def frame() -> tuple[np.ndarray, np.ndarray]:
        view = cv2.resize(raw.view("sensor", overlay=False), (84, 84), interpolation=cv2.INTER_AREA)
        return raw.true_features(), view

    obs, _ = env.reset(seed=2)
    current.reset(seed=2)
    env.action_space.seed(2)
    frames, held = [frame()], 0
    for t in range(1, 26):
        action = env.action_space.sample()
        obs, _, terminated, truncated, info = env.step(action)
        obs_now, *_ = current.step(action)
        frames.append(frame())
        (k,) = {i for i, (s, _) in enumerate(frames) if np.array_equal(s, obs["achieved_goal"])}
        np.testing.assert_array_equal(obs["image"], frames[k][1])
        np.testing.assert_array_equal(obs_now["image"], frames[t][1])  # delayed=False: now
        assert k == (max(t - latency, 0) if info["features_valid"] else k)
        held += not info["features_valid"]
        assert not (terminated or truncated)
    assert held >= 3  # dropouts were held
    env.close()
    current.close()


def test_same_seed_same_images() -> None:
    def images(seed: int) -> list[np.ndarray]:
        env = make(POINT_ID)
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        out = [obs["image"]]
        for _ in range(4):
            obs, *_ = env.step(env.action_space.sample())
            out.append(obs["image"])
        env.close()
        return out

    first, again, other = images(7), images(7), images(8)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(first[0], other[0])  # the seed sets the start, as in the env


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_sb3_check_env_passes(env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env

    env = make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)  # the goal-env checks included: compute_reward is the env's
    advice = [str(w.message) for w in caught]
    # only the documented advice on physical-unit actions; nothing about the image
    assert all("normalized Box action space" in m for m in advice), advice
    env.close()


def test_reward_is_the_envs_compute_reward() -> None:
    env = make(POINT_ID, reward_type="sparse", success_px=5.0)
    env.reset(seed=0)
    obs, reward, *_, info = env.step(env.action_space.sample())
    assert reward == env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info)
    goals = np.stack([obs["desired_goal"], obs["desired_goal"] + 10.0])
    np.testing.assert_array_equal(
        env.compute_reward(goals, obs["desired_goal"], [info, info]), [0.0, -1.0]
    )
    env.close()


@pytest.mark.parametrize("size", [(84,), (0, 84), (84, -1), (84.0, 84), (True, 84), "84", None])
def test_a_bad_image_size_is_a_value_error_naming_it(size: Any) -> None:
    with pytest.raises(ValueError, match="image_size"):
        make(POINT_ID, image_size=size)


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"render_mode": None}, "render_mode"),
        ({"render_mode": "depth_array"}, "render_mode"),
        ({"render_overlay": True}, "render_overlay"),
    ],
)
def test_an_env_without_the_raw_rgb_view_is_a_value_error_naming_why(
    kwargs: dict[str, Any], named: str
) -> None:
    with pytest.raises(ValueError, match=named):
        make(POINT_ID, **kwargs)


def test_delayed_must_be_a_bool() -> None:
    with pytest.raises(ValueError, match="delayed"):
        make(POINT_ID, delayed="yes")  # type: ignore[arg-type]


def test_a_non_goal_observation_is_a_value_error() -> None:
    env = gym.wrappers.FlattenObservation(gym.make(POINT_ID, render_mode="rgb_array"))
    with pytest.raises(ValueError, match="goal Dict"):
        ImageObservation(env)


def test_ppo_learns_from_the_image_and_the_goal_only() -> None:
    """docs/images.md's recipe, run for 256 PPO steps: ``MultiInputPolicy`` runs SB3's
    CnnPolicy network (NatureCNN) on the image; the policy reads the image and s*, never s."""
    import torch as th

    th.set_num_threads(1)
    guide = (ROOT / "docs" / "images.md").read_text()
    code = guide.split("```python\n", 1)[1].split("```", 1)[0]
    assert code.count("model.learn(100_000)") == 1
    namespace: dict[str, Any] = {}
    exec(code.replace("model.learn(100_000)", "model.learn(256)"), namespace)
    model, env = namespace["model"], namespace["env"]
    assert isinstance(env, ImageObservation) and model.num_timesteps == 256
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)

    def mean_action(o: dict[str, np.ndarray]) -> np.ndarray:
        tensor, _ = model.policy.obs_to_tensor(o)
        with th.no_grad():
            return model.policy.get_distribution(tensor).distribution.mean.numpy()

    before = mean_action(obs)
    at_goal = {**obs, "achieved_goal": obs["desired_goal"]}
    np.testing.assert_array_equal(before, mean_action(at_goal))
    assert not np.array_equal(before, mean_action({**obs, "desired_goal": obs["achieved_goal"]}))
    assert not np.array_equal(before, mean_action({**obs, "image": 255 - obs["image"]}))
    env.close()


def test_the_extractor_reads_only_its_keys_with_vectors_scaled_to_their_bounds() -> None:
    import torch as th

    from agents.sb3.image_features import ImageGoalExtractor

    space = make(POINT_ID).observation_space
    assert isinstance(space, spaces.Dict)
    extractor = ImageGoalExtractor(space, keys=("observation", "desired_goal"))
    assert set(extractor.extractors) == {"observation", "desired_goal"}
    low, high = space["desired_goal"].low, space["desired_goal"].high
    sample = {k: th.as_tensor(v[None], dtype=th.float32) for k, v in space.sample().items()}
    order = list(extractor.extractors)  # the features in this key order, each flattened
    start = sum(space[k].shape[0] for k in order[: order.index("desired_goal")])
    for value, scaled in ((low, -1.0), (high, 1.0), ((low + high) / 2, 0.0)):
        sample["desired_goal"] = th.as_tensor(value[None], dtype=th.float32)
        features = extractor(sample).numpy()[0]
        assert features.shape == (space["observation"].shape[0] + len(low),)
        np.testing.assert_allclose(features[start : start + len(low)], scaled, atol=1e-6)
    with pytest.raises(ValueError, match="keys"):
        ImageGoalExtractor(space, keys=("image", "goal"))
    unbounded = spaces.Dict({"x": spaces.Box(-np.inf, np.inf, (2,))})
    with pytest.raises(ValueError, match="'x'"):
        ImageGoalExtractor(unbounded, keys=("x",))
