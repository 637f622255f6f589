"""The learned baseline: scripts/train_baseline.py, agents.sb3.Trainer and SB3Agent.

Tiny training runs (a few hundred steps) of each algorithm and each observation design on
MicroPosition-v0, saved and loaded back; the shipped baselines evaluated (no training);
resuming; the training conditions; strict JSON; bad input.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import DummyVecEnv

import agents
from agents.runner import run_episode
from agents.sb3 import (
    ActionPenalty,
    HistoryObservation,
    HistorySpec,
    LostAsTimeout,
    RandomStep,
    SB3Agent,
    make_env,
    make_sb3,
    shipped_baseline_path,
)
from agents.sb3.files import vecnormalize_path_for
from agents.sb3.trainer import Trainer
from tests.conftest import load_script

MICRO = "uvs_gym/MicroPosition-v0"
PA10 = "uvs_gym/PA10ShapeAlign-v0"
TINY: dict[str, dict[str, Any]] = {  # a few hundred steps each
    # HER samples only finished episodes: start learning after the 200-step time limit
    "sac": {"learning_starts": 200, "batch_size": 64},
    "td3": {"learning_starts": 200, "batch_size": 64},
    "ppo": {"n_steps": 64, "batch_size": 32, "n_epochs": 2},
}


tb = load_script("train_baseline")


def _config(tmp: Path, algo: str, **kw: Any) -> Any:
    base: dict[str, Any] = {
        "env_id": MICRO,
        # 200-step episodes (the shipped model's): one ends within the tiny run, so HER samples
        "env_kwargs": {"max_episode_steps": 200},
        "algo": algo,
        "timesteps": 300,
        "hyperparams": dict(TINY.get(algo, {})),
        "out": tmp,
        "eval_freq": 0,
        "checkpoint_freq": 0,
        "final_eval": False,
        "progress_bar": False,
    }
    base.update(kw)
    return tb.TrainConfig(**base)


def _observations(env: gym.Env, n: int = 6) -> dict[str, np.ndarray]:
    """A batch of raw observations: resets and a few random steps."""
    rows = []
    obs, _ = env.reset(seed=3)
    for i in range(n):
        rows.append(obs)
        obs, *_ = env.step(env.action_space.sample())
        if i % 2:
            obs, _ = env.reset(seed=10 + i)
    return {k: np.stack([r[k] for r in rows]) for k in rows[0]}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """One tiny training run per algorithm, made on first use."""
    done: dict[str, Any] = {}

    def get(algo: str) -> Any:
        if algo not in done:
            scale = 0.5 if algo == "td3" else 1.0  # one run with a narrowed action range
            done[algo] = tb.train(_config(tmp_path_factory.mktemp(algo), algo, action_scale=scale))
        return done[algo]

    return get


@pytest.fixture(params=list(TINY))
def trained(request: pytest.FixtureRequest, runs: Any) -> Any:
    return request.param, runs(request.param)


def test_tiny_training_saves_and_loads_the_same_policy(trained: Any) -> None:
    algo, result = trained
    assert result.num_timesteps >= 300 and not result.interrupted
    for path in (result.model_path, result.vecnormalize_path, result.hyperparams_path):
        assert path.is_file()
    saved = json.loads(result.hyperparams_path.read_text())
    assert saved["algo"] == algo and saved["training_budget"]["env_steps"] == result.num_timesteps
    assert (saved["hyperparams"].get("replay_buffer_class") == "HerReplayBuffer") == (algo != "ppo")

    env = gym.make(MICRO)
    batch = _observations(env)
    # the in-memory model on the same observations, normalised and rescaled by hand
    normalised = result.vecnormalize.normalize_obs(batch)
    unit, _ = result.model.predict(normalised, deterministic=True)
    low, high = env.action_space.low.astype(float), env.action_space.high.astype(float)
    scale = saved["action_scale"]  # [-1, 1] means scale x the bounds
    physical = scale * (low + (np.asarray(unit, float) + 1.0) * 0.5 * (high - low))
    physical = np.clip(physical, low, high)

    loaded = SB3Agent(result.model_path, env)
    actions, _ = loaded.predict(batch)
    assert actions.shape == (6, 2) and actions.dtype == env.action_space.dtype
    tol = 1e-5 * float(high.max())  # float32 rounding, batch vs single matmuls
    np.testing.assert_allclose(actions, physical, rtol=0, atol=tol)
    in_memory = SB3Agent(result.model, env, vecnormalize=result.vecnormalize)
    np.testing.assert_array_equal(in_memory.predict(batch)[0], actions)
    for i in range(6):  # single observations give the batch's rows
        one = {k: v[i] for k, v in batch.items()}
        np.testing.assert_allclose(loaded.act(one), actions[i], rtol=0, atol=tol)
    assert np.all(np.isfinite(actions)) and env.action_space.contains(actions[0])


def test_goal_error_features_save_and_load(tmp_path: Path) -> None:
    """The goal-error extractor (goals in px, only 'observation' normalised) round-trips."""
    from agents.sb3 import GOAL_ERROR_EXTRACTOR

    hyper = {**TINY["sac"], "policy_kwargs": {"features_extractor_class": GOAL_ERROR_EXTRACTOR}}
    cfg = _config(tmp_path, "sac", hyperparams=hyper, norm_obs_keys=["observation"])
    result = tb.train(cfg)
    env = gym.make(MICRO)
    loaded = SB3Agent(result.model_path, env)
    assert loaded.vecnormalize is not None and loaded.vecnormalize.norm_obs_keys == ["observation"]
    extractor = loaded.model.policy.actor.features_extractor
    assert type(extractor).__name__ == "GoalErrorExtractor"
    batch = _observations(env)
    in_memory = SB3Agent(result.model, env, vecnormalize=result.vecnormalize)
    np.testing.assert_array_equal(loaded.predict(batch)[0], in_memory.predict(batch)[0])


def test_sb3_agent_runs_through_evaluate_policy_and_run_episode(trained: Any) -> None:
    _, result = trained
    env = gym.make(MICRO)
    agent = SB3Agent(result.model_path, env)
    vec = DummyVecEnv([lambda: Monitor(gym.make(MICRO, step_px=5.0))] * 2)
    rewards, lengths = evaluate_policy(agent, vec, n_eval_episodes=2, return_episode_rewards=True)
    assert len(rewards) == 2 and all(np.isfinite(rewards)) and all(n >= 1 for n in lengths)

    episode = run_episode(env, agent, seed=0, max_steps=30)
    assert episode.failed is None and episode.steps >= 1
    assert np.all(np.abs(episode.actions) <= env.action_space.high + 1e-12)


# (env id, env kwargs, bound): full-length episodes of the shipped model in the default
# conditions, seeds 0-4 (not the 100-119 of agents/baselines/README.md). Position and
# alignment: the fraction of episodes that end below 1 px (measured on seeds 100-119: PA10
# 100 %, stage 100 % at 1X and at 4X); trajectories: every lap completed, never lost, and
# its mean error below ``bound`` px (measured: PA10 circle 1.66 px; stage circle 0.72-1.33 px
# on seeds 0-4, where the model before its log reward and 8-frame history tracked at 6.2-8.0).
SHIPPED = [
    (PA10, {"max_episode_steps": 300}, 0.8),  # the 10 s it was measured on
    (MICRO, {"zoom": 1.0}, 0.8),
    (MICRO, {"zoom": 4.0}, 0.8),
    ("uvs_gym/PA10Trajectory-v0", {"trajectory": "circle"}, 3.0),
    ("uvs_gym/MicroTrajectory-v0", {"trajectory": "circle"}, 2.0),
]


@pytest.mark.parametrize(("env_id", "kwargs", "bound"), SHIPPED)
def test_each_shipped_model_loads_without_warning_and_does_its_task(
    env_id: str, kwargs: dict[str, Any], bound: float
) -> None:
    env = gym.make(env_id, terminate_on_success=False, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the default conditions are inside the trained ones
        agent = agents.make("sb3", env)  # without a path: the model shipped for the env's ID
    assert isinstance(agent, agents.SB3Agent) and shipped_baseline_path(env_id) is not None
    assert agent.history.k >= 1 and agent.meta["conditions"] is not None
    episodes = [run_episode(env, agent, seed) for seed in range(5)]
    assert all(e.failed is None and not e.features_lost for e in episodes)
    actions = np.concatenate([e.actions for e in episodes])
    assert np.all(np.abs(actions) <= env.action_space.high)
    if "Trajectory" in env_id:
        laps = [e.true_error_px[e.on_trajectory].mean() for e in episodes]
        assert all(e.truncated for e in episodes) and max(laps) < bound, laps
    else:
        rate = np.mean([e.final_true_error_px < 1.0 for e in episodes])
        assert rate >= bound, [round(e.final_true_error_px, 2) for e in episodes]


def test_resume_continues_the_step_count_the_evaluations_and_the_curve(tmp_path: Path) -> None:
    cfg = _config(tmp_path, "sac", timesteps=250, checkpoint_freq=250, eval_freq=150)
    cfg.n_eval_episodes = 1
    first = tb.train(cfg)
    checkpoint = tmp_path / "checkpoints" / "MicroPosition-v0_sac_250_steps.zip"
    assert first.num_timesteps == 250 and checkpoint.is_file()
    # one evaluation at 150, and one at the end of the run (250 is not a multiple of 150)
    assert [r["timesteps"] for r in json.loads(first.hyperparams_path.read_text())["eval_log"]] == [
        150,
        250,
    ]
    assert vecnormalize_path_for(checkpoint).is_file()
    assert first.curve_path is not None and first.curve_path.is_file()
    best = tmp_path / "best" / "MicroPosition-v0_sac.zip"  # the best evaluated model
    assert best.is_file() and vecnormalize_path_for(best).is_file()
    assert SB3Agent(best, gym.make(MICRO)).vecnormalize is not None

    code = tb.main(["--resume", str(checkpoint), "--timesteps", "500", "--no-progress"])
    assert code == 0
    meta = json.loads(first.hyperparams_path.read_text())
    assert meta["num_timesteps"] == 500 and meta["resumed_from"] == [str(checkpoint)]
    # the counter goes on from the run's start: 300 and 450, not 250 + 150 = 400
    assert [row["timesteps"] for row in meta["eval_log"]] == [150, 250, 300, 450, 500]
    assert SB3Agent(first.model_path).model.num_timesteps == 500
    assert first.curve_path is not None and first.curve_path.stat().st_mtime > 0


def test_ctrl_c_saves_a_checkpoint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from stable_baselines3.common.callbacks import BaseCallback

    class Interrupt(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps >= 150:
                raise KeyboardInterrupt
            return True

    real = Trainer.callbacks
    monkeypatch.setattr(Trainer, "callbacks", lambda self: [*real(self), Interrupt()])
    result = tb.train(_config(tmp_path, "sac", timesteps=400))
    assert result.interrupted and result.num_timesteps == 150
    assert result.model_path == tmp_path / "checkpoints" / "MicroPosition-v0_sac_150_steps.zip"
    assert result.model_path.is_file() and vecnormalize_path_for(result.model_path).is_file()


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"env_id": "uvs_gym/NoSuchEnv-v0"}, "unknown env id"),
        ({"algo": "dqn"}, "unknown algorithm"),
        ({"env_kwargs": {"zoom": -1.0}}, "rejects env kwargs"),
        ({"env_kwargs": {"bogus": 1}}, "rejects env kwargs"),
        ({"hyperparams": {"not_a_setting": 1}}, "no hyperparameter"),
        ({"timesteps": 0}, "must be >= 1"),
    ],
)
def test_bad_training_input_fails_before_training(
    tmp_path: Path, changes: dict[str, Any], match: str
) -> None:
    out = tmp_path / "run"
    with pytest.raises(ValueError, match=match):
        tb.train(_config(out, changes.pop("algo", "sac"), **changes))
    assert not out.exists()  # nothing was written: no training started


def test_bad_command_line_is_a_clear_error(tmp_path: Path, capsys: Any) -> None:
    assert tb.main(["--env", "nope/Env-v0", "--out", str(tmp_path)]) == 2
    assert "unknown env id" in capsys.readouterr().err
    assert tb.main(["--resume", str(tmp_path / "missing.zip")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert tb.parse_kwargs(["zoom=4", "reward_type=sparse", "step_px=(10, 20)"]) == {
        "zoom": 4,
        "reward_type": "sparse",
        "step_px": (10, 20),
    }
    with pytest.raises(ValueError, match="key=value"):
        tb.parse_kwargs(["zoom"])


def test_bad_model_input_is_a_clear_error(runs: Any, tmp_path: Path) -> None:
    result = runs("sac")
    with pytest.raises(FileNotFoundError, match="does not exist"):
        SB3Agent(tmp_path / "missing.zip")
    with pytest.raises(ValueError, match="different observation space"):
        SB3Agent(result.model_path, gym.make(PA10))
    other_bounds = gym.wrappers.RescaleAction(
        gym.make(MICRO), np.full(2, -2.0, np.float32), np.full(2, 2.0, np.float32)
    )
    with pytest.raises(ValueError, match="different action space"):
        SB3Agent(result.model_path, other_bounds)
    with pytest.raises(FileNotFoundError, match="VecNormalize"):
        SB3Agent(result.model_path, vecnormalize=tmp_path / "missing.pkl")
    if "test/Unshipped-v0" not in gym.registry:
        gym.register("test/Unshipped-v0", "uvs_gym.envs.micro_position:MicroPositionEnv", 200)
    with pytest.raises(ValueError, match="no trained SB3 model is shipped"):
        make_sb3(gym.make("test/Unshipped-v0"))
    with pytest.raises(ValueError, match="unknown parameter"):
        make_sb3(gym.make(MICRO), bogus=1)
    with pytest.raises(ValueError, match="finite"):
        SB3Agent(result.model_path).act(
            {"observation": [np.nan, 0.0], "achieved_goal": [1.0, 2.0], "desired_goal": [1, 2]}
        )


def test_seeds_on_local_ray_match_the_runs_in_this_process(tmp_path: Path) -> None:
    """Issue 8: one training run per seed as Ray tasks, each with its own model and logs; a
    run is deterministic given its seed, so Ray's seed-1 model is the in-process one."""
    ray = pytest.importorskip("ray")
    cfg = _config(tmp_path / "ray", "sac", timesteps=250)
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        rows = tb.train_seeds(cfg, [1, 2], ray_address=True)
    finally:
        ray.shutdown()
    assert [r["seed"] for r in rows] == [1, 2] and all(not r["interrupted"] for r in rows)
    for seed in (1, 2):
        model = tmp_path / "ray" / f"seed_{seed}" / f"{cfg.run_name}.zip"
        assert model.is_file() and vecnormalize_path_for(model).is_file()
    summary = json.loads((tmp_path / "ray" / "seeds_summary.json").read_text())
    assert summary["seeds"] == [1, 2] and summary["backend"].startswith("ray")

    here = tb.train_seeds(_config(tmp_path / "here", "sac", timesteps=250), [1])
    env = gym.make(MICRO)
    batch = _observations(env)
    actions = {
        name: SB3Agent(row["model"], env).predict(batch)[0]
        for name, row in (("ray-1", rows[0]), ("ray-2", rows[1]), ("here-1", here[0]))
    }
    np.testing.assert_array_equal(actions["ray-1"], actions["here-1"])
    assert not np.array_equal(actions["ray-1"], actions["ray-2"])  # the seed matters


