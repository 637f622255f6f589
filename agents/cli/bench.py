"""Speed of the envs, as ratios measured in one run (not a test).

- step-cost ratio: ``env.step`` time in model mode / the time of its physics alone, one
  ``mj_step(model, data, nstep=frame_skip)`` call on the same model (target <= 1.25);
  Gymnasium's Reacher-v5 measured the same way for reference;
- pixel mode: render and vision (bitangent pipeline, or window tracker) milliseconds per frame
  (vision target <= 1 ms at 320x240), and an episode's start in a new env against one in an
  env that ran an episode before (the study reuses envs);
- training: env steps per second of each learner (SB3 SAC + HER on the shipped recipe, its
  levers, sb3-contrib's TQC and CrossQ, the JAX sbx where installed) on PA10ShapeAlign, each in
  a process of its own, with its peak memory and its ratio to the shipped recipe;
- agents: decision time, milliseconds per ``act`` call (median, p99 and max over a full
  episode, against a real-time budget of p99 <= 3.3 ms and max <= 10 ms) of each agent in
  ``agents.AGENT_NAMES`` (``sb3`` and ``sb3-residual`` where a model is shipped) on each env,
  replayed on the observations of a real closed-loop rollout of that agent.

Prints a table and writes ``results/benchmark.json``.

    uvs-bench [--steps 2000] [--out results] [--no-training]

(``uvs-bench`` once the package is installed; ``python scripts/benchmark.py`` in a clone.)
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, cast

import gymnasium as gym
import mujoco
import numpy as np

import agents
import uvs_gym
from agents.jsonio import dumps

gym.register_envs(uvs_gym)


def per_call(fn: Callable[[], object], n: int, repeats: int = 5) -> float:
    """Best-of-``repeats`` mean seconds per call of ``fn`` over ``n`` calls."""
    best = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return float(best)


def zero_action(env: gym.Env) -> np.ndarray:
    """The zero action of ``env``'s (Box) action space."""
    return np.zeros(env.action_space.shape or ())


def mj_step_time(env: gym.Env, n: int) -> float:
    """Seconds per ``mj_step(model, data, nstep=frame_skip)`` (one C call: the physics of a
    step) on the env's own model, from a copy of its state."""
    u: Any = env.unwrapped  # the servoing env: model, data, frame_skip
    data = mujoco.MjData(u.model)
    mujoco.mj_copyData(data, u.model, u.data)
    return per_call(lambda: mujoco.mj_step(u.model, data, nstep=u.frame_skip), n, repeats=1)


def step_ratio(
    env: gym.Env, n: int, action: Callable[[], np.ndarray], rounds: int = 7
) -> dict[str, float]:
    """env.step seconds / mj_step(nstep=frame_skip) seconds, resetting whenever an episode
    ends.

    Both are timed back to back in each of ``rounds`` rounds and the median ratio is kept, so
    a slow spell of the machine affects numerator and denominator alike."""
    env.reset(seed=0)
    actions = [action() for _ in range(64)]
    state = {"i": 0}

    def one_step() -> None:
        state["i"] += 1
        _, _, terminated, truncated, _ = env.step(actions[state["i"] % 64])
        if terminated or truncated:
            env.reset()

    frame_skip = int(env.unwrapped.frame_skip)  # type: ignore[attr-defined]
    steps, mjs = [], []
    for _ in range(rounds):
        steps.append(per_call(one_step, n, repeats=1))
        mjs.append(mj_step_time(env, n))
    ratios = np.array(steps) / np.array(mjs)
    return {
        "step_us": float(np.median(steps)) * 1e6,
        "mj_step_us": float(np.median(mjs)) * 1e6,
        "frame_skip": frame_skip,
        "ratio": float(np.median(ratios)),
        "ratio_min": float(ratios.min()),
        "ratio_max": float(ratios.max()),
    }


def pixel_costs(env_id: str, n: int) -> dict[str, float]:
    """Milliseconds per frame of rendering the sensor camera and of the task's vision
    (bitangent pipeline or window tracker) on that frame."""
    env = gym.make(env_id, features="pixels", render_mode="rgb_array")
    env.reset(seed=0)
    u: Any = env.unwrapped  # its renderer, camera image and task
    # the renderer itself: the env renders a frame once and keeps it for the same state
    render = per_call(lambda: u._renderer.rgb(u.data), n, repeats=3)
    image = u.camera_image().copy()
    vision = per_call(lambda: u.task.image_features(image), n * 5, repeats=3)
    step = per_call(lambda: env.step(zero_action(env)), n, repeats=3)
    env.close()
    return {
        "render_ms": render * 1e3,
        "vision_ms": vision * 1e3,
        "pixel_step_ms": step * 1e3,
        "agreement_rms_px": pixel_agreement(env_id),
        **episode_setup(env_id),
    }


