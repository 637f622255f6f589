"""Training a learned baseline, after rl-baselines3-zoo's experiment manager (imports SB3).

:class:`agents.sb3.config.TrainConfig` is one run (what ``scripts/train_baseline.py``
parses). A :class:`Trainer` checks it before anything trains, then sets up (envs,
``VecNormalize``, the model or a checkpoint), learns (checkpoints and evaluations; Ctrl-C or
SIGTERM saves a checkpoint), saves (the model, its statistics, the best evaluated model, the
strict-JSON hyperparameters and metadata, the evaluation log and the learning curve) and
evaluates (the final and best models through :func:`agents.runner.run_episode`).
:func:`train_seeds` runs one config per seed, in this process or as Ray tasks.

Goal envs get SAC or TD3 with hindsight experience replay (``HerReplayBuffer``, "future"
goals) by default, with the FetchReach settings of rl-baselines3-zoo; PPO runs without HER.
``conditions`` trains over per-episode env arguments (:mod:`agents.sb3.conditions`), and
``history`` gives the policy its recent actions and their effect (:mod:`agents.sb3.history`).
"""

from __future__ import annotations

import copy
import os
import platform
import signal
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, replace
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from agents.distributed import ray_map
from agents.jsonio import strict, write_json
from agents.runner import Episode, run_episode
from agents.sb3.callbacks import (
    Clock,
    ContinuedEval,
    EvalLog,
    LogEval,
    ProgressLog,
    TimedCheckpoint,
    plot_learning_curve,
)
from agents.sb3.config import (
    EVAL_SEEDS,
    TrainConfig,
    TrainResult,
    check_config,
    check_env,
    learning_rate,
)
from agents.sb3.files import (
    META_ATTR,
    algo_class,
    hyperparams_path_for,
    model_meta,
    replay_buffer_path_for,
    resolve_class,
    space_to_dict,
    vecnormalize_path_for,
)
from agents.sb3.residual import load_agent, start_at_the_law
from agents.sb3.wrappers import make_env
from uvs_gym.metrics import tracking_success
from uvs_gym.profile import servoing_profile