def test_bad_seeds_and_ray_options_are_clear_errors(tmp_path: Path, capsys: Any) -> None:
    with pytest.raises(SystemExit):
        tb.main(["--env", MICRO, "--seeds", "0", "1", "--seed", "3"])
    assert "not with --seed" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tb.main(["--env", MICRO, "--ray"])
    assert "give --seeds" in capsys.readouterr().err
    with pytest.raises(ValueError, match="distinct"):
        tb.train_seeds(_config(tmp_path, "sac"), [0, 0])
    with pytest.raises(ValueError, match="unknown algorithm"):
        tb.train_seeds(_config(tmp_path / "bad", "dqn"), [0, 1])
    assert not (tmp_path / "bad").exists()


# -- training wrappers ----------------------------------------------------------------------
def test_action_penalty_reward_and_relabelled_reward_agree() -> None:
    env = make_env(MICRO, {"terminate_on_success": False}, action_penalty=0.5)
    assert isinstance(env, ActionPenalty)
    base = make_env(MICRO, {"terminate_on_success": False})
    obs, _ = env.reset(seed=4)
    base.reset(seed=4)
    a = np.array([0.6, -0.8], dtype=np.float32)
    obs, reward, *_, info = env.step(a)
    _, base_reward, *_ = base.step(a)
    cost = 0.5 * float(np.dot(a.astype(float), a.astype(float)))
    assert info["action_cost"] == pytest.approx(cost) and reward == pytest.approx(
        base_reward - cost
    )
    # HER's relabelling: one info dict, or an array of them with batched goals
    assert env.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == pytest.approx(
        reward
    )
    goals = np.stack([obs["desired_goal"], obs["achieved_goal"]])
    batch = env.compute_reward(np.stack([obs["achieved_goal"]] * 2), goals, np.array([info, {}]))
    np.testing.assert_allclose(batch, [reward, 0.0])
    for bad in (0.0, -1.0, np.nan):
        with pytest.raises(ValueError, match="action_penalty"):
            make_env(MICRO, action_penalty=bad) if bad else ActionPenalty(gym.make(MICRO), bad)