def episode_setup(env_id: str, episodes: int = 5) -> dict[str, float]:
    """Milliseconds to start a pixel-mode episode in a new env (``gym.make`` and the first
    ``reset``: the renderer's context is made and its shaders compiled) and in an env that
    ran one before (``reset`` alone, as the study's workers do), medians, and their ratio."""
    gym.make(env_id, features="pixels").close()  # imports and module caches warm
    new, reused = [], []
    for seed in range(episodes):
        t0 = time.perf_counter()
        env = gym.make(env_id, features="pixels")
        env.reset(seed=seed)
        new.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        env.reset(seed=seed + episodes)
        reused.append(time.perf_counter() - t0)
        env.close()
    return {
        "new_env_episode_start_ms": float(np.median(new)) * 1e3,
        "reused_env_episode_start_ms": float(np.median(reused)) * 1e3,
        "new_over_reused": float(np.median(new) / np.median(reused)),
    }


def pixel_agreement(env_id: str, seeds: int = 8, steps: int = 60) -> float:
    """RMS px of pixel-mode features minus the true (model) features on the same frames,
    under random actions of up to 30 % of the speed limit, ``seeds`` episodes."""
    env = gym.make(env_id, features="pixels", terminate_on_success=False)
    u: Any = env.unwrapped
    rng = np.random.default_rng(1)
    high = cast(gym.spaces.Box, env.action_space).high
    errors = []
    for seed in range(seeds):
        env.reset(seed=seed)
        for _ in range(steps):
            action = rng.uniform(-0.3, 0.3, high.shape) * high
            _, _, terminated, truncated, _ = env.step(action)
            measured, true = u.task.image_features(u.camera_image()), u.task.true_features(u.data)
            if measured is None or true is None or terminated or truncated:
                break
            errors.append(measured - true)
    env.close()
    return float(np.sqrt(np.mean(np.square(errors))))


BUDGET_MS = {"p99": 3.3, "max": 10.0}  # a tenth of the 30 Hz camera period; no frame past 10 ms


def act_times(env_id: str, steps: int = 600, repeats: int = 3) -> dict[str, dict[str, float]]:
    """Milliseconds per ``act`` call of each agent on ``env_id`` over a full episode of
    ``steps`` frames in model mode: median, p99 and max over the calls, and their mean. A
    closed-loop rollout of the agent records its observations, then a fresh agent replays them
    ``repeats`` times; each call's time is its least over the replays (its own cost, not the
    machine's other load), so the calls see the probing, estimation and control phases of a
    real episode."""
    from agents.sb3 import shipped_baseline_path

    out: dict[str, dict[str, float]] = {}
    shipped = {
        "sb3": shipped_baseline_path(env_id),
        "sb3-residual": shipped_baseline_path(env_id, True),
    }
    names = [*agents.CLASSICAL_AGENTS, *(name for name, path in shipped.items() if path)]
    for name in names:
        env = gym.make(env_id, terminate_on_success=False, max_episode_steps=steps)
        obs, info = env.reset(seed=0)
        if name in agents.PLATE_ONLY and obs["achieved_goal"].size < 6:
            env.close()  # one marker is no plate (agents.make refuses it): "-" in the table
            continue
        agent = agents.make(name, env)
        agent.reset(obs, info)
        record = [(obs, info)]
        for _ in range(steps):
            obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
            record.append((obs, info))
            if terminated or truncated:
                break
        times = np.full((repeats, len(record)), np.inf)
        for r in range(repeats):
            agent.reset(*record[0])
            for k, (o, i) in enumerate(record):
                t0 = time.perf_counter()
                agent.act(o, i)
                times[r, k] = time.perf_counter() - t0
        env.close()
        ms = times.min(axis=0) * 1e3
        out[name] = {
            "median_ms": float(np.median(ms)),
            "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()),
            "mean_ms": float(ms.mean()),
            "frames": len(record),
        }
    return out


