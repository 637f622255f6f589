"""Specs and copies, as the env docstrings and docs/api.md describe them: ``env.spec.to_json()``
works for every argument of every ID (custom references included) and ``gym.make`` of the
spec read back makes the same env; ``copy.deepcopy`` and ``pickle`` give a fresh env."""

from __future__ import annotations

import copy
import json
import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.envs.registration import EnvSpec

import uvs_gym
from uvs_gym.envs.base import json_form
from uvs_gym.trajectories import ReferencePath, polyline

PA10 = {
    "image_size": (400, 300),
    "K": np.array([[1150.0, 0, 199.5], [0, 1150.0, 149.5], [0, 0, 1]]),
}
MICRO = {"image_size": (480, 360), "zoom": 2.0, "zoom_schedule": np.array([[0.1, 3.0]])}
COMMON = {
    "features": "pixels",
    "noise_px": 0.5,
    "latency_frames": 2,
    "reward_type": "sparse",
    "success_px": 2.0,
    "render_mode": "rgb_array",
    "render_camera": "scene",
    "render_overlay": False,
    "render_size": (240, 180),
    "calibration_error": 0.1,
    "dropout_prob": 0.1,
}


def _box(cx: float, cy: float, half: float) -> ReferencePath:
    """A closed square of one's own, made from waypoints (an ndarray)."""
    corners = np.array([[-1, -1], [-1, 1], [1, 1], [1, -1], [-1, -1]], dtype=float)
    return polyline(np.array([cx, cy]) + half * corners, name="box")


# Per ID, the argument sets that give every argument a value other than its default: the
# trajectory IDs need two, as reference_size sizes the named references only.
VARIANTS: dict[str, list[dict[str, Any]]] = {
    "uvs_gym/PA10ShapeAlign-v0": [
        {**PA10, "camera_bump": (0.05, 2.0, 0.005), "distractors": 1},
    ],
    "uvs_gym/PA10ShapeAlign6D-v0": [
        {**PA10, "camera_bump": (0.05, 2.0, 0.005), "distractors": 1},
    ],
    "uvs_gym/PA10Trajectory-v0": [
        {**PA10, "camera_bump": (0.05, 2.0, 0.005), "trajectory": _box(199.5, 149.5, 40.0)},
        {"trajectory": "square", "reference_size": 60.0, "n_p": 1.5},
    ],
    "uvs_gym/MicroPosition-v0": [
        {**MICRO, "step_px": np.array([30.0, 20.0])},
    ],
    "uvs_gym/MicroTrajectory-v0": [
        {**MICRO, "trajectory": _box(239.5, 179.5, 50.0)},
        {"trajectory": "sine", "reference_size": 40.0, "n_p": 1.5},
    ],
}


def _kwargs(env_id: str, variant: dict[str, Any]) -> dict[str, Any]:
    flip = {"terminate_on_success": not uvs_gym.env_defaults(env_id)["terminate_on_success"]}
    return {**COMMON, **flip, **variant}


def _rollout(env: gym.Env, steps: int = 3) -> list[Any]:
    """What the env returns from reset(seed=0) and a few fixed steps, and its last view."""
    out: list[Any] = [env.reset(seed=0)]
    action = 0.2 * np.asarray(env.action_space.high)  # type: ignore[attr-defined]
    for _ in range(steps):
        out.append(env.step(action))
    out.append(env.render())
    return out


def _equal(a: Any, b: Any) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_equal(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return (
            isinstance(b, list | tuple)
            and len(a) == len(b)
            and all(_equal(x, y) for x, y in zip(a, b, strict=True))
        )
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b)
    return bool(a == b)


def test_the_variants_set_every_argument_of_every_id() -> None:
    """So the round trip below sees each argument away from its default (a new argument
    fails here until it has a value)."""
    for env_id in uvs_gym.ENV_IDS:
        defaults = uvs_gym.env_defaults(env_id)
        given: set[str] = set()
        for variant in VARIANTS[env_id]:
            kwargs = _kwargs(env_id, variant)
            assert set(kwargs) <= set(defaults), (env_id, set(kwargs) - set(defaults))
            given |= {k for k, v in kwargs.items() if json_form(v) != json_form(defaults[k])}
        assert given == set(defaults), (env_id, set(defaults) - given)


@pytest.mark.parametrize(
    ("env_id", "variant"),
    [(env_id, v) for env_id, variants in VARIANTS.items() for v in variants],
    ids=lambda x: x if isinstance(x, str) else "",
)
def test_spec_json_round_trip_makes_the_same_env(env_id: str, variant: dict[str, Any]) -> None:
    env = gym.make(env_id, **_kwargs(env_id, variant))
    assert env.spec is not None
    text = env.spec.to_json()  # refused an ndarray or a ReferencePath before
    assert json.loads(text)["kwargs"] == env.spec.kwargs  # the spec keeps JSON forms already
    spec = EnvSpec.from_json(text)
    assert spec == env.spec
    again = gym.make(spec)
    assert again.spec == env.spec
    assert _equal(_rollout(again), _rollout(env))
    env.close()
    again.close()


def test_a_reference_path_has_a_json_form() -> None:
    path = _box(160.0, 120.0, 30.0)
    data = json.loads(json.dumps(path.to_dict()))
    back = ReferencePath.from_dict(data)
    assert (back.name, back.closed) == ("box", True)
    np.testing.assert_array_equal(back.points, path.points)
    with pytest.raises(ValueError, match=r"keys \['closed', 'name', 'points'\], got \['name'\]"):
        ReferencePath.from_dict({"name": "box"})
    with pytest.raises(ValueError, match="points must be"):
        ReferencePath.from_dict({"name": "box", "points": [[0, "a"]], "closed": False})
    with pytest.raises(ValueError, match="trajectory: a reference's dict has the keys"):
        gym.make("uvs_gym/PA10Trajectory-v0", trajectory={"points": [[100, 100], [120, 100]]})


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize("how", ["deepcopy", "pickle"])
def test_a_copy_mid_episode_is_a_fresh_env_with_the_spec(env_id: str, how: str) -> None:
    """The documented behaviour: a fresh env of the same arguments (EzPickle), at time 0,
    refusing ``step`` until reset, keeping ``spec``; its reset is a new env's."""
    kwargs = {"noise_px": 0.5, "image_size": (480, 360)}
    env = gym.make(env_id, **kwargs)
    env.reset(seed=4)
    action = 0.2 * np.asarray(env.action_space.high)  # type: ignore[attr-defined]
    for _ in range(5):
        env.step(action)
    assert env.unwrapped.data.time > 0  # type: ignore[attr-defined]
    twin = copy.deepcopy(env) if how == "deepcopy" else pickle.loads(pickle.dumps(env))
    assert twin.unwrapped is not env.unwrapped
    assert twin.unwrapped.data.time == 0.0  # type: ignore[attr-defined]
    assert twin.spec == env.spec and twin.unwrapped.spec == env.unwrapped.spec
    with pytest.raises(RuntimeError, match=r"call reset\(\)"):
        twin.step(action)
    assert _equal(_rollout(twin), _rollout(gym.make(env_id, **kwargs)))