def test_lost_features_are_a_time_out_in_training() -> None:
    env = LostAsTimeout(gym.make(MICRO))
    env.reset(seed=0)
    for _ in range(400):  # full speed along x leaves the field of view
        _, _, terminated, truncated, info = env.step(env.action_space.high * np.array([1.0, 0.0]))
        if info["features_lost"]:
            break
    assert info["features_lost"] and truncated and not terminated


def test_random_step_keeps_the_length_and_draws_the_direction() -> None:
    env = RandomStep(gym.make(MICRO))
    errors = []
    for seed in range(4):
        obs, _ = env.reset(seed=seed)
        errors.append(obs["desired_goal"] - obs["achieved_goal"])
    lengths = [np.linalg.norm(e) for e in errors]
    np.testing.assert_allclose(lengths, np.hypot(50, 50), atol=1.5)  # the 0.2 px noise
    assert len({round(float(np.arctan2(e[1], e[0])), 1) for e in errors}) == 4
    again, _ = RandomStep(gym.make(MICRO)).reset(seed=3)  # seeded: the same direction
    np.testing.assert_allclose(again["desired_goal"] - again["achieved_goal"], errors[3], atol=1.5)
    with pytest.raises(ValueError, match="step_px"):
        RandomStep(gym.make(PA10))


