"""The residual learner (agents.sb3.residual): the law's action plus a bounded correction.

With a zero correction its actions are rls-gauss-newton's bit for bit, in the training env
and in the agent; the correction never moves an action by more than its bound; the agent on
the raw env sends what the model sends on the training env; bad input is refused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import agents
from agents.runner import run_episode
from agents.sb3 import HistorySpec, make_env
from agents.sb3.files import META_ATTR
from agents.sb3.residual import (
    ResidualAction,
    ResidualAgent,
    ResidualSpec,
    load_agent,
    make_residual,
)
from agents.sb3.trainer import Trainer
from tests.conftest import load_script

PA10 = "uvs_gym/PA10ShapeAlign-v0"
MICRO = "uvs_gym/MicroPosition-v0"
HARD = {"latency_frames": 2, "noise_px": 0.3}  # the law's predictor and filter both at work

tb = load_script("train_baseline")


class Sent(gym.Wrapper[Any, Any, Any, Any]):
    """Records every action the env is sent."""

    def reset(self, **kwargs: Any) -> Any:
        self.sent: list[np.ndarray] = []
        return self.env.reset(**kwargs)

    def step(self, action: Any) -> Any:
        self.sent.append(np.array(action))
        return self.env.step(action)


def _law_actions(env_id: str, seed: int, steps: int) -> np.ndarray:
    env = Sent(gym.make(env_id, **HARD))
    law = agents.make("rls-gauss-newton", env)
    obs, info = env.reset(seed=seed)
    law.reset(obs, info)
    for _ in range(steps):
        obs, _, terminated, truncated, info = env.step(law.act(obs, info))
        if terminated or truncated:
            break
    return np.array(env.sent)


@pytest.mark.parametrize(
    ("env_id", "kind"),
    [(PA10, "gain"), (MICRO, "gain"), ("uvs_gym/PA10ShapeAlign6D-v0", "gain"), (PA10, "add")],
)
def test_a_zero_correction_sends_the_laws_actions_bit_for_bit(env_id: str, kind: str) -> None:
    expected = _law_actions(env_id, seed=3, steps=120)
    inner = Sent(gym.make(env_id, **HARD))
    env = ResidualAction(inner, ResidualSpec(scale=0.1, kind=kind))
    obs, _ = env.reset(seed=3)
    n = env.env_action_space.shape[0]
    assert env.observation_space.contains(obs) and obs["observation"].shape == (2 * n,)
    h = (env.env_action_space.high - env.env_action_space.low).astype(np.float64) / 2
    for k in range(len(expected)):
        # the policy sees the law's next action in half-ranges after the encoders
        np.testing.assert_array_equal(obs["observation"][n:], np.clip(expected[k] / h, -1, 1))
        obs, *_ = env.step(np.zeros(n, dtype=np.float32))
    sent = np.array(inner.sent)
    assert sent.dtype == expected.dtype and np.array_equal(sent, expected)
    assert np.any(expected != 0.0)  # the law moved: the equality says something


def test_the_gain_scales_each_joint_within_its_bound_and_keeps_its_sign() -> None:
    space = gym.spaces.Box(-np.ones(3), np.ones(3), dtype=np.float64)
    spec = ResidualSpec(scale=0.7, power=1.0)
    law = np.array([0.3, -0.6, 0.0])
    np.testing.assert_array_equal(spec.combine(law, np.zeros(3), space), law)
    e = np.exp(0.7)
    np.testing.assert_allclose(spec.combine(law, [1.0, 1.0, 1.0], space), [0.3 * e, -1.0, 0.0])
    np.testing.assert_allclose(
        spec.combine(law, [-1.0, 0.5, 7.0], space), [0.3 / e, -0.6 * np.exp(0.35), 0.0]
    )
    bent = ResidualSpec(scale=0.7, power=2.0).combine(law, [-0.5, 0.0, 0.0], space)
    np.testing.assert_allclose(bent[0], 0.3 * np.exp(-0.7 * 0.25))
    rng = np.random.default_rng(0)
    for _ in range(200):
        ratio = spec.combine(law, rng.uniform(-3, 3, 3), space)[:2] / law[:2]
        assert np.all(ratio >= 1 / e - 1e-12) and np.all(ratio <= e + 1e-12)


def test_the_added_correction_is_bounded_bent_and_clipped() -> None:
    space = gym.spaces.Box(np.array([-1.0, -2.0]), np.array([1.0, 2.0]), dtype=np.float32)
    spec = ResidualSpec(scale=0.1, power=2.0, kind="add")
    law = np.array([0.3, -1.95])
    np.testing.assert_array_equal(spec.combine(law, np.zeros(2), space), law)
    np.testing.assert_allclose(spec.combine(law, [1.0, 1.0], space), [0.4, -1.75])
    np.testing.assert_allclose(spec.combine(law, [-0.5, -1.0], space), [0.275, -2.0])  # clipped
    np.testing.assert_allclose(spec.combine(law, [5.0, -9.0], space), [0.4, -2.0])  # c in [-1, 1]
    rng = np.random.default_rng(0)
    for _ in range(200):
        c = rng.uniform(-3, 3, 2)
        a = spec.combine(law, c, space)
        assert np.all(np.abs(a - law) <= 0.1 * np.array([1.0, 2.0]) + 1e-12)
        assert np.all(a >= space.low) and np.all(a <= space.high)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"base": "sb3"}, "model-free law"),
        ({"base": "pid"}, "model-free law"),
        ({"base": "ibvs"}, "model-free law"),  # it reads the calibration
        ({"scale": 0.0}, "scale"),
        ({"scale": 1.5}, "scale"),
        ({"power": 0.5}, "power"),
        ({"power": float("nan")}, "power"),
        ({"kind": "times"}, "kind"),
    ],
)
def test_bad_residual_specs_raise(kwargs: dict[str, Any], match: str) -> None:
    with pytest.raises(ValueError, match=match):
        ResidualSpec(**kwargs)


def _tiny(tmp: Path, **kw: Any) -> Any:
    cfg = {
        "env_id": PA10,
        "env_kwargs": {"max_episode_steps": 100, **HARD},
        "residual": "rls-gauss-newton",
        "residual_scale": 0.2,
        "action_power": 2.0,
        "history": 3,
        "history_changes": True,
        "timesteps": 250,
        "hyperparams": {"learning_starts": 100, "batch_size": 32},
        "out": tmp,
        "eval_freq": 0,
        "checkpoint_freq": 0,
        "final_eval": False,
        "progress_bar": False,
        **kw,
    }
    return tb.TrainConfig(**cfg)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A tiny residual run on PA10ShapeAlign (saved and in memory)."""
    return Trainer(_tiny(tmp_path_factory.mktemp("residual"))).run()


