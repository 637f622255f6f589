"""Soak: long runs with resets, and many envs created and closed, watching for leaks.

Per env id: ``--model-steps`` steps in model mode and ``--pixel-steps`` in pixel mode, with a
reset every episode; then ``--envs`` envs with rendering created, rendered and closed. Prints
resident memory (RSS, after glibc's ``malloc_trim`` so that freed-but-kept heap pages do not
count; the untrimmed figure is reported too), Python heap (tracemalloc) and open file
descriptors at the start and the end, and after each phase, and writes ``results/soak.json``.
Targets: < 10 MB growth, no descriptor growth.

    python scripts/soak.py                      # 100k model + 20k pixel steps per env, 200 envs
    python scripts/soak.py --model-steps 1000 --pixel-steps 0 --envs 20   # the test's form
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first mujoco import

import argparse
import ctypes
import gc
import resource
import time
import tracemalloc
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import uvs_gym
from agents.jsonio import dumps

gym.register_envs(uvs_gym)


def rss_mb() -> float:
    """Current resident set size in MB (from /proc, Linux)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * resource.getpagesize() / 2**20


def open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


def _malloc_trim() -> None:
    """Ask glibc to hand freed heap pages back to the OS (it keeps them otherwise: RSS then
    measures fragmentation, not leaks)."""
    try:
        ctypes.CDLL("libc.so.6").malloc_trim(0)
    except OSError:  # not glibc
        pass


def snapshot() -> dict[str, float]:
    gc.collect()
    untrimmed = rss_mb()
    _malloc_trim()
    return {
        "rss_mb": rss_mb(),
        "rss_untrimmed_mb": untrimmed,
        "heap_mb": tracemalloc.get_traced_memory()[0] / 2**20,
        "fds": open_fds(),
    }


def drive(env_id: str, steps: int, features: str, seed: int) -> None:
    env = gym.make(env_id, features=features)
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    high = env.action_space.high
    for _ in range(steps):
        *_, terminated, truncated, _ = env.step(rng.uniform(-0.1, 0.1, high.shape) * high)
        if terminated or truncated:
            env.reset()
    env.close()


def create_and_close(count: int) -> None:
    """Create, render and close ``count`` envs (cycling through the ids)."""
    for k in range(count):
        env = gym.make(uvs_gym.ENV_IDS[k % len(uvs_gym.ENV_IDS)], render_mode="rgb_array")
        env.reset(seed=k)
        env.render()
        env.close()


def soak(model_steps: int, pixel_steps: int, envs: int, out: Path) -> dict[str, Any]:
    tracemalloc.start()
    for env_id in uvs_gym.ENV_IDS:  # warm-up: imports, caches, and the first renderers'
        drive(env_id, 50, "model", 0)  # one-time costs (Mesa's JIT and arenas: ~200 MB)
        drive(env_id, 5, "pixels", 0)
    create_and_close(len(uvs_gym.ENV_IDS))
    start, t0 = snapshot(), time.perf_counter()
    phases = {}
    for k, env_id in enumerate(uvs_gym.ENV_IDS):
        drive(env_id, model_steps, "model", k)
    phases["after_model_steps"] = snapshot()
    for k, env_id in enumerate(uvs_gym.ENV_IDS):
        if pixel_steps:
            drive(env_id, pixel_steps, "pixels", k)
    phases["after_pixel_steps"] = snapshot()
    create_and_close(envs)
    end = snapshot()
    tracemalloc.stop()
    report = {
        key: {"start": start[key], "end": end[key], "growth": end[key] - start[key]}
        for key in start
    }
    report["fds"] = {k: int(v) for k, v in report["fds"].items()}
    report["phases"] = phases
    report["settings"] = {
        "model_steps": model_steps,
        "pixel_steps": pixel_steps,
        "envs": envs,
        "env_ids": list(uvs_gym.ENV_IDS),
        "wall_s": time.perf_counter() - t0,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(dumps(report))
    return report


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--model-steps", type=int, default=100_000)
    parser.add_argument("--pixel-steps", type=int, default=20_000)
    parser.add_argument("--envs", type=int, default=200)
    parser.add_argument("--out", type=Path, default=Path("results") / "soak.json")
    args = parser.parse_args()
    report = soak(args.model_steps, args.pixel_steps, args.envs, args.out)
    for key, unit in (("rss_mb", "MB"), ("rss_untrimmed_mb", "MB"), ("heap_mb", "MB"), ("fds", "")):
        r = report[key]
        print(
            f"{key:8s} start {r['start']:10.2f} end {r['end']:10.2f} "
            f"growth {r['growth']:+9.2f} {unit}"
        )
    print(f"{report['settings']['wall_s']:.0f} s; wrote {args.out}")


if __name__ == "__main__":
    main()