def _applied(env: gym.Env, u: np.ndarray) -> np.ndarray:
    """The physical action ``env``'s action wrappers turn the policy's ``u`` into."""
    a, layer = u, env
    while isinstance(layer, gym.Wrapper):
        if isinstance(layer, gym.ActionWrapper):
            a = layer.action(a)
        layer = layer.env
    return np.asarray(a, dtype=np.float64)


def test_action_power_bends_the_policy_range_and_sb3_agent_inverts_it(tmp_path: Path) -> None:
    env = make_env(MICRO, action_scale=0.5, action_power=3.0)
    high = gym.make(MICRO).action_space.high.astype(float)
    np.testing.assert_allclose(_applied(env, np.array([0.5, -1.0])), [0.0625, -0.5] * high)
    with pytest.raises(ValueError, match="action_power"):
        make_env(MICRO, action_power=0.5)

    result = tb.train(_config(tmp_path, "sac", action_scale=0.5, action_power=3.0))
    agent = SB3Agent(result.model_path, gym.make(MICRO))
    batch = _observations(gym.make(MICRO))
    unit, _ = result.model.predict(result.vecnormalize.normalize_obs(batch), deterministic=True)
    expected = np.stack([_applied(env, u) for u in np.asarray(unit, dtype=np.float32)])
    np.testing.assert_allclose(agent.predict(batch)[0], expected, rtol=1e-5, atol=1e-9)