def episode_file_cost(
    runs: list[Any], seeds: list[int], results: list[list[Any]]
) -> dict[str, Any]:
    """What the study's episode file (``--resume``) costs: per episode, the append (encode,
    write, fsync) in the study's process and its bytes; and the read of the whole file."""
    import tempfile

    from agents.study.checkpoint import EPISODES, EpisodeLog

    with tempfile.TemporaryDirectory() as folder:
        out = Path(folder)
        log = EpisodeLog.open(out, runs, seeds, {}, resume=False)
        times = []
        for index, episodes in enumerate(results):
            for episode in episodes:
                t0 = time.perf_counter()
                log.append(index, episode)
                times.append(time.perf_counter() - t0)
        log.close()
        size = (out / EPISODES).stat().st_size
        t0 = time.perf_counter()
        EpisodeLog.open(out, runs, seeds, {}, resume=True).close()
        read_s = time.perf_counter() - t0
    return {
        "append_ms_median": 1e3 * float(np.median(times)),
        "append_ms_max": 1e3 * max(times),
        "bytes_per_episode": size / len(times),
        "read_ms_per_episode": 1e3 * read_s / len(times),
    }


def study_scaling(seeds: list[int]) -> dict[str, Any]:
    """Wall time of the same study episodes with 1 and 2 pool workers and on local Ray
    (speed-ups over 1 worker; Ray's overhead per episode against the 2-worker pool)."""
    from agents.study.execute import run_all
    from agents.study.plan import build_plan

    runs = build_plan(("micro-position", "robustness"), quick=True)
    episodes = len(runs) * len(seeds)
    timing: dict[str, Any] = {"episodes": episodes}
    pools: tuple[tuple[str, dict[str, Any]], ...] = (
        ("pool_1", {"workers": 1}),
        ("pool_2", {"workers": 2}),
    )
    for name, kwargs in pools:
        t0 = time.perf_counter()
        results = run_all(runs, seeds, **kwargs)
        timing[f"{name}_s"] = time.perf_counter() - t0
    timing["episode_file"] = episode_file_cost(runs, seeds, results)
    try:
        import ray

        ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
        try:
            run_all(runs, seeds[:1], ray_address=True)  # warm the workers up
            t0 = time.perf_counter()
            run_all(runs, seeds, ray_address=True)
            timing["ray_2_s"] = time.perf_counter() - t0
        finally:
            ray.shutdown()
    except ImportError:
        timing["ray_2_s"] = None
    timing["speedup_pool_2"] = timing["pool_1_s"] / timing["pool_2_s"]
    if timing["ray_2_s"] is not None:
        timing["speedup_ray_2"] = timing["pool_1_s"] / timing["ray_2_s"]
        timing["ray_overhead_ms_per_episode"] = (
            1e3 * (timing["ray_2_s"] - timing["pool_2_s"]) / episodes
        )
    return timing


def vector_rate(env_id: str, n: int = 4, steps: int = 300) -> dict[str, float]:
    """Steps per second of ``gym.make_vec`` (sync, async) with n envs against n single envs."""
    out = {}
    for mode in ("sync", "async"):
        envs = gym.make_vec(env_id, num_envs=n, vectorization_mode=mode)
        envs.reset(seed=0)
        zero = np.zeros(envs.action_space.shape or ())
        t0 = time.perf_counter()
        for _ in range(steps):
            envs.step(zero)
        out[f"{mode}_steps_per_s"] = n * steps / (time.perf_counter() - t0)
        envs.close()
    singles = [gym.make(env_id) for _ in range(n)]
    for k, env in enumerate(singles):
        env.reset(seed=k)
    zero = zero_action(singles[0])
    t0 = time.perf_counter()
    for _ in range(steps):
        for env in singles:
            *_, terminated, truncated, _ = env.step(zero)
            if terminated or truncated:
                env.reset()
    out["single_steps_per_s"] = n * steps / (time.perf_counter() - t0)
    out["async_over_single"] = out["async_steps_per_s"] / out["single_steps_per_s"]
    return out


