"""Train the learned baseline: a Stable-Baselines3 policy on a registered env (a thin CLI of
``agents.sb3.trainer``).

SAC with hindsight experience replay on the goal ``Dict`` by default (the FetchReach settings of
rl-baselines3-zoo), TD3 or PPO with ``--algo``; actions rescaled to [-1, 1] and observations
normalised, both undone by ``agents.SB3Agent``. ``--conditions`` draws the env's arguments per
episode (noise, latency, dropouts, zoom and zoom changes, reference and speed: the study's
conditions; ``--conditions noise_px=[0,1]`` overrides a range); ``--history K`` shows the policy
its last K actions and, with ``--history-changes``, the feature and goal changes that followed
them (``--previous-action`` is ``--history 1``).

Writes to ``--out``: ``NAME.zip`` (the model), ``NAME_vecnormalize.pkl``,
``NAME_hyperparams.json`` (strict JSON: the exact settings, the conditions, the budget and the
final evaluation), ``NAME_eval_log.csv`` and ``NAME_learning_curve.png`` (a run shorter than
``--eval-freq`` is evaluated once at its end), ``best/`` (the best evaluated model),
``checkpoints/``, ``eval/evaluations.npz`` and TensorBoard logs in ``tb/``. Ctrl-C (or SIGTERM)
saves a checkpoint; ``--resume CHECKPOINT`` continues it (steps, evaluation log and curve go
on). ``--seeds S ...`` trains one run per seed in ``out/seed_<S>``, each a Ray task with
``--ray [ADDRESS]``. The shipped baselines and why each setting was chosen:
``agents/baselines/README.md``.

    uvs-train --env uvs_gym/MicroPosition-v0 --timesteps 100000
    uvs-train --env uvs_gym/MicroPosition-v0 --goal-error-features \\
        --conditions --history 4 --history-changes --action-power 3 --action-scale 0.3
    uvs-train --env uvs_gym/PA10ShapeAlign-v0 --algo td3 \\
        --env-kwargs reward_type=sparse --hyperparams "policy_kwargs={'net_arch': [256, 256]}"
    uvs-train --env uvs_gym/MicroPosition-v0 --seeds 0 1 2 --ray
    uvs-train --resume runs/m/checkpoints/m_50000_steps.zip
    uvs-train --evaluate agents/baselines/MicroPosition-v0_sac.zip   # a clone's path

(``uvs-train`` once the package is installed with the ``rl`` extra; ``python
scripts/train_baseline.py`` in a clone.)
"""

from __future__ import annotations

import argparse
import ast
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import uvs_gym  # noqa: F401  (registers the ids)
from agents.distributed import add_ray_option, check_ray_option
from agents.jsonio import dumps
from agents.sb3 import GOAL_ERROR_EXTRACTOR
from agents.sb3.config import DEFAULTS, TrainConfig, config_from_checkpoint
from agents.sb3.files import ALGORITHMS
from agents.sb3.trainer import evaluate, train, train_seeds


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
    parser.add_argument("--algo", help=f"one of {', '.join(ALGORITHMS)} (default sac)")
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
        help="the policy also sees its previous action (the same as --history 1)",
    )
    parser.add_argument(
        "--history",
        type=int,
        metavar="K",
        help="the policy also sees its last K actions (agents.sb3.History; default 0)",
    )
    parser.add_argument(
        "--history-changes",
        action="store_true",
        default=None,
        help="with --history: also the last K feature and goal changes (px per frame)",
    )
    parser.add_argument(
        "--conditions",
        nargs="*",
        metavar="KEY=VALUE",
        help="draw the env's arguments per training episode over the study's conditions "
        "(agents.sb3.conditions); KEY=VALUE overrides a field, e.g. noise_px=[0,1]",
    )
    parser.add_argument(
        "--residual",
        nargs="?",
        const="rls-gauss-newton",
        metavar="LAW",
        help="train a residual policy (sb3-residual): LAW's action (default rls-gauss-newton) "
        "plus the policy's correction, without HER",
    )
    parser.add_argument(
        "--residual-scale",
        type=float,
        metavar="F",
        help="with --residual: the correction's bound: a gain in [e^-F, e^F] (default 0.7), or "
        "with --residual-kind add F of the action half-range",
    )
    parser.add_argument(
        "--residual-kind",
        choices=("gain", "add"),
        help="with --residual: the law's action times a learned gain (default) or plus a term",
    )
    parser.add_argument(
        "--log-reward",
        type=float,
        metavar="PX",
        help="training reward -log(1 + px / PX) instead of -px (sub-pixel errors weigh more)",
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
    parser.add_argument(
        "--select-on",
        choices=("success", "reward"),
        help="the best model: by success rate, then reward (default), or by reward (tracking)",
    )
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
        conditions = (
            None if args.conditions is None else parse_kwargs(args.conditions, "--conditions")
        )
    except ValueError as exc:
        parser.error(str(exc))
    if args.residual is None and (args.residual_scale, args.residual_kind) != (None, None):
        parser.error(
            "--residual-scale and --residual-kind shape a residual policy: give --residual"
        )
    if args.previous_action and args.history not in (None, 1):
        parser.error(f"--previous-action is --history 1: not with --history {args.history}")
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
        "log_reward_px": args.log_reward,
        "residual": args.residual,
        "residual_scale": args.residual_scale,
        "residual_kind": args.residual_kind,
        "history": 1 if args.previous_action and args.history is None else args.history,
        "history_changes": args.history_changes,
        "conditions": conditions,
        "eval_freq": args.eval_freq,
        "select_on": args.select_on,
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
            scores = evaluate(path, env_id, env_kwargs)
            print(dumps({k: v for k, v in scores.items() if k != "final_true_error_px"}, None))
            return 0
        if mode == "seeds":
            return _report_seeds(train_seeds(*payload))
        if mode == "resume":
            payload = config_from_checkpoint(*payload)
        result = train(payload)
    except (ValueError, FileNotFoundError, RuntimeError) as exc:
        print(f"{Path(sys.argv[0]).name}: error: {exc}", file=sys.stderr)  # as argparse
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
