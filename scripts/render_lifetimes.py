"""Env lifetimes with rendering, one after another: a hunt for native crashes in the renderer.

Each lifetime builds a pixel-mode env (``features="pixels"``) of the next configuration (every
ID, and MicroPosition-v0 at 4X), resets it with one of three seeds, steps it ``--steps``
frames with seeded random actions (or an agent's, ``--agent``), with ``--views`` also draws
the scene view and the sensor's depth, and closes it: one GL context created and destroyed
per renderer used (one, or three with ``--views``). The last sensor image of each
(configuration, seed) must be the same every time (a renderer or heap gone wrong shows there
before it crashes). Runs until ``--minutes`` or ``--count`` lifetimes, prints progress every
``--every`` lifetimes and one summary line.

``--workers N`` runs the loop in N processes started by ``--start-method`` (the study's pool
uses forkserver); ``--preload AGENT`` first builds every configuration's env and that agent
in the parent (as the study's parent does to check its runs, loading torch for sb3), so a
forked worker inherits that state. ``--lp-threads N`` sets Mesa's rasteriser threads
(``LP_NUM_THREADS``; the study's workers use 1). Run it under faulthandler, niced:

    MUJOCO_GL=egl nice -n 10 python -X faulthandler scripts/render_lifetimes.py --minutes 40
    python scripts/render_lifetimes.py --count 300 --workers 2 --start-method fork \\
        --preload sb3 --agent sb3 --lp-threads 1
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first mujoco import

import argparse
import hashlib
import multiprocessing
import resource
import signal
import sys
import time
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

import agents
import uvs_gym
from agents.runner import run_episode

gym.register_envs(uvs_gym)

CONFIGS: tuple[tuple[str, dict[str, Any]], ...] = (
    *((env_id, {}) for env_id in uvs_gym.ENV_IDS),
    ("uvs_gym/MicroPosition-v0", {"zoom": 4.0}),  # the study's 4X rows
)
SEEDS = 3  # lifetime k resets with seed k // len(CONFIGS) % SEEDS


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def lifetime(k: int, steps: int, views: bool, agent_name: str | None) -> tuple[Any, str, int]:
    """Lifetime ``k``: build, reset, step, (view), close; its key, its last sensor image's hash
    and the frames it rendered."""
    env_id, kwargs = CONFIGS[k % len(CONFIGS)]
    seed = k // len(CONFIGS) % SEEDS
    mode = "depth_array" if views else None  # render() then draws the sensor's depth
    env = gym.make(env_id, features="pixels", render_mode=mode, **kwargs)
    try:
        base: Any = env.unwrapped
        if agent_name is not None:
            frames = 1 + run_episode(env, agents.make(agent_name, env), seed, max_steps=steps).steps
        else:
            env.reset(seed=seed)
            frames = 1
            rng = np.random.default_rng(seed)
            high = env.action_space.high
            for _ in range(steps):
                *_, terminated, truncated, _ = env.step(rng.uniform(-0.2, 0.2, high.shape) * high)
                frames += 1
                if views:
                    base.view("scene")
                    env.render()
                if terminated or truncated:
                    break
        digest = hashlib.sha1(base.camera_image().tobytes()).hexdigest()
    finally:
        env.close()
    return (env_id, tuple(sorted(kwargs.items())), seed), digest, frames


def loop(
    name: str,
    minutes: float,
    count: int | None,
    steps: int,
    views: bool,
    agent_name: str | None,
    every: int,
    done: Any = None,
) -> tuple[int, int]:
    """Lifetimes until the time or the count is up; (lifetimes, images that differed)."""
    deadline = time.monotonic() + 60.0 * minutes
    seen: dict[Any, str] = {}
    differed = k = frames = 0
    start = time.monotonic()
    while (count is None or k < count) and time.monotonic() < deadline:
        key, digest, n = lifetime(k, steps, views, agent_name)
        frames += n
        if seen.setdefault(key, digest) != digest:
            differed += 1
            print(f"{name}: lifetime {k} {key}: last image differs from before", flush=True)
        k += 1
        if done is not None:
            done.value = k
        if k % every == 0:
            print(
                f"{name}: {k} lifetimes, {frames} frames, {time.monotonic() - start:.0f} s, "
                f"rss {rss_mb():.0f} MB, images differed {differed}",
                flush=True,
            )
    return k, differed


def _worker(name: str, lp_threads: int | None, done: Any, differed: Any, args: Any) -> None:
    if lp_threads is not None:
        os.environ["LP_NUM_THREADS"] = str(lp_threads)  # read at the first GL context
    differed.value = loop(
        name, args.minutes, args.count, args.steps, args.views, args.agent, args.every, done
    )[1]


def _preload(agent_name: str) -> None:
    """What the study's parent did before its pool started: build every run's env and agent."""
    for env_id, kwargs in CONFIGS:
        env = gym.make(env_id, features="pixels", **kwargs)
        agents.make(agent_name, env)
        env.close()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--minutes", type=float, default=5.0, help="stop after this long")
    parser.add_argument("--count", type=int, default=None, help="stop after this many lifetimes")
    parser.add_argument("--steps", type=int, default=5, help="frames stepped per lifetime")
    parser.add_argument(
        "--views", action="store_true", help="also draw the scene view and the depth"
    )
    parser.add_argument("--agent", default=None, help=f"step with one of {agents.AGENT_NAMES}")
    parser.add_argument("--every", type=int, default=50, help="progress every n lifetimes")
    parser.add_argument("--workers", type=int, default=0, help="0: loop in this process")
    parser.add_argument(
        "--start-method", default="forkserver", choices=multiprocessing.get_all_start_methods()
    )
    parser.add_argument("--preload", default=None, help="agent built in the parent first")
    parser.add_argument("--lp-threads", type=int, default=None, help="LP_NUM_THREADS")
    args = parser.parse_args(argv)
    for name in ("count", "steps", "every"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name} must be at least 1, got {value}")
    if args.minutes <= 0 or args.workers < 0:
        parser.error("--minutes must be positive and --workers non-negative")
    for name in (args.agent, args.preload):
        if name is not None and name not in agents.AGENT_NAMES:
            parser.error(f"agent {name!r} is not one of {list(agents.AGENT_NAMES)}")
    setting = (
        f"steps {args.steps}, views {args.views}, agent {args.agent}, workers {args.workers} "
        f"({args.start_method}), preload {args.preload}, LP_NUM_THREADS {args.lp_threads}"
    )
    print(f"render_lifetimes: {setting}; mujoco {mujoco.__version__}", flush=True)
    t0 = time.monotonic()
    if args.workers == 0:
        if args.lp_threads is not None:
            os.environ["LP_NUM_THREADS"] = str(args.lp_threads)
        n, differed = loop(
            "main", args.minutes, args.count, args.steps, args.views, args.agent, args.every
        )
        print(
            f"render_lifetimes: {n} lifetimes in {time.monotonic() - t0:.0f} s, no crash, "
            f"{differed} images differed, rss {rss_mb():.0f} MB; {setting}",
            flush=True,
        )
        return int(differed > 0)
    if args.preload is not None:
        _preload(args.preload)
    context = multiprocessing.get_context(args.start_method)
    done = [context.Value("l", 0) for _ in range(args.workers)]
    differed = [context.Value("l", 0) for _ in range(args.workers)]
    procs = [
        context.Process(
            target=_worker, args=(f"worker {i}", args.lp_threads, done[i], differed[i], args)
        )
        for i in range(args.workers)
    ]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    deaths = [
        f"worker {i} died of {signal.Signals(-p.exitcode).name} after {done[i].value} lifetimes"
        for i, p in enumerate(procs)
        if p.exitcode is not None and p.exitcode < 0
    ]
    failed = [i for i, p in enumerate(procs) if p.exitcode and p.exitcode > 0]
    total, bad = sum(d.value for d in done), sum(d.value for d in differed)
    print(
        f"render_lifetimes: {total} lifetimes in {time.monotonic() - t0:.0f} s, "
        f"{'; '.join(deaths) or 'no crash'}, {len(failed)} workers exited with an error, "
        f"{bad} images differed; {setting}",
        flush=True,
    )
    return int(bool(deaths or failed or bad))


if __name__ == "__main__":
    sys.exit(main())
