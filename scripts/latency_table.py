"""The latency table of docs/tuning.md: an agent told the camera's latency, told one frame, or
told nothing, on envs of latency 0-4 (the probe measures it: agents.latency).

    python scripts/latency_table.py                    # rls-gauss-newton, seeds 300-309
    python scripts/latency_table.py --seeds 200 201 --latencies 0 3 --agent rls-optimal

Per task and latency: the lap accuracy (mean true tracking error over the lap, the study's
``episode_metrics``) on the circle of PA10Trajectory-v0 and MicroTrajectory-v0, and the
alignment success on PA10ShapeAlign-v0 (20 s), averaged over the seeds, each beside its ratio
to the agent told the truth; and the delay the probe measured, where it differs from the env's.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first mujoco import

import argparse
import warnings
from typing import Any

import gymnasium as gym
import numpy as np

import agents
import uvs_gym  # noqa: F401  (registers the ids)
from agents.latency import LatencyWarning
from agents.runner import run_episode
from agents.study.plan import Run
from agents.study.summary import episode_metrics

# name: (env id, env kwargs, study kind, max episode steps)
TASKS: dict[str, tuple[str, dict[str, Any], str, int | None]] = {
    "pa10-circle": ("uvs_gym/PA10Trajectory-v0", {"trajectory": "circle"}, "trajectory", None),
    "micro-circle": ("uvs_gym/MicroTrajectory-v0", {"trajectory": "circle"}, "trajectory", None),
    "shape-align": ("uvs_gym/PA10ShapeAlign-v0", {}, "align", 600),
}
# what the agent is told: nothing over the env's own profile, one frame (and the factory's
# settle for one), or nothing at all
TOLD: dict[str, dict[str, Any]] = {
    "truth": {},
    "1": {"feature_delay": 1, "settle_frames": 3},
    "nothing": {"feature_delay": None, "settle_frames": 3},
}


def episode(task: str, latency: int, told: str, seed: int, agent: str) -> dict[str, Any]:
    """One episode's metrics and the delay the agent ran on."""
    env_id, kwargs, kind, steps = TASKS[task]
    env = gym.make(env_id, latency_frames=latency, max_episode_steps=steps, **kwargs)
    made = agents.make(agent, env, **TOLD[told])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", LatencyWarning)
        ep = run_episode(env, made, seed)
    env.close()
    metrics = episode_metrics(Run(task, env_id, kwargs, agent, kind), ep)
    state = getattr(made, "_state", None)
    return {**metrics, "delay": getattr(state, "delay", None), "failed": ep.failed}


def row(task: str, latency: int, seeds: list[int], agent: str) -> list[str]:
    """The table's row: the metric told the truth, then told 1 and told nothing with ratios."""
    cells: list[str] = []
    base = None
    for told in TOLD:
        runs = [episode(task, latency, told, seed, agent) for seed in seeds]
        if TASKS[task][2] == "align":
            value = float(np.mean([r["success"] for r in runs]))
            text = f"{sum(r['success'] for r in runs)}/{len(runs)}"
        else:
            value = float(np.mean([r.get("accuracy_px", np.inf) for r in runs]))
            text = f"{value:.3f} px"
        wrong = [r["delay"] for r in runs if r["delay"] != latency]
        if wrong:
            text += f" (delay {sorted(set(wrong))} x{len(wrong)})"
        if base is None:
            base = value
        elif base > 0:
            text += f" ({value / base:.2f})"
        cells.append(text)
    return cells


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(300, 310)))
    parser.add_argument("--latencies", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--tasks", nargs="+", choices=list(TASKS), default=list(TASKS))
    parser.add_argument("--agent", default="rls-gauss-newton")
    args = parser.parse_args(argv)
    if any(latency < 0 for latency in args.latencies):
        parser.error(f"latencies must be >= 0, got {args.latencies}")
    print(f"{args.agent}, seeds {args.seeds[0]}-{args.seeds[-1]} ({len(args.seeds)})\n")
    print("| task | env latency | told the truth | told 1 (ratio) | told nothing (ratio) |")
    print("|---|---|---|---|---|")
    for task in args.tasks:
        for latency in args.latencies:
            cells = row(task, latency, args.seeds, args.agent)
            print(f"| {task} | {latency} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