def image_obs_costs(n: int, image_size: tuple[int, int] = (84, 84)) -> dict[str, dict[str, float]]:
    """Milliseconds per ``env.step`` of each ID without and with
    ``uvs_gym.wrappers.ImageObservation`` at ``image_size`` (the raw sensor view rendered at the
    sensor's size every step, then resized), in model mode and in pixel mode (which renders
    that view for its features already), best of 3 rounds of ``n`` zero-action steps, and the
    model-mode ratio; prints the table (docs/images.md)."""
    from uvs_gym.wrappers import ImageObservation

    def step_ms(env: gym.Env) -> float:
        env.reset(seed=0)
        zero = zero_action(env)

        def one_step() -> None:
            *_, terminated, truncated, _ = env.step(zero)
            if terminated or truncated:
                env.reset()

        ms = per_call(one_step, n, repeats=3) * 1e3
        env.close()
        return ms

    shown: dict[str, Any] = {"render_mode": "rgb_array", "render_overlay": False}
    out: dict[str, dict[str, float]] = {}
    for env_id in uvs_gym.ENV_IDS:
        r = out[env_id] = {}
        for mode in ("model", "pixels"):
            kwargs: dict[str, Any] = {"terminate_on_success": False, "features": mode}
            r[f"{mode}_step_ms"] = step_ms(gym.make(env_id, **kwargs))
            image_env = ImageObservation(gym.make(env_id, **kwargs, **shown), image_size)
            r[f"{mode}_image_step_ms"] = step_ms(image_env)
        r["image_over_model"] = r["model_image_step_ms"] / r["model_step_ms"]
    title = f"image obs {image_size[0]}x{image_size[1]}, ms/step"
    print(f"\n{title:32s} {'model':>8s} {'+image':>8s} {'ratio':>6s} {'pixels':>8s} {'+image':>8s}")
    for env_id, r in out.items():
        print(
            f"{env_id:32s} {r['model_step_ms']:8.3f} {r['model_image_step_ms']:8.2f} "
            f"{r['image_over_model']:6.1f} {r['pixels_step_ms']:8.2f} "
            f"{r['pixels_image_step_ms']:8.2f}"
        )
    return out


# -- training throughput ------------------------------------------------------------------------
# Each learner on the shipped PA10ShapeAlign recipe (agents/baselines/README.md): its training
# env (conditions, history, goal-error extractor), HER, batch 256, 128-128 networks, one torch
# thread, unless the row says otherwise. sbx (JAX) flattens the Dict: no goal-error extractor.
TRAINING_RUNS: dict[str, dict[str, Any]] = {
    "sb3 SAC+HER (shipped recipe)": {"lib": "stable_baselines3", "algo": "SAC"},
    "sb3 SAC+HER, train_freq 4": {"lib": "stable_baselines3", "algo": "SAC", "train_freq": 4},
    "sb3 SAC+HER, train_freq 8": {"lib": "stable_baselines3", "algo": "SAC", "train_freq": 8},
    "sb3 SAC+HER, batch 64": {"lib": "stable_baselines3", "algo": "SAC", "batch_size": 64},
    "sb3 SAC+HER, 2 envs": {"lib": "stable_baselines3", "algo": "SAC", "n_envs": 2},
    "sb3 SAC+HER, 2 torch threads": {"lib": "stable_baselines3", "algo": "SAC", "threads": 2},
    "sb3-contrib TQC+HER": {"lib": "sb3_contrib", "algo": "TQC"},
    "sb3-contrib CrossQ+HER": {"lib": "sb3_contrib", "algo": "CrossQ"},
    "sbx SAC+HER": {"lib": "sbx", "algo": "SAC"},
    "sbx SAC+HER, train_freq 8": {"lib": "sbx", "algo": "SAC", "train_freq": 8},
    "sbx CrossQ+HER": {"lib": "sbx", "algo": "CrossQ"},
}