# -- history, conditions, metadata ------------------------------------------------------------
def test_history_wrapper_appends_actions_and_their_effect_newest_first() -> None:
    env = make_env(MICRO, history=HistorySpec(2, changes=True))
    assert isinstance(env, HistoryObservation)
    obs, _ = env.reset(seed=1)
    # 2 encoders, then 2 x 2 actions, encoder, feature and goal changes
    assert obs["observation"].shape == (18,) and np.all(obs["observation"][2:] == 0.0)
    q0, s0, g0 = obs["observation"][:2], obs["achieved_goal"], obs["desired_goal"]
    obs1, *_ = env.step(np.array([0.5, 2.0]))  # the second one clipped into [-1, 1]
    obs2, *_ = env.step(np.array([-0.25, 0.0]))
    h, q1, q2 = obs2["observation"][2:], obs1["observation"][:2], obs2["observation"][:2]
    np.testing.assert_array_equal(h[:4], [-0.25, 0.0, 0.5, 1.0])
    np.testing.assert_allclose(h[4:8], [*(q2 - q1), *(q1 - q0)])
    assert np.all(h[4:8] != 0.0)  # the stage moved
    np.testing.assert_allclose(h[8:10], obs2["achieved_goal"] - obs1["achieved_goal"])
    np.testing.assert_allclose(h[10:12], obs1["achieved_goal"] - s0)
    np.testing.assert_allclose(h[12:14], obs2["desired_goal"] - obs1["desired_goal"])
    np.testing.assert_allclose(h[14:16], obs1["desired_goal"] - g0)
    assert env.observation_space.contains(obs2)
    assert np.all(env.reset(seed=2)[0]["observation"][2:] == 0.0)
    with pytest.raises(ValueError, match="history"):
        HistorySpec(-1)
    with pytest.raises(ValueError, match="changes need"):
        HistorySpec(0, changes=True)


