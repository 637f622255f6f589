"""Running the study's episodes: in this process, on a local process pool or on Ray."""

from __future__ import annotations

import importlib
import multiprocessing
import os
import pickle
import sys
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import cv2
import gymnasium as gym
import numpy as np

import uvs_gym  # registers the ids; headless rendering by default
from agents.distributed import ray_map
from agents.factory import AGENT_NAMES, AgentFactory, check_agent, make, register, registered
from agents.runner import Episode, run_episode
from agents.study.plan import Run
from agents.study.workers import Died, imap_unordered

gym.register_envs(uvs_gym)

Job = tuple[int, Run, int]  # (run index, run, seed)


def _env(run: Run) -> gym.Env[Any, Any]:
    kwargs = dict(run.env_kwargs)
    if run.max_episode_steps is not None:
        kwargs["max_episode_steps"] = run.max_episode_steps
    return gym.make(run.env_id, **kwargs)


def _reuse_key(run: Run) -> bytes | None:
    """What a run's env is rebuilt from (its ID, arguments and step limit), under which a
    process keeps it for its next episode; None for an ID from outside uvs_gym, whose
    ``reset(seed=...)`` has not been checked to forget the episodes before it."""
    if not run.env_id.startswith("uvs_gym/"):
        return None
    return pickle.dumps(
        (run.env_id, sorted(run.env_kwargs.items()), run.max_episode_steps, run.packages)
    )


# This process's last env and its key: consecutive episodes of runs with the same env (the
# agents of one row, and their seeds) reuse it instead of building it and its renderer again.
# A uvs_gym env's reset(seed=...) forgets every episode before it (tests/test_reset_history.py),
# so the episodes do not depend on which ran where before them.
_kept: dict[bytes, gym.Env[Any, Any]] = {}


def _reused_env(run: Run) -> tuple[gym.Env[Any, Any], bool]:
    """The run's env, after its plan's packages (which may register its ID and its agent:
    a Ray worker has not imported them): the one kept, if it was built for the same env;
    and whether it is kept for the next episode."""
    for module in run.packages:
        importlib.import_module(module)
    key = _reuse_key(run)
    if key is not None and key in _kept:
        return _kept[key], True
    release_envs()
    env = _env(run)
    if key is not None:
        _kept[key] = env
    return env, key is not None


def release_envs() -> None:
    """Close the env this process keeps for its next episode, if any."""
    while _kept:
        _kept.popitem()[1].close()


def cannot_run(runs: list[Run]) -> list[str]:
    """Why runs cannot start, one line each (their env or agent cannot be built, so every
    episode would fail at once; an agent from outside the project must also take a first
    step of the right shape: ``agents.check_agent``), prefixed with the plan line of the run;
    empty when all can. Built here, before anything runs."""
    problems = []
    try:
        for run in runs:
            where = f"{run.origin}: " if run.origin else ""
            try:
                env, kept = _reused_env(run)
            except Exception as exc:
                problems.append(f"{where}{run.label}: {type(exc).__name__}: {exc}")
                continue
            try:
                agent = make(run.builds, env, **run.agent_params)
                if run.builds not in AGENT_NAMES:
                    check_agent(run.agent, agent, env)
            except Exception as exc:
                problems.append(f"{where}{run.label}: {type(exc).__name__}: {exc}")
            finally:
                if not kept:
                    env.close()
    finally:
        release_envs()
    return problems


def run_job(job: Job) -> tuple[int, Episode]:
    """One episode of one run; a failure to build the env or agent is an episode failure.
    The env is kept for this process's next episode (``_kept``), unless the episode failed."""
    index, run, seed = job
    try:
        env, kept = _reused_env(run)
    except Exception as exc:
        return index, _failed(seed, f"{type(exc).__name__}: {exc}")
    try:
        agent = make(run.builds, env, **run.agent_params)
        episode = run_episode(
            env,
            agent,
            seed,
            jacobian_error=hasattr(agent, "estimator"),
            true_features="distractors" in run.env_kwargs,  # recognition among look-alikes
        )
    except Exception as exc:
        episode = _failed(seed, f"{type(exc).__name__}: {exc}")
    if episode.failed or not kept:
        _kept.clear()  # holds at most this env
        env.close()
    return index, episode


def _failed(seed: int, message: str) -> Episode:
    empty = np.zeros(0)
    return Episode(
        seed,
        empty,
        empty.reshape(0, 0),
        empty.reshape(0, 0),
        empty.reshape(0, 0),
        empty.reshape(0, 0),
        empty,
        empty,
        np.zeros(0, bool),
        None,
        None,
        failed=message,
    )