# -- building ---------------------------------------------------------------------------------
def make_vec(
    cfg: TrainConfig, env_kwargs: Mapping[str, Any], n_envs: int, seed: int, training: bool
) -> Any:
    """``make_vec_env`` of the rescaled env (``SubprocVecEnv`` when ``n_envs`` > 1); training
    envs report a loss of the features as a time-out (``cfg.lost_as_timeout``) and draw
    their conditions per episode (``cfg.conditions``)."""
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
            "log_reward_px": cfg.log_reward_px if training else 0.0,
            "history": cfg.history_spec,
            "conditions": cfg.training_conditions() if training else None,
            "residual": cfg.residual_spec,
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
    model = algo_class(cfg.algo)(
        env=venv,
        seed=cfg.seed,
        device="cpu",
        verbose=cfg.verbose,
        tensorboard_log=str(cfg.out / "tb"),
        **kwargs,
    )
    if cfg.residual is not None:
        start_at_the_law(model)
    return model


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("uvs_gym", "stable_baselines3", "torch", "gymnasium", "mujoco", "numpy"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


# -- evaluation ---------------------------------------------------------------------------------
def evaluate(
    model_path: str | Path,
    env_id: str | None = None,
    env_kwargs: Mapping[str, Any] | None = None,
    seeds: Sequence[int] = EVAL_SEEDS,
) -> dict[str, Any]:
    """The model as an SB3Agent through ``agents.runner.run_episode`` on ``seeds``: success
    rate, final true error (px) and episode length. Env and kwargs default to the model's."""
    config = model_meta(model_path).get("config", {})
    env_id = env_id or config.get("env_id")
    if env_id is None:
        raise ValueError(f"{model_path}: pass the env id to evaluate it on")
    if env_kwargs is None:
        env_kwargs = config.get("eval_env_kwargs")
        env_kwargs = config.get("env_kwargs", {}) if env_kwargs is None else env_kwargs
    trained_id = config.get("env_id")
    if trained_id and env_id != trained_id:
        raise ValueError(f"{model_path} was trained on {trained_id}, not {env_id}")
    env = check_env(env_id, env_kwargs or {})
    agent = load_agent(model_path, env)
    episodes = [run_episode(env, agent, seed) for seed in seeds]
    tracking = servoing_profile(env).task == "trajectory"
    env.close()
    failed = [e.failed for e in episodes if e.failed]
    if failed:
        raise RuntimeError(f"evaluation episodes failed: {failed[:3]}")
    final = np.array([e.final_true_error_px for e in episodes])
    return {
        "env_id": env_id,
        "env_kwargs": dict(env_kwargs or {}),
        "seeds": list(seeds),
        "success_rate": float(np.mean([_success(e, tracking) for e in episodes])),
        "final_true_error_px": final.tolist(),
        "final_true_error_px_median": float(np.median(final)),
        "final_true_error_px_mean": float(np.mean(final)),
        "final_true_error_px_max": float(np.max(final)),
        "mean_steps": float(np.mean([e.steps for e in episodes])),
        "features_lost": int(sum(e.features_lost for e in episodes)),
    }


def _success(episode: Episode, tracking: bool) -> bool:
    """An episode's success: on a trajectory ``uvs_gym.metrics.tracking_success`` (the lap
    completed and tracked), else the env's (the final true error below ``success_px``)."""
    if not tracking:
        return episode.success
    completed = episode.truncated and not episode.features_lost
    return tracking_success(episode.true_error_px, episode.on_trajectory, completed)


# -- training -----------------------------------------------------------------------------------
def best_path(cfg: TrainConfig) -> Path:
    """Where the best evaluated model of a run is saved."""
    return cfg.out / "best" / f"{cfg.run_name}.zip"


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
        model.save_replay_buffer(replay_buffer_path_for(path))
    return path


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


class Trainer:
    """One run of ``cfg``: :meth:`setup`, :meth:`learn`, :meth:`save`, :meth:`evaluate`
    (:meth:`run` does all four). Every input is checked when the trainer is made."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg
        self.params, probe = check_config(cfg)
        self.spaces = (space_to_dict(probe.observation_space), space_to_dict(probe.action_space))
        probe.close()
        self.name = cfg.run_name
        self.model_path = cfg.out / f"{self.name}.zip"
        self.eval_kwargs = cfg.env_kwargs if cfg.eval_env_kwargs is None else cfg.eval_env_kwargs
        self.model: Any = None
        self.interrupted = False
        self._best: tuple[float, float] = (-np.inf, -np.inf)

    # -- set-up --------------------------------------------------------------------------------
    def setup(self) -> None:
        """The training and evaluation envs (normalised), the model (new or resumed), the
        metadata, the clock and the evaluation log."""
        import torch
        from stable_baselines3.common.vec_env import VecNormalize

        cfg = self.cfg
        # one thread by default: torch's thread per core trained SAC 5-37x slower (docs/training.md)
        torch.set_num_threads(max(cfg.torch_threads, 1))
        cfg.out.mkdir(parents=True, exist_ok=True)
        venv = make_vec(cfg, cfg.env_kwargs, cfg.n_envs, cfg.seed, training=True)
        eval_venv = make_vec(cfg, self.eval_kwargs, 1, cfg.seed + 1000, training=False)
        if cfg.normalize:
            if cfg.resume is not None:
                stats = str(vecnormalize_path_for(cfg.resume))
                venv = VecNormalize.load(stats, venv)
                venv.training = True
                eval_venv = VecNormalize.load(stats, eval_venv)
            else:
                keys = cfg.norm_obs_keys
                gamma = self.params["gamma"]
                venv = VecNormalize(
                    venv, norm_obs=True, norm_reward=False, gamma=gamma, norm_obs_keys=keys
                )
                eval_venv = VecNormalize(
                    eval_venv, norm_obs=True, norm_reward=False, norm_obs_keys=keys
                )
            eval_venv.training = False
            eval_venv.norm_reward = False
        self.venv, self.eval_venv = venv, eval_venv
        conditions = cfg.training_conditions()
        self.meta: dict[str, Any] = strict(
            {
                "algo": cfg.algo,
                "library": algo_class(cfg.algo).__module__.split(".")[0],
                "config": {
                    **{k: v for k, v in asdict(cfg).items() if k not in ("out", "resume")},
                    "out": str(cfg.out),
                },
                "hyperparams": self.params,
                "rescale_action": True,
                "action_scale": cfg.action_scale,
                "action_power": cfg.action_power,
                "history": cfg.history_spec.to_meta(),
                "residual": None if cfg.residual_spec is None else cfg.residual_spec.to_meta(),
                "conditions": None if conditions is None else conditions.to_meta(),
                "normalize_obs": cfg.normalize,
                "env_observation_space": self.spaces[0],
                "env_action_space": self.spaces[1],
                "versions": versions(),
                "command": " ".join(sys.argv)
                if Path(sys.argv[0]).name == "train_baseline.py"
                else None,
                "resumed_from": [],
            }
        )
        if cfg.resume is not None:
            self.model = self._resume(venv)
        else:
            self.model = build_model(cfg, self.params, venv)
        setattr(self.model, META_ATTR, self.meta)
        self.clock = Clock(float(self.meta.get("wall_time_s", 0.0)))
        resumed = cfg.resume is not None
        self.log = EvalLog(
            cfg.out / f"{self.name}_eval_log.csv",
            keep_until=self.model.num_timesteps if resumed else None,
        )
        if resumed and self.meta.get("best"):
            best = self.meta["best"]
            self._best = (float(best["success_rate"]), float(best["reward"]))
        write_json(hyperparams_path_for(self.model_path), self.meta)

    def _resume(self, venv: Any) -> Any:
        cfg = self.cfg
        assert cfg.resume is not None
        model: Any = algo_class(cfg.algo).load(
            cfg.resume, env=venv, device="cpu", tensorboard_log=str(cfg.out / "tb")
        )
        old = dict(getattr(model, META_ATTR, {}))
        self.meta["resumed_from"] = [*old.get("resumed_from", []), str(cfg.resume)]
        self.meta["wall_time_s"] = float(old.get("wall_time_s", 0.0))
        self.meta["best"] = old.get("best")
        buffer = replay_buffer_path_for(cfg.resume)
        if hasattr(model, "load_replay_buffer"):
            if buffer.is_file():
                with warnings.catch_warnings():  # a new episode starts: truncating is right
                    warnings.filterwarnings("ignore", "The last trajectory", UserWarning)
                    model.load_replay_buffer(buffer, truncate_last_traj=True)
            else:  # refill the buffer before the updates go on
                print(f"no replay buffer {buffer}: collecting {model.learning_starts} steps first")
                model.learning_starts += model.num_timesteps
        return model

    # -- learning ------------------------------------------------------------------------------
    def callbacks(self) -> list[Any]:
        cfg = self.cfg
        out: list[Any] = []
        if cfg.checkpoint_freq:
            out.append(
                TimedCheckpoint(
                    self.clock,
                    cfg.n_envs,
                    max(cfg.checkpoint_freq // cfg.n_envs, 1),
                    str(cfg.out / "checkpoints"),
                    name_prefix=self.name,
                    save_replay_buffer=True,
                    save_vecnormalize=True,
                )
            )
        if cfg.eval_freq:
            out.append(
                ContinuedEval(
                    cfg.n_envs,
                    self.eval_venv,
                    n_eval_episodes=cfg.n_eval_episodes,
                    eval_freq=max(cfg.eval_freq // cfg.n_envs, 1),
                    log_path=str(cfg.out / "eval"),
                    deterministic=True,
                    callback_after_eval=LogEval(self.log, self.clock, self._evaluated),
                    verbose=cfg.verbose,
                )
            )
        if cfg.progress_bar and not sys.stdout.isatty():  # a log file: lines, not a bar
            out.append(ProgressLog(cfg.timesteps, self.log))
        return out

    def _evaluated(self, model: Any, rate: float, reward: float) -> None:
        """Keep the best model so far in ``best/``: by success rate, then mean reward, or
        (``select_on="reward"``, for tracking, where success at the lap's end says little)
        by mean reward alone."""
        score = (rate, reward) if self.cfg.select_on == "success" else (0.0, reward)
        if not self.cfg.keep_best or score <= self._best:
            return
        self._best = score
        steps = int(model.num_timesteps)
        self.meta.update(
            best={"timesteps": steps, "success_rate": rate, "reward": reward},
            wall_time_s=self.clock.elapsed(),
            num_timesteps=steps,
        )
        path = best_path(self.cfg)
        path.parent.mkdir(parents=True, exist_ok=True)
        model.save(path)
        stats = model.get_vec_normalize_env()
        if stats is not None:
            stats.save(str(vecnormalize_path_for(path)))

    def learn(self) -> None:
        """Train up to ``cfg.timesteps`` env steps (Ctrl-C or SIGTERM: stop, and :meth:`save`
        writes a checkpoint); then, if the last evaluation is older than the last step, one
        more evaluation, so every run ends with a row in the log and a point on the curve."""
        cfg = self.cfg
        remaining = max(cfg.timesteps - self.model.num_timesteps, 0)
        previous = signal.getsignal(signal.SIGTERM)
        signal.signal(signal.SIGTERM, _interrupt)  # `kill` saves a checkpoint as Ctrl-C does
        try:
            if remaining:
                self.model.learn(
                    total_timesteps=remaining,
                    callback=self.callbacks(),
                    reset_num_timesteps=cfg.resume is None,
                    tb_log_name=self.name,
                    progress_bar=cfg.progress_bar and sys.stdout.isatty(),
                )
        except KeyboardInterrupt:
            self.interrupted = True
        finally:
            signal.signal(signal.SIGTERM, previous)
        if cfg.eval_freq and not self.interrupted:
            if self.log.last_timesteps != int(self.model.num_timesteps):
                self.evaluate_now()

    def evaluate_now(self) -> None:
        """One evaluation of the current model (as the ``EvalCallback`` does) logged now."""
        from stable_baselines3.common.evaluation import evaluate_policy
        from stable_baselines3.common.vec_env import sync_envs_normalization

        successes: list[bool] = []

        def record(local: dict[str, Any], _: dict[str, Any]) -> None:
            if local["done"]:
                successes.append(bool(local["info"].get("is_success", False)))

        sync_envs_normalization(self.venv, self.eval_venv)
        rewards, lengths = evaluate_policy(
            self.model,
            self.eval_venv,
            n_eval_episodes=self.cfg.n_eval_episodes,
            deterministic=True,
            return_episode_rewards=True,
            callback=record,
        )
        rate = float(np.mean(successes)) if successes else 0.0
        reward = float(np.mean(rewards))
        steps = int(self.model.num_timesteps)
        self.log.add(steps, self.clock.elapsed(), rate, reward, float(np.mean(lengths)))
        self._evaluated(self.model, rate, reward)

    # -- saving and evaluating -----------------------------------------------------------------
    def save(self) -> tuple[Path, Path | None, Path | None]:
        """(model or checkpoint, its statistics, the learning curve)."""
        cfg, model = self.cfg, self.model
        self.meta.update(wall_time_s=self.clock.elapsed(), num_timesteps=int(model.num_timesteps))
        if self.interrupted:
            path = save_checkpoint(model, cfg.out / "checkpoints", self.name)
            print(f"\ninterrupted at {model.num_timesteps} steps; checkpoint: {path}")
            print(f"resume with: uvs-train --resume {path}  (or python scripts/train_baseline.py)")
        else:
            path = self.model_path
            model.save(path)
            if cfg.normalize:
                model.get_vec_normalize_env().save(str(vecnormalize_path_for(path)))
        curve = None
        if self.log.rows:
            curve = plot_learning_curve(
                self.log.rows,
                cfg.out / f"{self.name}_learning_curve.png",
                f"{cfg.algo.upper()} on {cfg.env_id}, training kwargs {cfg.env_kwargs}"
                f"{', random conditions' if cfg.conditions is not None else ''}, evaluated "
                f"with {self.eval_kwargs or 'the defaults'}",
            )
        return path, vecnormalize_path_for(path) if cfg.normalize else None, curve

    def evaluate(self) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
        """The final and the best model through ``run_episode`` on :data:`EVAL_SEEDS`."""
        if not self.cfg.final_eval or self.interrupted:
            return None, None
        final = evaluate(self.model_path, self.cfg.env_id, self.eval_kwargs)
        best = best_path(self.cfg)
        return final, evaluate(best, self.cfg.env_id, self.eval_kwargs) if best.is_file() else None

    def close(self) -> None:
        for vec in (self.venv, self.eval_venv):
            try:
                vec.close()
            except (OSError, EOFError):  # SubprocVecEnv workers already ended by Ctrl-C
                pass

    def run(self) -> TrainResult:
        self.setup()
        self.learn()
        path, stats, curve = self.save()
        evaluation, best_evaluation = self.evaluate()
        self.meta["training_budget"] = {
            "env_steps": int(self.model.num_timesteps),
            "wall_time_s": round(self.clock.elapsed(), 1),
            "n_envs": self.cfg.n_envs,
            "machine": f"{os.cpu_count()} cores, torch threads {self.cfg.torch_threads}",
        }
        self.meta["final_evaluation"] = evaluation
        self.meta["best_model_evaluation"] = best_evaluation
        self.meta["eval_log"] = self.log.rows
        self.meta["interrupted_checkpoint"] = str(path) if self.interrupted else None
        hp_path = hyperparams_path_for(self.model_path)
        write_json(hp_path, self.meta)
        self.close()
        return TrainResult(
            model_path=path,
            vecnormalize_path=stats,
            hyperparams_path=hp_path,
            curve_path=curve,
            num_timesteps=int(self.model.num_timesteps),
            wall_time_s=self.clock.elapsed(),
            interrupted=self.interrupted,
            evaluation=evaluation,
            model=self.model,
            vecnormalize=self.model.get_vec_normalize_env(),
        )


def train(cfg: TrainConfig) -> TrainResult:
    """Train (or resume) one run: ``Trainer(cfg).run()``."""
    return Trainer(cfg).run()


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
    write_json(cfg.out / "seeds_summary.json", summary)
    return rows