def training_rate(name: str, steps: int) -> dict[str, Any]:
    """Env steps per second of one :data:`TRAINING_RUNS` learner over ``steps`` steps after
    its warm-up (1000 random steps, then 200 trained ones: JIT compilation, first updates),
    and this process's peak memory (run each in a fresh process: ``--training-run NAME``)."""
    import resource

    import torch
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.vec_env import VecNormalize

    from agents.sb3.config import TrainConfig
    from agents.sb3.features import GoalErrorExtractor
    from agents.sb3.trainer import make_vec

    run = TRAINING_RUNS[name]
    torch.set_num_threads(run.get("threads", 1))
    cfg = TrainConfig(
        env_id="uvs_gym/PA10ShapeAlign-v0",
        env_kwargs={"terminate_on_success": False, "max_episode_steps": 300},
        action_power=3,
        action_scale=0.2,
        history=4,
        history_changes=True,
        conditions={},
    )
    n_envs = run.get("n_envs", 1)
    venv = VecNormalize(
        make_vec(cfg, cfg.env_kwargs, n_envs, 0, training=True),
        norm_obs=True,
        norm_reward=False,
        norm_obs_keys=["observation"],
    )
    policy_kwargs: dict[str, Any] = {"net_arch": [128, 128]}
    if run["lib"] != "sbx":  # sbx (JAX) flattens the Dict: no torch extractor
        policy_kwargs["features_extractor_class"] = GoalErrorExtractor
    try:
        cls = getattr(__import__(run["lib"]), run["algo"])
        model = cls(
            "MultiInputPolicy",
            venv,
            replay_buffer_class=HerReplayBuffer,
            replay_buffer_kwargs={"goal_selection_strategy": "future", "n_sampled_goal": 4},
            batch_size=run.get("batch_size", 256),
            gamma=0.95,
            learning_rate=1e-3,
            learning_starts=1000,
            buffer_size=100_000,
            train_freq=run.get("train_freq", 1),
            gradient_steps=1,
            policy_kwargs=policy_kwargs,
            seed=0,
        )
    except (ImportError, ValueError, AssertionError) as exc:  # not installed or not supported
        return {"error": f"{type(exc).__name__}: {exc}"[:160]}
    model.learn(1200)
    t0 = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    rate = steps / (time.perf_counter() - t0)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return {"env_steps_per_s": rate, "peak_rss_mb": peak_mb}


