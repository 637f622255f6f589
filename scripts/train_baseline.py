"""Train the learned baseline: a Stable-Baselines3 policy on a registered uvs_gym env.

Goal envs (Dict observation with ``achieved_goal`` / ``desired_goal`` and ``compute_reward``)
get SAC or TD3 with hindsight experience replay (``HerReplayBuffer``, "future" goals) by
default, with the FetchReach settings of rl-baselines3-zoo (MultiInputPolicy, gamma 0.95,
learning rate 1e-3, batch 256, [64, 64] networks, normalised observations); PPO runs without
HER. Actions are rescaled to [-1, 1] (Gymnasium's ``RescaleAction``) and observations
normalised by ``VecNormalize`` (``norm_obs=True``, ``norm_reward=False``); ``agents.SB3Agent``
undoes both, so the trained model runs on raw observations and returns physical velocities.

Writes to ``--out``: ``NAME.zip`` (the model), ``NAME_vecnormalize.pkl``,
``NAME_hyperparams.json`` (the exact settings, the budget and the final evaluation),
``NAME_eval_log.csv`` and ``NAME_learning_curve.png`` (success rate and mean reward against
env steps and wall time), ``best/`` (the best evaluated model and its statistics: success
rate, then mean reward, of the ``EvalCallback`` episodes), ``checkpoints/`` (model,
VecNormalize and the newest replay buffer), ``eval/evaluations.npz`` and TensorBoard logs in
``tb/``. At the end both the final and the best model are run through
``agents.runner.run_episode`` on seeds 0-19 (results in the JSON). Ctrl-C (or SIGTERM)
saves a checkpoint; ``--resume CHECKPOINT`` continues from one (the step count goes on to
``--timesteps``).
``--seeds S ...`` trains one run per seed, each in ``out/seed_<S>`` with its own model and logs,
and lists them in ``out/seeds_summary.json``; with ``--ray [ADDRESS]`` each run is a Ray task
(a local Ray instance, or the cluster at ADDRESS), reserving ``--n-envs`` CPUs.
``--hyperparams learning_rate=lin_1e-3`` decays the learning rate linearly to 0. The shipped
baselines and the reasons for each setting: ``agents/baselines/README.md``.

Training-only helpers (``agents.sb3``): ``--action-scale`` maps the policy's [-1, 1] onto a
fraction of the speed bounds; features lost count as a time-out (``LostAsTimeout``, on by
default); ``--goal-error-features`` feeds the goal error in px to the networks
(``GoalErrorExtractor``); ``--random-step`` draws MicroPosition's step direction per episode;
``--action-penalty C`` subtracts C x ||a||^2 from the training reward (``ActionPenalty``);
``--previous-action`` appends the previous action to the observation (``PreviousAction``);
``--action-power P`` bends the policy's u to sign(u)|u|^P (finer steps near zero).

    python scripts/train_baseline.py --env uvs_gym/MicroPosition-v0 --timesteps 100000
    python scripts/train_baseline.py --env uvs_gym/MicroPosition-v0 --goal-error-features \\
        --env-kwargs terminate_on_success=False --eval-env-kwargs --action-scale 0.15
    python scripts/train_baseline.py --env uvs_gym/PA10ShapeAlign-v0 --algo td3 \\
        --env-kwargs reward_type=sparse --hyperparams "policy_kwargs={'net_arch': [256, 256]}"
    python scripts/train_baseline.py --env uvs_gym/MicroPosition-v0 --seeds 0 1 2 --ray
    python scripts/train_baseline.py --env uvs_gym/MicroPosition-v0 --seeds 0 1 --ray auto
    python scripts/train_baseline.py --resume runs/m/checkpoints/m_50000_steps.zip
    python scripts/train_baseline.py --evaluate agents/baselines/MicroPosition-v0_sac.zip
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first mujoco import

import argparse
import ast
import copy
import csv
import inspect
import json
import platform
import signal
import sys
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import uvs_gym  # noqa: F401  (registers the ids)
from agents.distributed import add_ray_option, check_ray_option, ray_map
from agents.runner import run_episode
from agents.sb3 import (
    GOAL_ERROR_EXTRACTOR,
    META_ATTR,
    SB3Agent,
    algo_class,
    check_power,
    ensure_registered,
    hyperparams_path_for,
    make_env,
    resolve_class,
    scaled_box,
    space_to_dict,
    vecnormalize_path_for,
)

ALGOS = ("sac", "td3", "ppo")
HER_ALGOS = ("sac", "td3")
EVAL_SEEDS = tuple(range(20))  # the final evaluation: run_episode on seeds 0-19
# rl-baselines3-zoo, hyperparams/sac.yml and td3.yml, FetchReach (HER, normalize: true)
ZOO_HER: dict[str, Any] = {
    "policy": "MultiInputPolicy",
    "batch_size": 256,
    "gamma": 0.95,
    "learning_rate": 1e-3,
    "learning_starts": 1000,
    "replay_buffer_kwargs": {"goal_selection_strategy": "future", "n_sampled_goal": 4},
    "policy_kwargs": {"net_arch": [64, 64]},
}
DEFAULTS: dict[str, dict[str, Any]] = {
    "sac": {**ZOO_HER, "ent_coef": "auto", "tau": 0.005},
    "td3": {**ZOO_HER, "noise_std": 0.2},  # Gaussian exploration noise on the [-1, 1] action
    "ppo": {  # SB3's defaults, smaller networks
        "policy": "MultiInputPolicy",
        "n_steps": 1024,
        "batch_size": 64,
        "n_epochs": 10,
        "gamma": 0.99,
        "gae_lambda": 0.95,
        "learning_rate": 3e-4,
        "ent_coef": 0.0,
        "policy_kwargs": {"net_arch": [64, 64]},
    },
}
SCRIPT_KEYS = ("noise_std",)  # hyperparameters this script turns into SB3 objects


@dataclass
class TrainConfig:
    """One training run (what the command line says)."""

    env_id: str
    algo: str = "sac"
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    eval_env_kwargs: dict[str, Any] | None = None  # None: the training env's kwargs
    hyperparams: dict[str, Any] = field(default_factory=dict)  # overrides of DEFAULTS[algo]
    timesteps: int = 100_000  # the total budget (a resumed run trains up to it)
    n_envs: int = 1
    seed: int = 0
    out: Path = Path("runs/baseline")
    name: str | None = None  # default: "<env name>_<algo>"
    resume: Path | None = None
    her: bool | None = None  # None: HER for SAC/TD3 on goal envs
    normalize: bool = True
    norm_obs_keys: list[str] | None = None  # VecNormalize's keys (None: all)
    lost_as_timeout: bool = True  # training envs: features lost = a time-out (LostAsTimeout)
    action_scale: float = 1.0  # the policy's [-1, 1] is this fraction of the action bounds
    action_power: float = 1.0  # the policy's u becomes sign(u)|u|^power before the rescaling
    random_step: bool = False  # training envs: MicroPosition's step direction drawn per episode
    action_penalty: float = 0.0  # training envs: reward less this x ||a||^2 (ActionPenalty)
    previous_action: bool = False  # the previous action in the observation (PreviousAction)
    eval_freq: int = 5_000  # env steps between evaluations (0: none)
    n_eval_episodes: int = 20
    checkpoint_freq: int = 25_000  # env steps between checkpoints (0: none)
    final_eval: bool = True  # run_episode on EVAL_SEEDS at the end
    keep_best: bool = True  # also save the best evaluated model (success rate, then reward)
    progress_bar: bool = True
    torch_threads: int = 1
    verbose: int = 0

    @property
    def run_name(self) -> str:
        return self.name or f"{self.env_id.split('/')[-1]}_{self.algo}"


@dataclass
class TrainResult:
    model_path: Path
    vecnormalize_path: Path | None
    hyperparams_path: Path
    curve_path: Path | None
    num_timesteps: int
    wall_time_s: float
    interrupted: bool
    evaluation: dict[str, Any] | None
    model: Any = field(default=None, repr=False)  # the trained model, in memory
    vecnormalize: Any = field(default=None, repr=False)  # its VecNormalize (env closed)


# -- input checks (before anything trains) --------------------------------------------------
def parse_kwargs(items: Sequence[str] | None, what: str = "--env-kwargs") -> dict[str, Any]:
    """``["zoom=4", "reward_type=sparse"]`` -> ``{"zoom": 4, "reward_type": "sparse"}``.

    Values are Python literals (``ast.literal_eval``); a value that is not one is a string.
    """
    out: dict[str, Any] = {}
    for item in items or ():
        key, sep, text = item.partition("=")
        if not sep or not key.isidentifier():
            raise ValueError(f"{what}: expected key=value, got {item!r}")
        try:
            out[key] = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            out[key] = text
    return out


def check_env(env_id: str, env_kwargs: Mapping[str, Any]) -> gym.Env:
    """The env built once (ValueError for an unknown id or kwargs it rejects)."""
    ensure_registered(env_id)
    if env_id not in gym.registry:
        ours = [k for k in gym.registry if k.startswith("uvs_gym/")]
        raise ValueError(f"unknown env id {env_id!r}; registered uvs_gym ids: {ours}")
    try:
        return gym.make(env_id, **dict(env_kwargs))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{env_id} rejects env kwargs {dict(env_kwargs)}: {exc}") from None


def is_goal_env(env: gym.Env) -> bool:
    space = env.observation_space
    return (
        isinstance(space, gym.spaces.Dict)
        and {"achieved_goal", "desired_goal"} <= set(space.spaces)
        and callable(getattr(env.unwrapped, "compute_reward", None))
    )


def resolve_hyperparams(cfg: TrainConfig, goal_env: bool) -> dict[str, Any]:
    """The algorithm's defaults, updated by ``cfg.hyperparams``, checked against its
    constructor (ValueError for an unknown key), JSON-able."""
    if cfg.algo not in ALGOS:
        raise ValueError(f"unknown algorithm {cfg.algo!r}; choose one of {ALGOS}")
    her = cfg.her if cfg.her is not None else (goal_env and cfg.algo in HER_ALGOS)
    if her and not goal_env:
        raise ValueError(f"HER needs a goal env (achieved/desired goal); {cfg.env_id} is not one")
    if her and cfg.algo not in HER_ALGOS:
        raise ValueError(f"HER needs an off-policy algorithm ({HER_ALGOS}), not {cfg.algo}")
    params = json.loads(json.dumps(DEFAULTS[cfg.algo]))
    if not her:
        params.pop("replay_buffer_kwargs", None)
    params.update(cfg.hyperparams)
    extractor = (params.get("policy_kwargs") or {}).get("features_extractor_class")
    if isinstance(extractor, str):
        resolve_class(extractor)  # ValueError now, not after the set-up
    if her:
        params["replay_buffer_class"] = "HerReplayBuffer"
        if cfg.action_penalty:  # relabelled rewards need the stored action cost
            params["replay_buffer_kwargs"] = {
                **params.get("replay_buffer_kwargs", {}),
                "copy_info_dict": True,
            }
    if cfg.algo in HER_ALGOS:
        params.setdefault("buffer_size", int(min(1_000_000, max(cfg.timesteps, 1000))))
    valid = set(inspect.signature(algo_class(cfg.algo).__init__).parameters) - {"self", "env"}
    unknown = sorted(set(params) - valid - set(SCRIPT_KEYS))
    if unknown:
        raise ValueError(
            f"{cfg.algo} has no hyperparameter(s) {unknown}; valid: {sorted(valid | {'noise_std'})}"
        )
    try:
        json.dumps(params)
    except TypeError as exc:
        raise ValueError(f"hyperparameters must be JSON-able literals: {exc}") from None
    learning_rate(params.get("learning_rate", 1e-3))
    return params


def learning_rate(value: Any) -> Any:
    """A number, or ``"lin_<x>"`` (rl-baselines3-zoo's notation): x decayed linearly to 0
    over the run (SB3's ``LinearSchedule``)."""
    if isinstance(value, str):
        try:
            start = float(value.removeprefix("lin_")) if value.startswith("lin_") else None
        except ValueError:
            start = None
        if start is None or not start > 0:
            raise ValueError(f"learning_rate={value!r}: give a number or 'lin_<number>'")
        from stable_baselines3.common.utils import LinearSchedule

        return LinearSchedule(start, 0.0, 1.0)
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ValueError(f"learning_rate={value!r} must be a positive number or 'lin_<number>'")
    return float(value)


def check_config(cfg: TrainConfig) -> tuple[dict[str, Any], gym.Env]:
    """Every check of the run's input; returns the resolved hyperparameters and the env."""
    if cfg.algo not in ALGOS:
        raise ValueError(f"unknown algorithm {cfg.algo!r}; choose one of {ALGOS}")
    if cfg.timesteps < 1 or cfg.n_envs < 1 or cfg.n_eval_episodes < 1:
        raise ValueError("--timesteps, --n-envs and --n-eval-episodes must be >= 1")
    if cfg.eval_freq < 0 or cfg.checkpoint_freq < 0:
        raise ValueError("--eval-freq and --checkpoint-freq must be >= 0")
    env = check_env(cfg.env_id, cfg.env_kwargs)
    if cfg.eval_env_kwargs is not None:
        check_env(cfg.env_id, cfg.eval_env_kwargs).close()
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(f"{cfg.env_id} has a {env.action_space!r}; this script needs a Box")
    scaled_box(env.action_space, cfg.action_scale)  # ValueError outside (0, 1]
    check_power(cfg.action_power)
    if cfg.random_step:
        make_env(cfg.env_id, cfg.env_kwargs, random_step=True).close()  # ValueError if no step
    if cfg.action_penalty:
        make_env(cfg.env_id, cfg.env_kwargs, action_penalty=cfg.action_penalty).close()
    params = resolve_hyperparams(cfg, is_goal_env(env))
    if cfg.resume is not None:
        check_checkpoint(cfg, env)
    return params, env


def check_checkpoint(cfg: TrainConfig, env: gym.Env) -> None:
    """The checkpoint exists, is of ``cfg.algo`` and was trained on ``env``'s spaces."""
    assert cfg.resume is not None
    if not cfg.resume.is_file():
        raise FileNotFoundError(f"checkpoint {cfg.resume} does not exist")
    agent = SB3Agent(cfg.resume, env, algo=cfg.algo, vecnormalize=cfg.normalize)
    saved = agent.meta.get("algo")
    if saved is not None and saved != cfg.algo:
        raise ValueError(f"checkpoint {cfg.resume} is a {saved} model, not {cfg.algo}")


def config_from_checkpoint(path: Path, overrides: Mapping[str, Any]) -> TrainConfig:
    """A run's config from a checkpoint's metadata, updated by what the command line gave."""
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    from agents.sb3 import _zip_data

    meta = _zip_data(path).get(META_ATTR)
    if not isinstance(meta, Mapping) or "config" not in meta:
        raise ValueError(f"{path} was not written by this script (no {META_ATTR})")
    saved = dict(meta["config"])
    for key in ("env_id", "algo", "env_kwargs", "hyperparams", "action_scale", "n_envs", "her"):
        given = overrides.get(key)
        if given is not None and given != saved.get(key):
            flag = key.replace("_id", "").replace("_", "-")
            raise ValueError(
                f"--{flag} {given!r}: {path} was trained with {saved.get(key)!r}; a resumed run "
                f"keeps the checkpoint's settings"
            )
    saved.update({k: v for k, v in overrides.items() if v is not None})
    saved["out"] = Path(saved["out"])
    saved["resume"] = path
    known = set(inspect.signature(TrainConfig).parameters)
    return TrainConfig(**{k: v for k, v in saved.items() if k in known})


# -- building ---------------------------------------------------------------------------------
def make_vec(
    cfg: TrainConfig, env_kwargs: Mapping[str, Any], n_envs: int, seed: int, training: bool
) -> Any:
    """``make_vec_env`` of the rescaled env (``SubprocVecEnv`` when ``n_envs`` > 1); training
    envs report a loss of the features as a time-out (``cfg.lost_as_timeout``)."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    return make_vec_env(
        make_env,
        n_envs=n_envs,
        seed=seed,
        env_kwargs={
            "env_id": cfg.env_id,
            "env_kwargs": dict(env_kwargs),
            "lost_as_timeout": training and cfg.lost_as_timeout,
            "action_scale": cfg.action_scale,
            "action_power": cfg.action_power,
            "random_step": training and cfg.random_step,
            "action_penalty": cfg.action_penalty if training else 0.0,
            "previous_action": cfg.previous_action,
        },
        vec_env_cls=SubprocVecEnv if n_envs > 1 else DummyVecEnv,
    )


def build_model(cfg: TrainConfig, params: Mapping[str, Any], venv: Any) -> Any:
    """The SB3 model of ``params`` (HER, action noise as objects)."""
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.noise import NormalActionNoise

    kwargs = copy.deepcopy(dict(params))  # SB3 adds to policy_kwargs: keep params exact
    if "learning_rate" in kwargs:
        kwargs["learning_rate"] = learning_rate(kwargs["learning_rate"])
    if kwargs.get("replay_buffer_class") == "HerReplayBuffer":
        kwargs["replay_buffer_class"] = HerReplayBuffer
    policy_kwargs = kwargs.get("policy_kwargs") or {}
    if isinstance(policy_kwargs.get("features_extractor_class"), str):
        policy_kwargs["features_extractor_class"] = resolve_class(
            policy_kwargs["features_extractor_class"]
        )
    noise_std = kwargs.pop("noise_std", None)
    if noise_std is not None:
        n = venv.action_space.shape[0]
        kwargs["action_noise"] = NormalActionNoise(np.zeros(n), float(noise_std) * np.ones(n))
    return algo_class(cfg.algo)(
        env=venv,
        seed=cfg.seed,
        device="cpu",
        verbose=cfg.verbose,
        tensorboard_log=str(cfg.out / "tb"),
        **kwargs,
    )


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("uvs_gym", "stable_baselines3", "torch", "gymnasium", "mujoco", "numpy"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


# -- callbacks ----------------------------------------------------------------------------------
def _callbacks(cfg: TrainConfig, eval_env: Any, clock: Clock, log: EvalLog) -> list[Any]:
    from stable_baselines3.common.callbacks import (
        BaseCallback,
        CheckpointCallback,
        EvalCallback,
    )

    class TimedCheckpoint(CheckpointCallback):
        """SB3's checkpoints (model, replay buffer, VecNormalize) with the elapsed wall time in
        the model's metadata, keeping only the newest replay buffer (it is large)."""

        def _on_step(self) -> bool:
            if self.n_calls % self.save_freq == 0:
                getattr(self.model, META_ATTR)["wall_time_s"] = clock.elapsed()
                getattr(self.model, META_ATTR)["num_timesteps"] = self.num_timesteps
                for old in Path(self.save_path).glob(f"{self.name_prefix}_replay_buffer_*.pkl"):
                    old.unlink()
            return super()._on_step()

    class LogEval(BaseCallback):
        """After each evaluation: one row (steps, wall time, success rate, mean reward); with
        ``keep_best`` the best model so far (success rate, then mean reward) and its
        VecNormalize statistics go to ``best/``."""

        best: tuple[float, float] = (-np.inf, -np.inf)

        def _init_callback(self) -> None:
            old = getattr(self.model, META_ATTR).get("best")  # a resumed run's best so far
            if old:
                self.best = (float(old["success_rate"]), float(old["reward"]))

        def _on_step(self) -> bool:
            parent = self.parent
            assert parent is not None
            successes = getattr(parent, "_is_success_buffer", [])
            rate = float(np.mean(successes)) if successes else 0.0
            reward = float(parent.last_mean_reward)  # type: ignore[attr-defined]
            log.add(
                self.num_timesteps,
                clock.elapsed(),
                rate,
                reward,
                float(np.mean(parent.evaluations_length[-1])),  # type: ignore[attr-defined]
            )
            if cfg.keep_best and (rate, reward) > self.best:
                self.best = (rate, reward)
                meta = getattr(self.model, META_ATTR)
                meta.update(
                    best={"timesteps": self.num_timesteps, "success_rate": rate, "reward": reward},
                    wall_time_s=clock.elapsed(),
                    num_timesteps=self.num_timesteps,
                )
                path = best_path(cfg)
                path.parent.mkdir(parents=True, exist_ok=True)
                self.model.save(path)
                stats = self.model.get_vec_normalize_env()
                if stats is not None:
                    stats.save(str(vecnormalize_path_for(path)))
            return True

    callbacks: list[Any] = []
    if cfg.checkpoint_freq:
        callbacks.append(
            TimedCheckpoint(
                max(cfg.checkpoint_freq // cfg.n_envs, 1),
                str(cfg.out / "checkpoints"),
                name_prefix=cfg.run_name,
                save_replay_buffer=True,
                save_vecnormalize=True,
            )
        )
    if cfg.eval_freq:
        callbacks.append(
            EvalCallback(
                eval_env,
                n_eval_episodes=cfg.n_eval_episodes,
                eval_freq=max(cfg.eval_freq // cfg.n_envs, 1),
                log_path=str(cfg.out / "eval"),
                deterministic=True,
                callback_after_eval=LogEval(),
                verbose=cfg.verbose,
            )
        )
    return callbacks


def best_path(cfg: TrainConfig) -> Path:
    """Where the best evaluated model of a run is saved."""
    return cfg.out / "best" / f"{cfg.run_name}.zip"


class Clock:
    """Wall time of the run, continued across resumes."""

    def __init__(self, offset: float = 0.0) -> None:
        self.offset = offset
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return self.offset + time.perf_counter() - self.start


class EvalLog:
    """The evaluation rows, written to CSV as they come (a resumed run keeps the rows up to
    its checkpoint)."""

    FIELDS = ("timesteps", "wall_time_s", "success_rate", "mean_reward", "mean_ep_length")

    def __init__(self, path: Path, keep_until: int | None = None) -> None:
        self.path = path
        self.rows: list[dict[str, float]] = []
        if keep_until is not None and path.is_file():
            with path.open() as f:
                self.rows = [
                    {k: float(v) for k, v in row.items()}
                    for row in csv.DictReader(f)
                    if float(row["timesteps"]) <= keep_until
                ]
        self._write()

    def add(self, *values: float) -> None:
        self.rows.append(dict(zip(self.FIELDS, values, strict=True)))
        self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.FIELDS)
            writer.writeheader()
            writer.writerows(self.rows)


def plot_learning_curve(rows: Sequence[Mapping[str, float]], path: Path, title: str) -> Path:
    """Success rate and mean reward against env steps and wall time (a 2 x 2 figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["timesteps"] for r in rows], dtype=float)
    wall = np.array([r["wall_time_s"] for r in rows], dtype=float) / 60.0
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharey="row")
    for col, (x, label) in enumerate(((steps, "env steps"), (wall, "wall time (min)"))):
        for row, (key, ylabel) in enumerate(
            (("success_rate", "success rate"), ("mean_reward", "mean episode reward"))
        ):
            ax = axes[row, col]
            ax.plot(x, [r[key] for r in rows], marker="o", markersize=3)
            ax.set_xlabel(label)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        axes[0, col].set_ylim(-0.05, 1.05)
    fig.suptitle(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


# -- evaluation ---------------------------------------------------------------------------------
def evaluate(
    model_path: str | Path,
    env_id: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    seeds: Sequence[int] = EVAL_SEEDS,
) -> dict[str, Any]:
    """The model as an SB3Agent through ``agents.runner.run_episode`` on ``seeds``: success
    rate, final true error (px) and episode length. Env and kwargs default to the model's."""
    from agents.sb3 import _zip_data

    meta = _zip_data(Path(model_path)).get(META_ATTR) or {}
    config = meta.get("config", {})
    env_id = env_id or config.get("env_id")
    if env_id is None:
        raise ValueError(f"{model_path}: pass the env id to evaluate it on")
    if env_kwargs is None:
        env_kwargs = config.get("eval_env_kwargs")
        env_kwargs = config.get("env_kwargs", {}) if env_kwargs is None else env_kwargs
    env = check_env(env_id, env_kwargs or {})
    agent = SB3Agent(model_path, env)
    episodes = [run_episode(env, agent, seed) for seed in seeds]
    env.close()
    failed = [e.failed for e in episodes if e.failed]
    if failed:
        raise RuntimeError(f"evaluation episodes failed: {failed[:3]}")
    final = np.array([e.final_true_error_px for e in episodes])
    return {
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "seeds": list(seeds),
        "success_rate": float(np.mean([e.success for e in episodes])),
        "final_true_error_px": final.tolist(),
        "final_true_error_px_median": float(np.median(final)),
        "final_true_error_px_mean": float(np.mean(final)),
        "final_true_error_px_max": float(np.max(final)),
        "mean_steps": float(np.mean([e.steps for e in episodes])),
        "features_lost": int(sum(e.features_lost for e in episodes)),
    }


# -- training -----------------------------------------------------------------------------------
def train(cfg: TrainConfig) -> TrainResult:
    """Train (or resume) one run; every input is checked before training starts."""
    params, probe_env = check_config(cfg)
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(max(cfg.torch_threads, 1))
    cfg.out.mkdir(parents=True, exist_ok=True)
    name = cfg.run_name
    model_path = cfg.out / f"{name}.zip"
    hp_path = hyperparams_path_for(model_path)
    eval_kwargs = cfg.env_kwargs if cfg.eval_env_kwargs is None else cfg.eval_env_kwargs

    venv = make_vec(cfg, cfg.env_kwargs, cfg.n_envs, cfg.seed, training=True)
    eval_venv = make_vec(cfg, eval_kwargs, 1, cfg.seed + 1000, training=False)
    if cfg.normalize:
        if cfg.resume is not None:
            stats = vecnormalize_path_for(cfg.resume)
            venv = VecNormalize.load(str(stats), venv)
            venv.training = True
            eval_venv = VecNormalize.load(str(stats), eval_venv)
        else:
            keys = cfg.norm_obs_keys
            venv = VecNormalize(
                venv, norm_obs=True, norm_reward=False, gamma=params["gamma"], norm_obs_keys=keys
            )
            eval_venv = VecNormalize(
                eval_venv, norm_obs=True, norm_reward=False, norm_obs_keys=keys
            )
        eval_venv.training = False
        eval_venv.norm_reward = False

    meta: dict[str, Any] = {
        "algo": cfg.algo,
        "config": {
            **{k: v for k, v in asdict(cfg).items() if k not in ("out", "resume")},
            "out": str(cfg.out),
        },
        "hyperparams": params,
        "rescale_action": True,
        "action_scale": cfg.action_scale,
        "action_power": cfg.action_power,
        "previous_action": cfg.previous_action,
        "normalize_obs": cfg.normalize,
        "env_observation_space": space_to_dict(probe_env.observation_space),
        "env_action_space": space_to_dict(probe_env.action_space),
        "versions": versions(),
        "command": " ".join(sys.argv) if Path(sys.argv[0]).name == "train_baseline.py" else None,
        "resumed_from": [],
    }
    probe_env.close()
    if cfg.resume is not None:
        model = algo_class(cfg.algo).load(
            cfg.resume, env=venv, device="cpu", tensorboard_log=str(cfg.out / "tb")
        )
        old = dict(getattr(model, META_ATTR, {}))
        meta["resumed_from"] = [*old.get("resumed_from", []), str(cfg.resume)]
        meta["wall_time_s"] = float(old.get("wall_time_s", 0.0))
        buffer = _replay_buffer_path_for(cfg.resume)
        if hasattr(model, "load_replay_buffer"):
            if buffer.is_file():
                with warnings.catch_warnings():  # a new episode starts: truncating is right
                    warnings.filterwarnings("ignore", "The last trajectory", UserWarning)
                    model.load_replay_buffer(buffer, truncate_last_traj=True)
            else:  # refill the buffer before the updates go on
                print(f"no replay buffer {buffer}: collecting {model.learning_starts} steps first")
                model.learning_starts += model.num_timesteps
    else:
        model = build_model(cfg, params, venv)
    setattr(model, META_ATTR, meta)
    clock = Clock(float(meta.get("wall_time_s", 0.0)))
    log = EvalLog(
        cfg.out / f"{name}_eval_log.csv",
        keep_until=model.num_timesteps if cfg.resume is not None else None,
    )
    _write_json(hp_path, meta)

    remaining = max(cfg.timesteps - model.num_timesteps, 0)
    interrupted = False
    previous = signal.getsignal(signal.SIGTERM)
    signal.signal(signal.SIGTERM, _interrupt)  # `kill` saves a checkpoint as Ctrl-C does
    try:
        if remaining:
            model.learn(
                total_timesteps=remaining,
                callback=_callbacks(cfg, eval_venv, clock, log),
                reset_num_timesteps=cfg.resume is None,
                tb_log_name=name,
                progress_bar=cfg.progress_bar,
            )
    except KeyboardInterrupt:
        interrupted = True
    finally:
        signal.signal(signal.SIGTERM, previous)
    wall = clock.elapsed()
    meta.update(wall_time_s=wall, num_timesteps=int(model.num_timesteps))
    if interrupted:
        model_path = save_checkpoint(model, cfg.out / "checkpoints", name)
        print(f"\ninterrupted at {model.num_timesteps} steps; checkpoint: {model_path}")
        print(f"resume with: python scripts/train_baseline.py --resume {model_path}")
    else:
        model.save(model_path)
        stats_path = vecnormalize_path_for(model_path)
        if cfg.normalize:
            model.get_vec_normalize_env().save(str(stats_path))
    stats_file = vecnormalize_path_for(model_path) if cfg.normalize else None
    curve = None
    if log.rows:
        curve = plot_learning_curve(
            log.rows,
            cfg.out / f"{name}_learning_curve.png",
            f"{cfg.algo.upper()} on {cfg.env_id}, training kwargs {cfg.env_kwargs}, "
            f"evaluated with {eval_kwargs or 'the defaults'}",
        )
    evaluation = best_evaluation = None
    if cfg.final_eval and not interrupted:
        evaluation = evaluate(model_path, cfg.env_id, eval_kwargs)
        if best_path(cfg).is_file():
            best_evaluation = evaluate(best_path(cfg), cfg.env_id, eval_kwargs)
    meta["training_budget"] = {
        "env_steps": int(model.num_timesteps),
        "wall_time_s": round(wall, 1),
        "n_envs": cfg.n_envs,
        "machine": f"{os.cpu_count()} cores, torch threads {cfg.torch_threads}",
    }
    meta["final_evaluation"] = evaluation
    meta["best_model_evaluation"] = best_evaluation
    meta["eval_log"] = log.rows
    meta["interrupted_checkpoint"] = str(model_path) if interrupted else None
    _write_json(hp_path, meta)
    for vec in (venv, eval_venv):
        try:
            vec.close()
        except (OSError, EOFError):  # SubprocVecEnv workers already ended by Ctrl-C
            pass
    return TrainResult(
        model_path=model_path,
        vecnormalize_path=stats_file,
        hyperparams_path=hp_path,
        curve_path=curve,
        num_timesteps=int(model.num_timesteps),
        wall_time_s=wall,
        interrupted=interrupted,
        evaluation=evaluation,
        model=model,
        vecnormalize=model.get_vec_normalize_env(),
    )


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _replay_buffer_path_for(checkpoint: Path) -> Path:
    """``NAME_<N>_steps.zip`` -> ``NAME_replay_buffer_<N>_steps.pkl`` (SB3's naming)."""
    stats = vecnormalize_path_for(checkpoint)
    return stats.with_name(stats.name.replace("_vecnormalize_", "_replay_buffer_"))


def save_checkpoint(model: Any, folder: Path, name: str) -> Path:
    """Model, VecNormalize and replay buffer, named as SB3's ``CheckpointCallback`` does."""
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{name}_{model.num_timesteps}_steps.zip"
    model.save(path)
    stats = model.get_vec_normalize_env()
    if stats is not None:
        stats.save(str(vecnormalize_path_for(path)))
    if getattr(model, "replay_buffer", None) is not None:
        for old in folder.glob(f"{name}_replay_buffer_*.pkl"):
            old.unlink()
        model.save_replay_buffer(_replay_buffer_path_for(path))
    return path


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    path.write_text(json.dumps(data, indent=2, default=str) + "\n")


# -- several runs (seeds) ----------------------------------------------------------------------
def run_summary(cfg: TrainConfig) -> dict[str, Any]:
    """Train one run and describe it in plain data (what a Ray task sends back)."""
    result = train(cfg)
    evaluation = {k: v for k, v in (result.evaluation or {}).items() if k != "final_true_error_px"}
    return {
        "seed": cfg.seed,
        "out": str(cfg.out),
        "model": str(result.model_path),
        "num_timesteps": result.num_timesteps,
        "wall_time_s": round(result.wall_time_s, 1),
        "interrupted": result.interrupted,
        "evaluation": evaluation or None,
    }


def train_seeds(
    cfg: TrainConfig, seeds: Sequence[int], ray_address: str | bool | None = False
) -> list[dict[str, Any]]:
    """One run of ``cfg`` per seed, each writing its own model and logs to ``out/seed_<S>``:
    in turn in this process, or each as a Ray task (``ray_address`` True or None: a local Ray
    instance; otherwise the cluster's address), reserving ``n_envs`` CPUs. The input is checked
    once before any run starts; ``out/seeds_summary.json`` lists the runs in seed order."""
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds must be distinct seeds, got {list(seeds)}")
    if cfg.resume is not None:
        raise ValueError("--seeds starts new runs; resume each run on its own with --resume")
    check_config(cfg)[1].close()
    runs = [
        replace(
            cfg,
            seed=seed,
            out=cfg.out / f"seed_{seed}",
            progress_bar=cfg.progress_bar and ray_address is False,
        )
        for seed in seeds
    ]
    if ray_address is False:
        rows = []
        for run in runs:
            rows.append(run_summary(run))
            if rows[-1]["interrupted"]:  # Ctrl-C: that run saved a checkpoint; stop here
                break
    else:
        if __name__ != "__main__":  # imported (tests): ship this module's code, not its name
            import ray.cloudpickle

            ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
        address = None if ray_address is True else ray_address
        rows = list(ray_map(run_summary, runs, address, num_cpus=cfg.n_envs))
    rows.sort(key=lambda row: list(seeds).index(row["seed"]))
    rates = [r["evaluation"]["success_rate"] for r in rows if r["evaluation"]]
    summary = {
        "env_id": cfg.env_id,
        "algo": cfg.algo,
        "seeds": list(seeds),
        "backend": "this process"
        if ray_address is False
        else f"ray ({'local' if ray_address is True else ray_address})",
        "success_rate_mean": float(np.mean(rates)) if rates else None,
        "success_rate_min": float(np.min(rates)) if rates else None,
        "runs": rows,
    }
    cfg.out.mkdir(parents=True, exist_ok=True)
    _write_json(cfg.out / "seeds_summary.json", summary)
    return rows


# -- command line -------------------------------------------------------------------------------
def parse_args(argv: Sequence[str] | None = None) -> tuple[str, Any]:
    """("train", TrainConfig), ("seeds", (TrainConfig, seeds, ray address or False)),
    ("resume", (checkpoint, given options)) or ("evaluate", (model path, env id, env kwargs))."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", help="a registered env id, e.g. uvs_gym/MicroPosition-v0")
    parser.add_argument("--env-kwargs", nargs="*", metavar="KEY=VALUE", help="env arguments")
    parser.add_argument(
        "--eval-env-kwargs",
        nargs="*",
        metavar="KEY=VALUE",
        help="arguments of the evaluation env (default: --env-kwargs; none given: defaults)",
    )
    parser.add_argument("--algo", help=f"one of {', '.join(ALGOS)} (default sac)")
    parser.add_argument(
        "--hyperparams", nargs="*", metavar="KEY=VALUE", help="override algorithm settings"
    )
    parser.add_argument("--timesteps", type=int, help="total env steps (default 100000)")
    parser.add_argument("--n-envs", type=int, help="parallel envs (SubprocVecEnv when > 1)")
    parser.add_argument("--seed", type=int)
    parser.add_argument(
        "--seeds", type=int, nargs="+", metavar="SEED", help="one run per seed, in out/seed_<S>"
    )
    add_ray_option(parser, "with --seeds: the runs")
    parser.add_argument("--out", type=Path, help="output folder (default runs/<name>)")
    parser.add_argument("--name", help="file name stem (default <env>_<algo>)")
    parser.add_argument("--resume", type=Path, metavar="CHECKPOINT", help="continue a run")
    parser.add_argument("--no-her", action="store_true", help="SAC/TD3 without HER")
    parser.add_argument(
        "--goal-error-features",
        action="store_true",
        help="policy input: the goal error in px inside the network (agents.sb3."
        "GoalErrorExtractor); VecNormalize on 'observation' only",
    )
    parser.add_argument(
        "--random-step",
        action="store_true",
        default=None,
        help="MicroPosition training envs: draw the step's direction per episode",
    )
    parser.add_argument(
        "--action-scale",
        type=float,
        help="the policy's [-1, 1] maps onto this fraction of the action bounds (default 1)",
    )
    parser.add_argument(
        "--action-power",
        type=float,
        metavar="P",
        help="the policy's u in [-1, 1] acts as sign(u)|u|^P (default 1: linear)",
    )
    parser.add_argument(
        "--previous-action",
        action="store_true",
        default=None,
        help="the policy also sees its previous action (agents.sb3.PreviousAction)",
    )
    parser.add_argument(
        "--action-penalty",
        type=float,
        metavar="C",
        help="training reward less C x ||a||^2 of the [-1, 1] action (default 0: none)",
    )
    parser.add_argument(
        "--lost-as-timeout",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="training envs report features lost as a time-out, not a terminal (default: on)",
    )
    parser.add_argument("--eval-freq", type=int, help="env steps between evaluations")
    parser.add_argument("--n-eval-episodes", type=int)
    parser.add_argument("--checkpoint-freq", type=int, help="env steps between checkpoints")
    parser.add_argument("--torch-threads", type=int)
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument(
        "--evaluate", type=Path, metavar="MODEL", help="only evaluate MODEL on seeds 0-19"
    )
    args = parser.parse_args(argv)
    try:
        env_kwargs = None if args.env_kwargs is None else parse_kwargs(args.env_kwargs)
        eval_kwargs = (
            None
            if args.eval_env_kwargs is None
            else parse_kwargs(args.eval_env_kwargs, "--eval-env-kwargs")
        )
        hyper = (
            None if args.hyperparams is None else parse_kwargs(args.hyperparams, "--hyperparams")
        )
    except ValueError as exc:
        parser.error(str(exc))
    if args.seeds is not None and (args.seed is not None or args.resume or args.evaluate):
        parser.error("--seeds starts one new run per seed: not with --seed, --resume, --evaluate")
    if args.ray is not False and args.seeds is None:
        parser.error("--ray runs the --seeds runs as Ray tasks: give --seeds")
    check_ray_option(parser, args.ray)
    if args.evaluate is not None:
        return "evaluate", (args.evaluate, args.env, eval_kwargs or env_kwargs)
    given: dict[str, Any] = {
        "env_id": args.env,
        "algo": args.algo,
        "env_kwargs": env_kwargs,
        "eval_env_kwargs": eval_kwargs,
        "hyperparams": hyper,
        "timesteps": args.timesteps,
        "n_envs": args.n_envs,
        "seed": args.seed,
        "out": args.out,
        "name": args.name,
        "her": False if args.no_her else None,
        "lost_as_timeout": args.lost_as_timeout,
        "action_scale": args.action_scale,
        "action_power": args.action_power,
        "random_step": args.random_step,
        "action_penalty": args.action_penalty,
        "previous_action": args.previous_action,
        "eval_freq": args.eval_freq,
        "n_eval_episodes": args.n_eval_episodes,
        "checkpoint_freq": args.checkpoint_freq,
        "torch_threads": args.torch_threads,
        "progress_bar": False if args.no_progress else None,
    }
    if args.resume is not None:
        return "resume", (args.resume, given)
    if args.env is None:
        parser.error("--env is required (or --resume CHECKPOINT, or --evaluate MODEL)")
    if args.goal_error_features:
        hyper = dict(hyper or {})
        hyper["policy_kwargs"] = {
            **DEFAULTS[args.algo or "sac"].get("policy_kwargs", {}),
            **hyper.get("policy_kwargs", {}),
            "features_extractor_class": GOAL_ERROR_EXTRACTOR,
        }
        given["hyperparams"] = hyper
        given["norm_obs_keys"] = ["observation"]
    cfg = TrainConfig(**{k: v for k, v in given.items() if v is not None})
    if args.out is None:
        cfg.out = Path("runs") / cfg.run_name
    if args.seeds is not None:
        return "seeds", (cfg, args.seeds, args.ray)
    return "train", cfg


def main(argv: Sequence[str] | None = None) -> int:
    mode, payload = parse_args(argv)
    try:
        if mode == "evaluate":
            path, env_id, env_kwargs = payload
            result = evaluate(path, env_id, env_kwargs)
            print(json.dumps({k: v for k, v in result.items() if k != "final_true_error_px"}))
            return 0
        if mode == "seeds":
            return _report_seeds(train_seeds(*payload))
        if mode == "resume":
            payload = config_from_checkpoint(*payload)
        result = train(payload)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        print(f"train_baseline.py: error: {exc}", file=sys.stderr)
        return 2
    print(f"model: {result.model_path}  ({result.num_timesteps} steps, {result.wall_time_s:.0f} s)")
    print(f"hyperparameters, budget and evaluation: {result.hyperparams_path}")
    if result.curve_path:
        print(f"learning curve: {result.curve_path}")
    if result.evaluation:
        e = result.evaluation
        print(
            f"run_episode on seeds 0-19: success {e['success_rate']:.0%}, final true error "
            f"median {e['final_true_error_px_median']:.2f} px, "
            f"max {e['final_true_error_px_max']:.2f} px"
        )
    return 1 if result.interrupted else 0


def _report_seeds(rows: Sequence[Mapping[str, Any]]) -> int:
    print(f"{'seed':>6} {'steps':>8} {'wall s':>8} {'success':>8} {'median px':>10}  model")
    for r in rows:
        e = r["evaluation"] or {}
        rate = f"{e['success_rate']:.0%}" if e else "-"
        median = f"{e['final_true_error_px_median']:.2f}" if e else "-"
        print(
            f"{r['seed']:>6} {r['num_timesteps']:>8} {r['wall_time_s']:>8.0f} {rate:>8} "
            f"{median:>10}  {r['model']}"
        )
    return 1 if any(r["interrupted"] for r in rows) else 0


if __name__ == "__main__":
    raise SystemExit(main())
