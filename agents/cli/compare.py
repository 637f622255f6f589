"""The main job: every agent on every task of thesis chapter 5, beside the thesis's numbers.

Writes ``summary.json`` (schema: agents/study/summary.schema.json), ``report.md`` with every
table and figure, and the PNG figures to ``--out`` (default ``results/``); prints the tables.
The exit code is 1 when an episode failed (the study goes on and reports it). The learned
baseline ``sb3`` runs in every row (one shipped model per env ID, agents/baselines), the
calibration-error rows aside: only IBVS reads the calibration.

    uvs-compare                    # the default study, 5 seeds
    uvs-compare --quick            # 1 seed, short episodes (tests)
    uvs-compare --tasks micro-position zoom-change --agents rls-optimal ibvs
    uvs-compare --tasks shape-align micro-position --agents sb3 ibvs
    uvs-compare --features pixels --seeds 0 1 2 --out results/pixels
    uvs-compare --ray              # each episode a task on a private local Ray instance
    uvs-compare --ray auto         # ... on the running Ray cluster
    uvs-compare --tasks pa10-trajectory --reference circle \
        "triangle=110,70;210,70;160,170;110,70"   # own references (px) on the trajectory tables
    uvs-compare --agents ibvs my_pkg.my_module:make_my_agent   # own agent
    uvs-compare --plan my_study.toml --quick   # own plan (docs/extending.md)
    uvs-compare --resume results   # a stopped study: only its missing episodes

``uvs-compare`` once the package is installed; in a clone, ``python scripts/compare_agents.py``
takes the same arguments.

Each finished episode is appended at once to ``OUT/episodes.jsonl`` (``OUT/study.json`` says
which study the folder holds), so a study that is stopped or killed loses at most the episodes
in flight: ``--resume OUT`` runs only the episodes missing there and writes the outputs an
uninterrupted study would. A pool worker that dies (a crash in native code) costs only its
episode, which runs once more in a fresh worker and is reported as failed if it dies again.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from importlib import metadata
from pathlib import Path

from tqdm import tqdm

import uvs_gym
from agents.distributed import add_ray_option, check_ray_option
from agents.factory import agent_names
from agents.jsonio import dumps
from agents.study.checkpoint import EPISODES, STUDY, EpisodeLog, StudyMismatch, recorded_arguments
from agents.study.checkpoint import check as check_folder
from agents.study.execute import MAX_EPISODES_PER_WORKER, cannot_run, run_all
from agents.study.figures import all_figures
from agents.study.plan import TASKS, Selection, expand, load_plan, parse_reference
from agents.study.report import markdown, tables
from agents.study.summary import summarize


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The checked arguments, with ``plan`` the loaded plan file, ``seeds`` filled in and
    ``runs`` the plan they give; exit 2 with a message, before any episode runs, for a bad
    plan file (naming its line), an unknown name, a negative or repeated seed, a task none of
    the agents runs, or a run whose env or agent cannot be built (an agent from outside the
    project must also take a first step of the action space's shape)."""
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--plan",
        type=Path,
        metavar="FILE.toml",
        help="the study plan (default: the shipped default study, agents/study/default_plan.toml)",
    )
    parser.add_argument("--quick", action="store_true", help="1 seed, short episodes")
    parser.add_argument("--seeds", type=int, nargs="+", help="seeds (default 0-4; quick: 0)")
    parser.add_argument(
        "--agents",
        nargs="+",
        metavar="NAME",
        help=f"agents, from {', '.join(agent_names())}, or module:callable (a factory "
        "factory(env, **params) -> Agent) (default: the plan's; the default study's are all "
        "but the -thesis variants, which run beside their law on the trajectory tables, and "
        "screw-gauss-newton, which runs on the 6-DOF alignment)",
    )
    parser.add_argument(
        "--tasks",
        nargs="+",
        metavar="TASK",
        help=f"tasks of the plan (default: all but those it marks optional, and those it runs in "
        f"pixel mode only unless --features pixels; the default study's: {', '.join(TASKS)})",
    )
    parser.add_argument(
        "--features",
        choices=("model", "pixels"),
        help="the envs' features (default: the plan's; the default study's: model)",
    )
    parser.add_argument(
        "--reference",
        nargs="+",
        metavar="REF",
        help="the trajectory tables' references instead of the plan's (square, circle, sine): "
        "a name, or NAME=x1,y1;x2,y2;... waypoints in px (quote it; closed when the first and "
        "last coincide), which must fit every trajectory task's image 25 px inside its border",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="local process pool size (default: up to 2)",
    )
    parser.add_argument(
        "--episodes-per-worker",
        type=int,
        default=MAX_EPISODES_PER_WORKER,
        metavar="N",
        help="replace a pool or Ray worker process after N episodes "
        f"(default {MAX_EPISODES_PER_WORKER})",
    )
    add_ray_option(parser, "each (task, agent, seed, condition) episode")
    parser.add_argument("--out", type=Path, help="the output folder (default: results)")
    parser.add_argument(
        "--resume",
        type=Path,
        metavar="OUT",
        help="continue the study in the output folder OUT: run only the episodes missing from "
        f"OUT/{EPISODES}, then write the outputs; with no study arguments it takes those "
        f"OUT/{STUDY} records, with some they must give the same study",
    )
    args = parser.parse_args(argv)
    if args.resume is not None:
        if args.out is not None and args.out != args.resume:
            parser.error(f"--out {args.out} and --resume {args.resume} name different folders")
        args.out = args.resume
        given = {name: getattr(args, name) for name in STUDY_ARGUMENTS}
        try:
            recorded = recorded_arguments(args.resume)
        except StudyMismatch as error:
            parser.error(str(error))
        if not any(v not in (None, False) for v in given.values()):
            for name in STUDY_ARGUMENTS:
                setattr(args, name, recorded.get(name, getattr(args, name)))
            if args.plan is not None:
                args.plan = Path(args.plan)
    args.out = args.out or Path("results")
    args.arguments = {  # as given: a plan's path as summary.json records it
        name: str(args.plan) if name == "plan" and args.plan else getattr(args, name)
        for name in STUDY_ARGUMENTS
    }
    try:
        args.plan = load_plan(args.plan)
        if args.workers < 1 or args.episodes_per_worker < 1:
            raise ValueError("--workers and --episodes-per-worker must be >= 1")
        references = args.reference and [parse_reference(spec) for spec in args.reference]
        selection = Selection(
            args.tasks, args.agents, args.features, args.quick, references, args.seeds
        )
        args.runs = expand(args.plan, selection)
    except ValueError as error:  # a PlanError too
        parser.error(str(error))
    check_ray_option(parser, args.ray)
    args.seeds = args.plan.seeds_for(selection)
    args.tasks = list(dict.fromkeys(r.task for r in args.runs))
    args.agents = list(args.agents or args.plan.agents)
    args.agents += [a for a in dict.fromkeys(r.agent for r in args.runs) if a not in args.agents]
    problems = cannot_run(args.runs)
    if problems:
        parser.error("these runs cannot start:\n  " + "\n  ".join(problems))
    kinds = {r.env_kwargs.get("features") for r in args.runs}
    args.features = kinds.pop() if len(kinds) == 1 else None
    try:
        check_folder(args.out, args.runs, args.seeds, args.arguments, args.resume is not None)
    except StudyMismatch as error:
        parser.error(str(error))
    return args


