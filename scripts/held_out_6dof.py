"""The 6-DOF alignment on seeds set aside from tuning, and the law's ceiling (not a test).

The default seeds, 200-219, took part in one choice (an earlier trigger of the tilt sweep,
measured on them and not kept: docs/tuning.md#tilt-sweep); no setting was tuned on them otherwise.

For each agent and feature mode, over ``--seeds`` of ``uvs_gym/PA10ShapeAlign6D-v0`` run for
the study's 20 s (``terminate_on_success=False``), it counts the episodes that reached below
1 px at some frame (where the env's default ``terminate_on_success`` would end them) and those
still below 1 px at the end (the study's criterion).

``--reference`` adds a row that is not an agent: rls-gauss-newton's law, probe and thresholds
fed the env's true Jacobian (``env.unwrapped.true_jacobian()``) in place of its estimate at
every frame. It is what the Gauss-Newton law (eq. 3.39, with the turn-limited sub-goal and the
tilt sweep) can do with a perfect Jacobian, so it separates the estimate's share of the
failures from the law's.

    python scripts/held_out_6dof.py [--seeds 200 220] [--features model pixels] [--reference]
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first mujoco import

import argparse
from typing import Any

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import agents
import uvs_gym
from agents.estimators import JacobianEstimator
from agents.runner import run_episode

gym.register_envs(uvs_gym)

ENV_ID = "uvs_gym/PA10ShapeAlign6D-v0"
SUCCESS_PX = 1.0
STEPS = 600  # 20 s at 30 Hz, the study's alignment episodes
REFERENCE = "true-jacobian reference"


class TrueJacobian(JacobianEstimator):
    """An "estimator" that reads the env's true Jacobian at every frame (evaluation only: an
    agent may never see it). Whatever the updates do, ``J`` is the truth; it is one object for
    every episode (a deep copy returns it), so it always reads the env it was made for."""

    def __init__(self, env: gym.Env[Any, Any]) -> None:
        super().__init__()
        self._env = env.unwrapped

    def __deepcopy__(self, memo: dict[int, Any]) -> TrueJacobian:
        return self

    @property
    def J(self) -> np.ndarray:
        return np.asarray(self._env.true_jacobian(), dtype=np.float64)  # type: ignore[attr-defined]

    def _step(self, J: Any, P: Any, h: Any, y: Any) -> tuple[np.ndarray, None]:
        return self.J, None  # the base's update keeps its guards; the truth passes them


def make_agent(name: str, env: gym.Env[Any, Any]) -> agents.Agent:
    """``agents.make(name, env)``, or for :data:`REFERENCE` rls-gauss-newton on the truth."""
    if name != REFERENCE:
        return agents.make(name, env)
    agent = agents.make("rls-gauss-newton", env)
    agent.estimator_template = TrueJacobian(env)  # type: ignore[attr-defined]
    return agent


def count(name: str, features: str, seeds: range, bar: tqdm) -> tuple[int, int, list[int]]:
    """(reached, final, seeds failing at the end) for one agent and feature mode."""
    env = gym.make(ENV_ID, features=features, terminate_on_success=False, max_episode_steps=STEPS)
    reached = final = 0
    failing = []
    try:
        for seed in seeds:
            episode = run_episode(env, make_agent(name, env), seed)
            error = episode.true_error_px if episode.failed is None else np.array([np.inf])
            reached += bool(np.any(error < SUCCESS_PX))
            ok = bool(error[-1] < SUCCESS_PX)
            final += ok
            if not ok:
                failing.append(seed)
            bar.update()
    finally:
        env.close()
    return reached, final, failing


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", nargs=2, type=int, default=(200, 220), metavar=("FROM", "TO"))
    parser.add_argument("--features", nargs="+", choices=("model", "pixels"))
    parser.add_argument(
        "--agents", nargs="*", default=["ibvs", "rls-gauss-newton", "broyden-gauss-newton"]
    )
    parser.add_argument("--reference", action="store_true", help=f"add the {REFERENCE} row")
    args = parser.parse_args(argv)
    seeds = range(*args.seeds)
    if not seeds:
        parser.error(f"--seeds {args.seeds[0]} {args.seeds[1]} is empty")
    features = args.features or ["model", "pixels"]
    names = [*args.agents, *([REFERENCE] if args.reference else [])]
    if not names:
        parser.error("no agents: name some with --agents or ask for --reference")
    for name in args.agents:
        if name not in agents.AGENT_NAMES:
            parser.error(f"unknown agent {name!r}; choose from {', '.join(agents.AGENT_NAMES)}")
    rows = []
    with tqdm(total=len(names) * len(features) * len(seeds), unit="ep") as bar:
        for name in names:
            for mode in features:
                rows.append((name, mode, *count(name, mode, seeds, bar)))
    n = len(seeds)
    print(f"\n{ENV_ID}, seeds {seeds.start}-{seeds.stop - 1}, below {SUCCESS_PX:g} px")
    print("| agent | features | reached | at 20 s | failing at 20 s |")
    print("|---|---|---|---|---|")
    for name, mode, reached, final, failing in rows:
        print(f"| {name} | {mode} | {reached}/{n} | {final}/{n} | {failing} |")


if __name__ == "__main__":
    main()
