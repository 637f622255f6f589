"""One training run as data: :class:`TrainConfig`, the algorithms' defaults, and every check of
a run's input, made before anything trains (after rl-baselines3-zoo's hyperparameter handling).

The defaults are rl-baselines3-zoo's FetchReach settings (HER, normalised observations);
``hyperparams`` override them, checked against the algorithm's constructor.
"""

from __future__ import annotations

import inspect
import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from agents.sb3.conditions import Conditions, default_conditions
from agents.sb3.files import (
    ALGORITHMS,
    HER_ALGORITHMS,
    META_ATTR,
    algo_class,
    model_meta,
    resolve_class,
)
from agents.sb3.history import HistorySpec
from agents.sb3.residual import ResidualSpec, load_agent
from agents.sb3.wrappers import check_power, ensure_registered, make_env, scaled_box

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
SCRIPT_KEYS = ("noise_std",)  # hyperparameters this module turns into SB3 objects
SELECT_ON = ("success", "reward")  # how the best evaluated model is chosen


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
    name: str | None = None  # default: "<env name>_<algo>" (and "_residual")
    resume: Path | None = None
    her: bool | None = None  # None: HER for SAC/TD3 on goal envs
    normalize: bool = True
    norm_obs_keys: list[str] | None = None  # VecNormalize's keys (None: all)
    lost_as_timeout: bool = True  # training envs: features lost = a time-out (LostAsTimeout)
    action_scale: float = 1.0  # the policy's [-1, 1] is this fraction of the action bounds
    action_power: float = 1.0  # the policy's u becomes sign(u)|u|^power before the rescaling
    random_step: bool = False  # training envs: MicroPosition's step direction drawn per episode
    action_penalty: float = 0.0  # training envs: reward less this x ||a||^2 (ActionPenalty)
    log_reward_px: float = 0.0  # training envs: reward -log(1 + px / this) (LogReward; 0: -px)
    residual: str | None = None  # the policy corrects this law's action (sb3-residual)
    residual_scale: float = 0.7  # the correction's bound (ResidualSpec.scale)
    residual_kind: str = "gain"  # "gain" or "add" (agents.sb3.residual)
    history: int = 0  # the policy's last k actions in the observation (History)
    history_changes: bool = False  # and the last k feature and goal changes
    conditions: dict[str, Any] | None = None  # per-episode draws: {} the study's, or overrides
    eval_freq: int = 5_000  # env steps between evaluations (0: none)
    n_eval_episodes: int = 20
    checkpoint_freq: int = 25_000  # env steps between checkpoints (0: none)
    final_eval: bool = True  # run_episode on EVAL_SEEDS at the end
    keep_best: bool = True  # also save the best evaluated model (see select_on)
    select_on: str = "success"  # the best model: "success" (then reward) or "reward"
    progress_bar: bool = True
    torch_threads: int = 1
    verbose: int = 0

    @property
    def run_name(self) -> str:
        suffix = "_residual" if self.residual is not None else ""
        return self.name or f"{self.env_id.split('/')[-1]}_{self.algo}{suffix}"

    @property
    def history_spec(self) -> HistorySpec:
        return HistorySpec(self.history, self.history_changes)

    @property
    def residual_spec(self) -> ResidualSpec | None:
        """The law and bound of a residual policy (its correction bent by ``action_power``)."""
        if self.residual is None:
            return None
        return ResidualSpec(
            self.residual, self.residual_scale, self.action_power, self.residual_kind
        )

    def training_conditions(self) -> Conditions | None:
        """The conditions drawn per training episode (None: every episode has env_kwargs)."""
        if self.conditions is None:
            return None
        base = default_conditions(self.env_id, self.env_kwargs)
        try:
            return Conditions.from_meta({**base.to_meta(), **self.conditions})
        except TypeError as exc:
            raise ValueError(f"--conditions: {exc}") from None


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
    if cfg.algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {cfg.algo!r}; choose one of {ALGORITHMS}")
    # HER would relabel the goal the law's action (in a residual policy's input) aimed at
    if cfg.residual is not None and cfg.algo != "sac":
        raise ValueError(f"--residual trains SAC (its actor starts at the law), not {cfg.algo}")
    if cfg.her and cfg.residual is not None:
        raise ValueError("--residual trains without HER: the law's action aims at the real goal")
    default_her = goal_env and cfg.algo in HER_ALGORITHMS and cfg.residual is None
    her = cfg.her if cfg.her is not None else default_her
    if her and not goal_env:
        raise ValueError(f"HER needs a goal env (achieved/desired goal); {cfg.env_id} is not one")
    if her and cfg.algo not in HER_ALGORITHMS:
        raise ValueError(f"HER needs an off-policy algorithm ({HER_ALGORITHMS}), not {cfg.algo}")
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
    if cfg.algo in HER_ALGORITHMS:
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
    if cfg.algo not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {cfg.algo!r}; choose one of {ALGORITHMS}")
    if cfg.timesteps < 1 or cfg.n_envs < 1 or cfg.n_eval_episodes < 1:
        raise ValueError("--timesteps, --n-envs and --n-eval-episodes must be >= 1")
    if cfg.select_on not in SELECT_ON:
        raise ValueError(f"select_on={cfg.select_on!r}: choose one of {SELECT_ON}")
    if cfg.eval_freq < 0 or cfg.checkpoint_freq < 0:
        raise ValueError("--eval-freq and --checkpoint-freq must be >= 0")
    env = check_env(cfg.env_id, cfg.env_kwargs)
    if cfg.eval_env_kwargs is not None:
        check_env(cfg.env_id, cfg.eval_env_kwargs).close()
    if not isinstance(env.action_space, gym.spaces.Box):
        raise ValueError(f"{cfg.env_id} has a {env.action_space!r}; this script needs a Box")
    scaled_box(env.action_space, cfg.action_scale)  # ValueError outside (0, 1]
    check_power(cfg.action_power)
    conditions = cfg.training_conditions()  # ValueError for a bad range
    if conditions is not None:
        rng = np.random.default_rng(0)
        for _ in range(5):  # the drawn kwargs build (ValueError naming them otherwise)
            check_env(cfg.env_id, conditions.draw(rng)).close()
    cfg.history_spec  # noqa: B018 (ValueError for a bad history)
    make_env(
        cfg.env_id,
        cfg.env_kwargs,
        random_step=cfg.random_step,
        action_penalty=cfg.action_penalty,
        log_reward_px=cfg.log_reward_px,
        conditions=conditions,
        residual=cfg.residual_spec,  # ValueError for a bad law or bound
    ).close()  # ValueError for a step or penalty the env cannot take
    params = resolve_hyperparams(cfg, is_goal_env(env))
    if cfg.resume is not None:
        check_checkpoint(cfg, env)
    return params, env


def check_checkpoint(cfg: TrainConfig, env: gym.Env) -> None:
    """The checkpoint exists, is of ``cfg.algo`` and was trained on ``env``'s spaces."""
    assert cfg.resume is not None
    if not cfg.resume.is_file():
        raise FileNotFoundError(f"checkpoint {cfg.resume} does not exist")
    agent = load_agent(cfg.resume, env, algo=cfg.algo, vecnormalize=cfg.normalize)
    saved = agent.meta.get("algo")
    if saved is not None and saved != cfg.algo:
        raise ValueError(f"checkpoint {cfg.resume} is a {saved} model, not {cfg.algo}")


def config_from_checkpoint(path: Path, overrides: Mapping[str, Any]) -> TrainConfig:
    """A run's config from a checkpoint's metadata, updated by what the command line gave."""
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    meta = model_meta(path)
    if "config" not in meta:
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
