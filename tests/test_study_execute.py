"""Where the study's episodes run: a process's kept env, and crash-isolated pool workers (a
worker that dies in native code costs only its episode, which runs once more)."""

from __future__ import annotations

import json
import multiprocessing
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from agents.study import execute
from agents.study.plan import Run
from agents.study.workers import Died, imap_unordered
from tests import crashing_agents

ROOT = Path(__file__).resolve().parents[1]
MICRO = "uvs_gym/MicroPosition-v0"
FORKSERVER = multiprocessing.get_context("forkserver")


def test_a_kept_env_is_not_reused_for_another_step_limit() -> None:
    """Two runs differing only in their step limit, one after the other in one process: each
    episode runs to its own limit (a kept env keyed without it would end both at the first's)."""
    runs = [
        Run("micro-position", MICRO, {"zoom": 1.0}, "ibvs", "position", max_episode_steps=n)
        for n in (7, 12, 7)
    ]
    try:
        episodes = [execute.run_job((i, run, 0))[1] for i, run in enumerate(runs)]
    finally:
        execute.release_envs()
    assert [len(ep.actions) for ep in episodes] == [7, 12, 7]
    assert all(ep.truncated and not ep.failed for ep in episodes)


def test_a_pool_worker_is_replaced_after_its_episodes() -> None:
    jobs = imap_unordered(crashing_agents.pid, range(7), 1, FORKSERVER, max_tasks_per_child=3)
    pids = Counter(pid for _, pid in jobs)
    assert sorted(pids.values()) == [1, 3, 3] and os.getpid() not in pids


def test_a_job_whose_worker_dies_costs_only_itself() -> None:
    """Item 2's worker aborts each time: it is tried twice (two workers die), the others run."""
    outcomes = dict(imap_unordered(crashing_agents.aborts_on_two, range(5), 2, FORKSERVER))
    died = outcomes.pop(2)
    assert outcomes == {0: 0, 1: 1, 3: 3, 4: 4}
    assert died == Died(-6, 2)
    assert str(died) == "worker process died of SIGABRT (signal 6) on each of its 2 tries"


SMALL_PLAN = """
name = "small"
agents = ["ibvs"]
seeds = [0]
env_kwargs = { features = "model", terminate_on_success = false }

[[run]]
task = "micro-position"
env_id = "uvs_gym/MicroPosition-v0"
kind = "position"
env_kwargs = { zoom = 1.0 }
max_episode_steps = 40
"""


def test_a_study_goes_on_past_workers_that_die_and_reports_them(tmp_path: Path) -> None:
    """A study (a subprocess, two pool workers) with an agent that segfaults in every episode
    and one that aborts once: the first's episodes are recorded failed with the signal after a
    retry each, the second's retried episode succeeds, the other rows are whole."""
    segfaults, aborts = "tests.crashing_agents:segfaults", "tests.crashing_agents:aborts_once"
    marker, out, plan = tmp_path / "aborted", tmp_path / "out", tmp_path / "plan.toml"
    plan.write_text(SMALL_PLAN)
    argv = ["--plan", str(plan), "--seeds", "0", "1", "--agents", "ibvs", segfaults, aborts]
    done = subprocess.run(
        [sys.executable, "scripts/compare_agents.py", *argv, "--workers", "2", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), crashing_agents.CRASHES: str(marker)},
    )
    assert done.returncode == 1, done.stderr[-3000:]  # failed episodes: reported, exit 1
    assert marker.exists()  # the aborting agent did abort once
    summary = json.loads((out / "summary.json").read_text())
    rows = {r["agent"]: r for r in summary["rows"]}
    assert len(rows) == 3 and summary["meta"]["failed_episodes"] == 2
    cause = (
        "worker process died of SIGSEGV (signal 11) on each of its 2 tries "
        "(the episode was retried once in a fresh worker)"
    )
    assert rows[segfaults]["failures"] == [cause, cause]
    assert rows["ibvs"]["failures"] == rows[aborts]["failures"] == []
    assert all(rows[aborts]["per_seed"]["final_true_error_px"])  # both episodes ran (still)
    report = (out / "report.md").read_text()
    assert f"## Failed episodes\n\n- {segfaults} on micro-position: {cause}" in report


@pytest.mark.parametrize("bad", [{"workers": 0}, {"max_tasks_per_child": 0}, {"retries": -1}])
def test_bad_pool_sizes_are_refused(bad: dict[str, int]) -> None:
    options = {"workers": 1, "max_tasks_per_child": 1, "retries": 0, **bad}
    workers = options.pop("workers")
    with pytest.raises(ValueError, match="must be >= 1 and retries >= 0"):
        next(imap_unordered(crashing_agents.pid, [0], workers, FORKSERVER, **options))