def _zeroed(agent: ResidualAgent, bias: float = 0.0) -> ResidualAgent:
    """The agent's actor made to output ``tanh(bias)`` everywhere (deterministic)."""
    import torch

    with torch.no_grad():
        agent.model.actor.mu.weight.zero_()
        agent.model.actor.mu.bias.fill_(bias)
    return agent


def test_the_residual_model_says_what_it_is(trained: Any) -> None:
    assert trained.model_path.name == "PA10ShapeAlign-v0_sac_residual.zip"
    meta = getattr(trained.model, META_ATTR)
    assert meta["residual"] == {
        "base": "rls-gauss-newton",
        "scale": 0.2,
        "power": 2.0,
        "kind": "gain",
    }
    assert meta["library"] == "stable_baselines3"
    assert "replay_buffer_class" not in meta["hyperparams"]  # no HER: the law aims at the goal
    env = gym.make(PA10, **HARD)
    assert isinstance(load_agent(trained.model_path, env), ResidualAgent)
    assert not isinstance(
        load_agent(Path(__file__).parents[1] / "agents/baselines/PA10ShapeAlign-v0_sac.zip", env),
        ResidualAgent,
    )


def test_with_a_zero_correction_the_agent_is_the_law_bit_for_bit(trained: Any) -> None:
    env = gym.make(PA10, **HARD, max_episode_steps=150)
    agent = _zeroed(make_residual(env, path=trained.model_path))
    law = agents.make("rls-gauss-newton", env)
    mine, theirs = run_episode(env, agent, seed=5), run_episode(env, law, seed=5)
    assert mine.failed is None and len(mine.actions) == 150
    assert np.array_equal(mine.actions, theirs.actions)
    assert np.array_equal(mine.true_error_px, theirs.true_error_px)


def test_a_new_residual_policy_starts_as_the_law(tmp_path: Path) -> None:
    """Before any update the actor's mean is 0 everywhere (start_at_the_law): the agent of the
    freshly built model is rls-gauss-newton bit for bit, and its exploration is narrow."""
    trainer = Trainer(_tiny(tmp_path))
    trainer.setup()
    env = gym.make(PA10, **HARD, max_episode_steps=100)
    agent = ResidualAgent(trainer.model, env, vecnormalize=trainer.venv)
    law = agents.make("rls-gauss-newton", env)
    mine, theirs = run_episode(env, agent, seed=9), run_episode(env, law, seed=9)
    assert np.array_equal(mine.actions, theirs.actions) and len(mine.actions) == 100
    obs = trainer.venv.reset()
    stochastic = np.array([trainer.model.predict(obs, deterministic=False)[0] for _ in range(50)])
    assert 0.03 < np.std(stochastic) < 0.3  # std 0.1 of the [-1, 1] correction
    trainer.close()