# the arguments that say which episodes a study runs (the others say where and how)
STUDY_ARGUMENTS = ("plan", "quick", "seeds", "agents", "tasks", "features", "reference")


ENV_DEFAULTS = uvs_gym.env_defaults(uvs_gym.ENV_IDS[0])  # the study's noise and latency


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for package in ("uvs_gym", "gymnasium", "mujoco", "numpy", "opencv-python-headless"):
        try:
            out[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            out[package] = "not installed"
    return out


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    seeds, runs = args.seeds, args.runs
    log = EpisodeLog.open(args.out, runs, seeds, args.arguments, args.resume is not None)
    start = time.perf_counter()
    if log.done:
        print(f"resuming: {len(log.done)} episodes read from {args.out / EPISODES}")
    try:
        with tqdm(
            total=len(runs) * len(seeds), initial=len(log.done), desc="episodes", unit="ep"
        ) as bar:
            results = run_all(
                runs,
                seeds,
                args.workers,
                bar.update,
                ray_address=args.ray,
                done=log.done,
                record=log.append,
                per_worker=args.episodes_per_worker,
            )
    finally:
        log.close()
    rows = [summarize(run, episodes) for run, episodes in zip(runs, results, strict=True)]
    failed = sum(bool(ep.failed) for episodes in results for ep in episodes)
    meta = {
        "plan": args.plan.meta(),
        "tasks": args.tasks,
        "agents": args.agents,
        "versions": versions(),
        "seeds": seeds,
        "features": args.features,
        "noise_px": ENV_DEFAULTS["noise_px"] if args.features == "model" else None,
        "latency_frames": ENV_DEFAULTS["latency_frames"],
        "quick": args.quick,
        "workers": args.workers,
        "backend": "process pool"
        if args.ray is False
        else f"ray ({'local' if args.ray is True else args.ray})",
        "wall_time_s": time.perf_counter() - start,
        "failed_episodes": failed,
    }
    args.out.mkdir(parents=True, exist_ok=True)
    figures = all_figures(list(zip(runs, results, strict=True)), args.out)
    (args.out / "summary.json").write_text(dumps({"meta": meta, "rows": rows}, indent=1))
    (args.out / "report.md").write_text(markdown(rows, meta, figures))
    log.finish()
    for title, table in tables(rows):
        print(f"\n{title}\n{table}")
    ran = len(runs) * len(seeds) - len(log.done)
    print(
        f"\n{len(runs) * len(seeds)} episodes ({ran} run now) in {meta['wall_time_s']:.0f} s "
        f"({failed} failed); wrote {args.out / 'report.md'} and {args.out / 'summary.json'}"
    )
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