@pytest.mark.parametrize("spec", [HistorySpec(1), HistorySpec(3, changes=True)])
def test_history_is_built_the_same_in_training_and_in_sb3_agent(
    tmp_path: Path, spec: HistorySpec
) -> None:
    """The two designs, each a tiny run: the agent on the raw env sends exactly what the model
    sends on the training-side env (rescaled, with the wrapper's history), step for step."""
    result = tb.train(
        _config(tmp_path, "sac", history=spec.k, history_changes=spec.changes, action_scale=0.5)
    )
    raw = gym.make(MICRO, terminate_on_success=False)
    agent = SB3Agent(result.model_path, raw)
    assert agent.history == spec
    wrapped = make_env(MICRO, {"terminate_on_success": False}, action_scale=0.5, history=spec)
    obs, info = raw.reset(seed=7)
    wobs, _ = wrapped.reset(seed=7)
    agent.reset(obs, info)
    for _ in range(12):
        unit, _ = result.model.predict(result.vecnormalize.normalize_obs(wobs), deterministic=True)
        expected = _applied(wrapped, np.asarray(unit, dtype=np.float32))
        action = agent.act(obs, info)
        np.testing.assert_allclose(action, expected, rtol=1e-6, atol=1e-12)
        obs, *_, info = raw.step(action)
        wobs, *_ = wrapped.step(unit)
        np.testing.assert_allclose(wobs["achieved_goal"], obs["achieved_goal"], atol=1e-9)
    # predict with per-env state, episode_start resetting it, gives the same actions
    states, first = None, None
    obs, _ = raw.reset(seed=8)
    for k in range(4):
        a, states = agent.predict(obs, state=states, episode_start=np.array([k == 0]))
        first = a if k == 0 else first
        obs, *_ = raw.step(a)
    a0, _ = agent.predict(raw.reset(seed=8)[0], state=states, episode_start=np.array([True]))
    np.testing.assert_array_equal(a0, first)