def test_a_saturated_correction_moves_each_action_by_its_bound(trained: Any) -> None:
    """The actor pinned at c = tanh(5) ~ 1: every action is the law's (on the same
    observations) times e^(0.2 c^2), clipped."""
    env = gym.make(PA10, **HARD, max_episode_steps=60)
    agent = _zeroed(make_residual(env, path=trained.model_path), bias=5.0)
    law = agents.make("rls-gauss-newton", env)
    obs, info = env.reset(seed=2)
    agent.reset(obs, info)
    law.reset(obs, info)
    for _ in range(60):
        a, b = agent.act(obs, info), law.act(obs, info)
        c = np.tanh(np.float32(5.0)) ** 2
        expected = np.clip(b * np.exp(0.2 * c), env.action_space.low, env.action_space.high)
        np.testing.assert_allclose(a, expected, rtol=1e-6)
        obs, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            break


def test_the_agent_sends_what_the_model_sends_on_the_training_env(trained: Any) -> None:
    spec = ResidualSpec("rls-gauss-newton", 0.2, 2.0, "gain")
    raw = gym.make(PA10, **HARD)
    agent = ResidualAgent(trained.model_path, raw)
    wrapped = make_env(PA10, HARD, history=HistorySpec(3, True), residual=spec)
    obs, info = raw.reset(seed=7)
    wobs, _ = wrapped.reset(seed=7)
    agent.reset(obs, info)
    stats = trained.vecnormalize
    moved = 0.0
    for _ in range(25):
        unit, _ = trained.model.predict(stats.normalize_obs(wobs), deterministic=True)
        law = wrapped.get_wrapper_attr("_law_action")
        expected = spec.combine(law, unit, raw.action_space).astype(np.float32)
        action = agent.act(obs, info)
        np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-12)
        moved = max(moved, float(np.max(np.abs(action - law))))
        obs, *_, info = raw.step(action)
        wobs, *_ = wrapped.step(unit)
        np.testing.assert_array_equal(wobs["achieved_goal"], obs["achieved_goal"])
    assert moved > 0.0  # the tiny model's correction is not zero: the check has teeth


def test_bad_residual_input_raises(tmp_path: Path, trained: Any) -> None:
    env = gym.make(MICRO)
    with pytest.raises(
        ValueError, match="no residual model is shipped for env 'uvs_gym/MicroPosition-v0'"
    ):
        agents.make("sb3-residual", env)
    with pytest.raises(ValueError, match="unknown parameter"):
        agents.make("sb3-residual", env, path=trained.model_path, kp=1.0)
    sb3_model = Path(__file__).parents[1] / "agents/baselines/PA10ShapeAlign-v0_sac.zip"
    with pytest.raises(ValueError, match="not a residual model"):
        ResidualAgent(sb3_model, gym.make(PA10))
    with pytest.raises(ValueError, match="without HER"):
        Trainer(_tiny(tmp_path, her=True))
    with pytest.raises(ValueError, match="model-free law"):
        Trainer(_tiny(tmp_path, residual="ibvs-ish"))
    with pytest.raises(ValueError, match="trains SAC"):
        Trainer(_tiny(tmp_path, algo="td3"))
    with pytest.raises(FileNotFoundError):
        ResidualAgent(tmp_path / "missing", env)
    with pytest.raises(SystemExit):
        tb.parse_args(["--env", PA10, "--residual-scale", "0.1"])
    with pytest.raises(SystemExit):
        tb.parse_args(["--env", PA10, "--residual-kind", "add"])


def test_the_shipped_residual_model_holds_the_pa10_goal_as_the_law_does() -> None:
    """agents.make("sb3-residual", env) loads the model shipped for PA10ShapeAlign, which holds
    the goal below 1 px at the end of each full-length episode, within 0.05 px of the law."""
    env = gym.make(PA10, terminate_on_success=False, max_episode_steps=600)
    agent = agents.make("sb3-residual", env)
    assert isinstance(agent, ResidualAgent) and agent.residual.kind == "gain"
    law = agents.make("rls-gauss-newton", env)
    for seed in (0, 1, 2):
        mine, theirs = run_episode(env, agent, seed), run_episode(env, law, seed)
        assert mine.failed is None and mine.success and len(mine.actions) == 600
        assert mine.final_true_error_px < theirs.final_true_error_px + 0.05
        assert not np.array_equal(mine.actions, theirs.actions)  # it does correct the law
