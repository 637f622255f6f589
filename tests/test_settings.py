"""The agents' typed defaults (agents.factory.AgentSettings): one per case, no silent key."""

from __future__ import annotations

import dataclasses

import gymnasium as gym
import numpy as np
import pytest

import agents
import uvs_gym
from agents import factory
from agents.factory import PA10, PA10_6DOF, REGISTRY, AgentSettings, task_defaults
from uvs_gym.profile import servoing_profile


def test_a_misspelt_setting_is_refused_naming_it() -> None:
    with pytest.raises(TypeError, match="kpp"):
        dataclasses.replace(PA10, kpp=1.0)  # type: ignore[call-arg]
    with pytest.raises(dataclasses.FrozenInstanceError):
        PA10.kp = 1.0  # type: ignore[misc]
    with pytest.raises(ValueError, match="AgentSettings forgetting must be a finite number > 0"):
        dataclasses.replace(PA10, forgetting=0.0)


def test_every_setting_reaches_a_constructor() -> None:
    """A field that no built-in agent takes would be a default dropped in silence."""
    taken = {key for recipe in REGISTRY.values() for key in recipe.pick(PA10.parameters())}
    for key in PA10.parameters():
        name = key[1] if isinstance(key, tuple) else key
        assert name in taken, f"the setting {key!r} reaches no agent"


def test_an_unknown_parameter_fails_when_the_agent_is_built_naming_it() -> None:
    env = gym.make("uvs_gym/PA10ShapeAlign-v0")
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['kpp'\]"):
        agents.make("rls-gauss-newton", env, kpp=1.0)
    env.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_each_case_has_its_table_and_the_agents_get_its_values(env_id: str) -> None:
    env = gym.make(env_id)
    settings = task_defaults(servoing_profile(env), env.action_space)
    expected = {
        "uvs_gym/PA10ShapeAlign-v0": "pa10",
        "uvs_gym/PA10ShapeAlign6D-v0": "pa10-6dof",
        "uvs_gym/PA10Trajectory-v0": "pa10+tracking",
        "uvs_gym/MicroPosition-v0": "micro-1x",
        "uvs_gym/MicroTrajectory-v0": "micro-1x+tracking",
    }[env_id]
    assert settings.case == expected
    gn = agents.make("rls-gauss-newton", env)
    assert tuple(s.name for s in gn.stages) == settings.stages
    assert gn.kp == settings.kp and gn.estimator_template.forgetting == settings.forgetting
    np.testing.assert_allclose(gn.probe_speed, np.asarray(settings.probe_speed))
    optimal = agents.make("rls-optimal", env)
    assert optimal.q == settings.q and optimal.l == settings.l
    kalman = agents.make("kalman-gauss-newton", env)
    assert kalman.estimator_template.q == settings.kalman_q  # its own field, not the law's q
    env.close()


def test_the_kalman_process_noise_is_its_own_setting() -> None:
    """Changing the optimal law's q leaves the Kalman estimator's q alone (they share a
    parameter name in two constructors)."""
    env = gym.make("uvs_gym/PA10ShapeAlign-v0")
    profile = servoing_profile(env)
    changed = dataclasses.replace(PA10, q=7.0)
    recipe = REGISTRY["kalman-gauss-newton"]
    assert recipe.pick(changed.parameters())["q"] == PA10.kalman_q
    assert REGISTRY["rls-optimal"].pick(changed.parameters())["q"] == 7.0
    assert task_defaults(profile, env.action_space).stages == (
        "probe",
        "jump guard",
        "predictor",
    )
    assert PA10_6DOF.stages[-1] == "tilt sweep" and factory.TRACKING["pa10"]["ki"] == 2.0
    env.close()


def test_settings_are_validated_at_construction() -> None:
    with pytest.raises(ValueError, match="AgentSettings l must be"):
        AgentSettings(
            case="x",
            kp=1.0,
            gain=1.0,
            q=1.0,
            l=-1.0,
            kalman_q=1.0,
            forgetting=0.9,
            probe_fraction=0.1,
            probe_px=None,
            min_step_px=None,
        )


def test_the_profile_says_what_the_features_are_and_the_stages_follow() -> None:
    kinds = {}
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id)
        kinds[env_id] = servoing_profile(env).features
        env.close()
    assert kinds == {
        "uvs_gym/PA10ShapeAlign-v0": "pair-midpoints",
        "uvs_gym/PA10ShapeAlign6D-v0": "plane-points",
        "uvs_gym/PA10Trajectory-v0": "marker",
        "uvs_gym/MicroPosition-v0": "marker",
        "uvs_gym/MicroTrajectory-v0": "marker",
    }
    env = gym.make("uvs_gym/PA10ShapeAlign6D-v0")
    profile = servoing_profile(env)
    markers = dataclasses.replace(profile, features="marker")  # six joints, one point
    assert task_defaults(markers, env.action_space).stages == ("probe", "jump guard", "predictor")
    assert "tilt sweep" in task_defaults(profile, env.action_space).stages
    with pytest.raises(ValueError, match="ServoingProfile features='corners' is not one of"):
        dataclasses.replace(profile, features="corners")
    env.close()