def test_random_conditions_draw_per_episode_deterministically() -> None:
    from agents.sb3 import RandomConditions, default_conditions

    micro = default_conditions(MICRO, {"terminate_on_success": False})
    assert micro.zoom is not None and micro.zoom_change_prob > 0 and micro.trajectory is None
    assert set(micro.drawn()) == {
        "noise_px",
        "latency_frames",
        "dropout_prob",
        "zoom",
        "zoom_schedule",
    }
    trajectory = default_conditions("uvs_gym/PA10Trajectory-v0", {"n_p": 2.0})
    assert trajectory.trajectory and trajectory.n_p is None and trajectory.zoom is None
    assert default_conditions(PA10).zoom is None

    def draws(seed: int) -> list[dict[str, Any]]:
        env = RandomConditions(MICRO, micro)
        out = []
        for k in range(8):
            env.reset(seed=seed if k == 0 else None)
            base = env.unwrapped
            out.append({**env.drawn, "latency": base.latency_frames, "zoom0": base.task.zoom0})
        return out

    a, b = draws(3), draws(3)
    assert a == b and a != draws(4)
    assert len({d["noise_px"] for d in a}) == 8 and all(0 <= d["noise_px"] <= 0.6 for d in a)
    assert {d["latency"] for d in a} <= {0, 1, 2, 3} and len({d["latency"] for d in a}) > 1
    assert all(d["latency"] == d["latency_frames"] and d["zoom0"] == d["zoom"] for d in a)
    assert all(0.9 <= d["zoom"] <= 4.5 and d["terminate_on_success"] is False for d in a)
    assert any("zoom_schedule" in d for d in a) and any("zoom_schedule" not in d for d in a)
    with pytest.raises(ValueError, match="noise_px"):
        tb.train(_config(Path("unused"), "sac", conditions={"noise_px": [1.0, 0.5]}))


def test_a_model_warns_outside_its_conditions_and_evaluate_refuses_another_task(
    tmp_path: Path,
) -> None:
    result = tb.train(_config(tmp_path, "sac", conditions={}, history=1))
    meta = json.loads(result.hyperparams_path.read_text())
    assert meta["conditions"]["latency_frames"] == [0, 3] and meta["history"]["k"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        SB3Agent(result.model_path, gym.make(MICRO, latency_frames=3, zoom=4.0))  # inside
    with pytest.warns(UserWarning, match=r"noise_px=2 \(trained over 0-0.6\)"):
        SB3Agent(result.model_path, gym.make(MICRO, noise_px=2.0))
    with pytest.warns(UserWarning, match="features='pixels'"):
        SB3Agent(result.model_path, gym.make(MICRO, features="pixels"))
    with pytest.warns(UserWarning, match="running on uvs_gym/MicroTrajectory-v0"):
        SB3Agent(result.model_path, gym.make("uvs_gym/MicroTrajectory-v0"))
    with pytest.raises(ValueError, match="trained on uvs_gym/MicroPosition-v0"):
        tb.evaluate(result.model_path, "uvs_gym/MicroTrajectory-v0")
    assert tb.main(["--evaluate", str(result.model_path), "--env", "uvs_gym/MicroTrajectory-v0"])


def test_a_short_run_ends_evaluated_and_its_files_are_strict_json(tmp_path: Path) -> None:
    """A final error of inf (features lost) is written as null, which JSON.parse accepts; a
    run shorter than its evaluation period still gets an evaluation, a log row and a curve."""
    from agents.jsonio import dumps

    def refuse(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    assert json.loads(dumps({"e": [float("inf"), np.float64("nan"), np.int64(2)]})) == {
        "e": [None, None, 2]
    }
    cfg = _config(tmp_path, "sac", final_eval=True, timesteps=210, eval_freq=5000)
    cfg.n_eval_episodes = 2
    result = tb.train(cfg)  # shorter than --eval-freq: one evaluation at its end
    meta = json.loads(result.hyperparams_path.read_text(), parse_constant=refuse)
    assert meta["final_evaluation"]["seeds"] == list(range(20))
    assert [row["timesteps"] for row in meta["eval_log"]] == [210]
    assert result.curve_path is not None and result.curve_path.read_bytes().startswith(b"\x89PNG")
    csv_rows = (tmp_path / "MicroPosition-v0_sac_eval_log.csv").read_text().splitlines()
    assert len(csv_rows) == 2 and csv_rows[1].startswith("210,")