def _one_thread_each() -> None:
    """In a pool worker: one thread for each library that would start one per core (Mesa's
    rasteriser, OpenCV, torch): the pool already keeps every core busy, and oversubscribed
    threads only spin and swap caches."""
    os.environ["LP_NUM_THREADS"] = "1"  # read when the worker creates its GL context
    os.environ["OMP_NUM_THREADS"] = "1"  # read when torch is first imported
    cv2.setNumThreads(1)
    if "torch" in sys.modules:  # inherited from the parent
        sys.modules["torch"].set_num_threads(1)


def _start_worker(agents: dict[str, AgentFactory]) -> None:
    """A pool worker's set-up: one thread per library, and the agents registered in code in
    the study's process (a worker from the fork server has not run that code)."""
    _one_thread_each()
    for name, factory in agents.items():
        register(name, factory)


def _registered_for_workers() -> dict[str, AgentFactory]:
    """The agents registered in this process, checked to reach a worker (by pickle: a
    factory defined at a module's top level does, a lambda or a local function does not)."""
    agents = registered()
    for name, factory in agents.items():
        try:
            pickle.dumps(factory)
        except Exception as exc:
            raise ValueError(
                f"agent {name!r} was registered with a factory the study's worker processes "
                f"cannot receive ({type(exc).__name__}: {exc}); define it at a module's top "
                "level, or run with --workers 1"
            ) from None
    return agents


MAX_EPISODES_PER_WORKER = 50  # then a pool worker is replaced: native state does not pile up


def _died(seed: int, cause: object) -> Episode:
    return _failed(seed, f"{cause} (the episode was retried once in a fresh worker)")


def _local(
    jobs: list[Job], workers: int, per_worker: int = MAX_EPISODES_PER_WORKER
) -> Iterator[tuple[int, Episode]]:
    if workers <= 1:
        try:
            yield from map(run_job, jobs)
        finally:
            release_envs()
        return
    agents = _registered_for_workers()
    # Workers start from a fork server, never forked from this process: it has loaded the
    # agents (torch's thread pools among them) and may have rendered, and neither Mesa's
    # rasteriser nor those pools survive fork (pixel-mode workers crashed in mjr_readPixels).
    context = multiprocessing.get_context("forkserver")
    # one job per worker at a time, as each finishes: no worker idles behind a chunk of long
    # ones, and a worker's death (native code) names its episode, which runs once more
    for job, outcome in imap_unordered(
        run_job,
        jobs,
        workers,
        context,
        initializer=_start_worker,
        initargs=(agents,),
        max_tasks_per_child=per_worker,
        retries=1,
    ):
        yield (job[0], _died(job[2], outcome)) if isinstance(outcome, Died) else outcome


def _ray(
    jobs: list[Job], address: str | None, per_worker: int = MAX_EPISODES_PER_WORKER
) -> Iterator[tuple[int, Episode]]:
    """The jobs as Ray tasks: a task whose worker dies is retried once by Ray, then recorded as
    failed; a Ray worker process is replaced after ``per_worker`` episodes."""

    def crashed(job: Job, error: Exception) -> tuple[int, Episode]:
        first = str(error).strip().splitlines()[0] if str(error).strip() else ""
        return job[0], _died(job[2], f"Ray worker died: {type(error).__name__}: {first}")

    return ray_map(run_job, jobs, address, max_retries=1, max_calls=per_worker, crashed=crashed)


def run_all(
    runs: list[Run],
    seeds: list[int],
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    ray_address: str | bool | None = False,
    done: Mapping[tuple[int, int], Episode] | None = None,
    record: Callable[[int, Episode], None] | None = None,
    per_worker: int = MAX_EPISODES_PER_WORKER,
) -> list[list[Episode]]:
    """Episodes per run, in seed order, on a local process pool (``workers`` > 1) or on Ray
    (``ray_address``: True or None for a private local instance, or a cluster address).
    Episodes are deterministic given their seed, so the results do not depend on where they
    ran. ``done``: episodes already run, by (run index, seed), which are not run again (a
    resumed study's); ``record(run index, episode)`` is called as each new one finishes.
    A pool or Ray worker is replaced after ``per_worker`` episodes; an episode whose worker
    dies (a crash in native code) runs once more in a fresh worker, then is recorded as failed
    with the cause."""
    done = done or {}
    results: list[list[Episode]] = [[] for _ in runs]
    for (index, _), episode in done.items():
        results[index].append(episode)
    jobs = [(i, run, seed) for i, run in enumerate(runs) for seed in seeds if (i, seed) not in done]
    if ray_address is False:
        outcomes = _local(jobs, workers, per_worker)
    else:
        outcomes = _ray(jobs, None if ray_address is True else ray_address, per_worker)
    for index, episode in outcomes:
        if record is not None:
            record(index, episode)
        results[index].append(episode)
        if progress is not None:
            progress(1)
    order = {seed: k for k, seed in enumerate(seeds)}
    return [sorted(episodes, key=lambda ep: order[ep.seed]) for episodes in results]