def training_rates(steps: int) -> dict[str, dict[str, Any]]:
    """:func:`training_rate` of every learner, each in its own process, one after another
    (the same machine state for all), with its ratio to the shipped recipe's rate."""
    import json
    import subprocess

    out: dict[str, dict[str, Any]] = {}
    for name in TRAINING_RUNS:
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "agents.cli.bench",
                "--training-run",
                name,
                "--steps",
                str(steps),
            ],
            capture_output=True,
            text=True,
            check=False,
        )
        if done.returncode == 0:
            out[name] = json.loads(done.stdout)  # the learner's one JSON document
        else:
            err = done.stderr.strip().splitlines()
            out[name] = {"error": err[-1] if err else f"exit code {done.returncode}"}
    base = out[next(iter(TRAINING_RUNS))].get("env_steps_per_s")
    print(f"\n{'training, PA10ShapeAlign-v0':36s} {'steps/s':>8s} {'ratio':>6s} {'peak MB':>8s}")
    for name, r in out.items():
        if "env_steps_per_s" in r:
            r["over_shipped_recipe"] = r["env_steps_per_s"] / base if base else float("nan")
            print(
                f"{name:36s} {r['env_steps_per_s']:8.1f} {r['over_shipped_recipe']:6.2f} "
                f"{r['peak_rss_mb']:8.0f}"
            )
        else:
            print(f"{name:36s} {r['error']}")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--out", type=Path, default=Path("results"))
    parser.add_argument(
        "--no-training", action="store_true", help="skip the training throughput (~6 min)"
    )
    parser.add_argument("--training-run", choices=TRAINING_RUNS, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.training_run:  # one learner in this process (training_rates runs each so)
        print(dumps(training_rate(args.training_run, args.steps)))
        return 0
    rng = np.random.default_rng(0)
    results: dict[str, Any] = {
        "machine": {
            "python": platform.python_version(),
            "processor": platform.processor(),
            "mujoco": mujoco.__version__,
            "gymnasium": gym.__version__,
        },
        "envs": {},
    }
    for env_id in uvs_gym.ENV_IDS:
        env = gym.make(env_id, terminate_on_success=False)
        small = 0.05 * cast(gym.spaces.Box, env.action_space).high

        def sample(s: np.ndarray = small) -> np.ndarray:
            return np.asarray(rng.uniform(-s, s))

        unwrapped = step_ratio(env.unwrapped, args.steps, sample)
        wrapped = step_ratio(env, args.steps, sample)
        env.close()
        results["envs"][env_id] = {
            "model_mode": unwrapped,
            "model_mode_gym_make": wrapped,
            "pixels": pixel_costs(env_id, max(20, args.steps // 50)),
            "act_ms": act_times(env_id),
        }
    try:
        reacher = gym.make("Reacher-v5")
        results["reference_reacher_v5"] = step_ratio(
            reacher, args.steps, lambda: reacher.action_space.sample()
        )
        reacher.close()
    except Exception as exc:  # gymnasium's MuJoCo envs are optional here
        results["reference_reacher_v5"] = {"error": repr(exc)}

    print(
        f"{'env':32s} {'step us':>9s} {'physics us':>10s} {'skip':>5s} {'ratio':>6s} "
        f"{'ratio(make)':>11s} {'render ms':>9s} {'vision ms':>9s} {'pixel step ms':>13s} "
        f"{'px rms':>6s}"
    )
    for env_id, r in results["envs"].items():
        m, w, p = r["model_mode"], r["model_mode_gym_make"], r["pixels"]
        print(
            f"{env_id:32s} {m['step_us']:9.1f} {m['mj_step_us']:10.2f} {m['frame_skip']:5d} "
            f"{m['ratio']:6.3f} {w['ratio']:11.3f} {p['render_ms']:9.2f} {p['vision_ms']:9.3f} "
            f"{p['pixel_step_ms']:13.2f} {p['agreement_rms_px']:6.3f}"
        )
    ref = results["reference_reacher_v5"]
    if "ratio" in ref:
        print(
            f"{'Reacher-v5 (reference)':32s} {ref['step_us']:9.1f} {ref['mj_step_us']:10.2f} "
            f"{ref['frame_skip']:5d} {ref['ratio']:6.3f}"
        )
    print(f"\n{'pixel episode start, ms':32s} {'new env':>9s} {'reused':>9s} {'ratio':>6s}")
    for env_id, r in results["envs"].items():
        p = r["pixels"]
        print(
            f"{env_id:32s} {p['new_env_episode_start_ms']:9.1f} "
            f"{p['reused_env_episode_start_ms']:9.1f} {p['new_over_reused']:6.1f}"
        )
    budget = f"p99 <= {BUDGET_MS['p99']} ms, max <= {BUDGET_MS['max']} ms"
    print(f"\nact ms per call over a full episode, median / p99 / max (budget: {budget})")
    for env_id, r in results["envs"].items():
        print(env_id)
        for name, t in r["act_ms"].items():
            late = t["p99_ms"] > BUDGET_MS["p99"] or t["max_ms"] > BUDGET_MS["max"]
            print(
                f"  {name:28s} {t['median_ms']:8.3f} {t['p99_ms']:8.3f} {t['max_ms']:8.3f}"
                + ("  over budget" if late else "")
            )
    results["vector_envs"] = {env_id: vector_rate(env_id) for env_id in uvs_gym.ENV_IDS[::2]}
    print(f"\n{'vector env steps/s (4 envs)':32s} {'sync':>10s} {'async':>10s} {'4 singles':>10s}")
    for env_id, r in results["vector_envs"].items():
        print(
            f"{env_id:32s} {r['sync_steps_per_s']:10.0f} {r['async_steps_per_s']:10.0f} "
            f"{r['single_steps_per_s']:10.0f}"
        )
    results["image_obs"] = image_obs_costs(max(20, args.steps // 20))
    scaling = results["study_scaling"] = study_scaling(seeds=[0, 1, 2, 3])
    print(
        f"\nstudy, {scaling['episodes']} episodes: pool 1 worker {scaling['pool_1_s']:.1f} s, "
        f"2 workers {scaling['pool_2_s']:.1f} s (x{scaling['speedup_pool_2']:.2f})"
        + (
            ""
            if scaling["ray_2_s"] is None
            else f", local Ray 2 CPUs {scaling['ray_2_s']:.1f} s (x{scaling['speedup_ray_2']:.2f}, "
            f"{scaling['ray_overhead_ms_per_episode']:+.1f} ms per episode vs the pool)"
        )
    )
    file = scaling["episode_file"]
    print(
        f"episode file (--resume): append {file['append_ms_median']:.1f} ms median "
        f"({file['append_ms_max']:.1f} max) and {file['bytes_per_episode'] / 1e3:.1f} kB per "
        f"episode, read back {file['read_ms_per_episode']:.1f} ms per episode"
    )
    if not args.no_training:
        results["training"] = training_rates(args.steps)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "benchmark.json").write_text(dumps(results))
    print(f"wrote {args.out / 'benchmark.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
