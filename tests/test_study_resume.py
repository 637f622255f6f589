"""Episode checkpoints: a study killed at any point resumes (``--resume OUT``) to the outputs of a
study never stopped, a torn last line is dropped, and a folder of another study is refused."""

from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest

from agents.runner import Episode
from agents.study.checkpoint import EPISODES, EpisodeLog, StudyMismatch, read_study
from agents.study.plan import Run
from tests.conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
PLAN = """
name = "resume"
agents = ["ibvs", "rls-optimal"]
seeds = [0, 1, 2]
env_kwargs = { features = "model", terminate_on_success = false }

[[run]]
task = "micro-position"
env_id = "uvs_gym/MicroPosition-v0"
kind = "position"
env_kwargs = { zoom = 1.0 }
max_episode_steps = 60
"""
EPISODE_COUNT = 6  # 2 agents x 3 seeds


def _lines(out: Path) -> int:
    path = out / EPISODES
    return path.read_bytes().count(b"\n") if path.exists() else 0


def _gone(group: int) -> bool:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return True
    return False


def _killed_midway(argv: list[str], out: Path, after: int) -> None:
    """Run the study in a subprocess and SIGKILL it once ``after`` episodes are written; its
    pool workers (in its process group) must then end by themselves."""
    log = (out.parent / f"{out.name}.log").open("w")
    study = subprocess.Popen(
        [sys.executable, "scripts/compare_agents.py", *argv, "--out", str(out)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
        stdout=log,
        stderr=log,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 300
        while _lines(out) < after:
            assert study.poll() is None, "the study ended before it could be killed"
            assert time.monotonic() < deadline, "no episodes written in 300 s"
            time.sleep(0.02)
        os.kill(study.pid, signal.SIGKILL)
        study.wait()
        deadline = time.monotonic() + 60
        while not _gone(study.pid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert _gone(study.pid), "the killed study's workers outlived it"
    finally:
        if not _gone(study.pid):
            os.killpg(study.pid, signal.SIGKILL)
        log.close()


def test_a_killed_study_resumes_to_the_outputs_of_one_never_stopped(tmp_path: Path) -> None:
    plan = tmp_path / "plan.toml"
    plan.write_text(PLAN)
    argv = ["--plan", str(plan), "--workers", "2"]
    killed, whole = tmp_path / "killed", tmp_path / "whole"
    _killed_midway(argv, killed, after=2)
    kept = _lines(killed)
    assert 2 <= kept < EPISODE_COUNT and not read_study(killed)["complete"]  # type: ignore[index]

    script = load_script("compare_agents")
    assert script.main(["--resume", str(killed), "--workers", "2"]) == 0  # its arguments read
    assert script.main([*argv, "--out", str(whole)]) == 0
    assert read_study(killed)["complete"]  # type: ignore[index]
    assert _lines(killed) == _lines(whole) == EPISODE_COUNT  # each episode written once
    # every episode line, every figure and the report byte for byte; summary.json but its time
    episodes = [sorted((out / EPISODES).read_bytes().splitlines()) for out in (killed, whole)]
    assert episodes[0] == episodes[1]
    names = sorted(p.name for p in whole.iterdir() if p.suffix in (".png", ".md"))
    assert names == sorted(p.name for p in killed.iterdir() if p.suffix in (".png", ".md"))
    assert "report.md" in names and len(names) > 2
    for name in names:
        assert (killed / name).read_bytes() == (whole / name).read_bytes(), name
    timeless = [
        (out / "summary.json").read_text().replace(f'"wall_time_s": {wall}', "")
        for out, wall in (
            (out, json.loads((out / "summary.json").read_text())["meta"]["wall_time_s"])
            for out in (killed, whole)
        )
    ]
    assert timeless[0] == timeless[1]


def _episode(seed: int) -> Episode:
    """A made-up episode with every kind of field: NaN, infinity, booleans, None."""
    t = np.arange(5) / 30.0
    error = np.array([3.0, 2.0, np.inf, np.nan, 0.5]) + seed
    return Episode(
        seed,
        t,
        np.full((5, 2), 1.5 + seed),
        np.zeros((5, 2)),
        np.ones((5, 2)),
        np.full((4, 2), -0.25),
        error,
        error * 1e-6,
        np.array([True, True, False, False, True]),
        None,
        np.array([np.nan, 0.5, 0.25, 0.125, 0.0]),
        truncated=True,
        features_lost=seed == 1,
        failed="RuntimeError: no" if seed == 2 else None,
    )


def _same(a: Episode, b: Episode) -> None:
    for field in dataclasses.fields(Episode):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if isinstance(x, np.ndarray):
            assert isinstance(y, np.ndarray) and x.dtype == y.dtype, field.name
            np.testing.assert_array_equal(x, y)
        else:
            assert x == y, field.name


def test_a_torn_last_line_is_dropped_with_a_warning(tmp_path: Path) -> None:
    runs = [Run("micro-position", "uvs_gym/MicroPosition-v0", {"zoom": 1.0}, "ibvs", "position")]
    seeds, made = [0, 1, 2], [_episode(seed) for seed in (0, 1, 2)]
    log = EpisodeLog.open(tmp_path, runs, seeds, {}, resume=False)
    log.append(0, made[0])
    log.append(0, made[1])
    log.close()
    whole = (tmp_path / EPISODES).read_bytes()
    torn = whole.splitlines(keepends=True)[1][:-40]
    (tmp_path / EPISODES).write_bytes(whole + torn)  # a kill in the middle of the third line
    with pytest.warns(UserWarning, match=rf"{EPISODES}:3: a torn last line \(\d+ bytes\)"):
        log = EpisodeLog.open(tmp_path, runs, seeds, {}, resume=True)
    assert sorted(log.done) == [(0, 0), (0, 1)]
    for seed in (0, 1):
        _same(log.done[(0, seed)], made[seed])  # read back exactly
    log.append(0, made[2])
    log.close()
    assert (tmp_path / EPISODES).read_bytes().startswith(whole)  # the torn bytes are gone

    # a whole last line whose newline was not written is kept, and the next line follows it
    (tmp_path / EPISODES).write_bytes((tmp_path / EPISODES).read_bytes()[:-1])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        log = EpisodeLog.open(tmp_path, runs, seeds, {}, resume=True)
        assert sorted(log.done) == [(0, 0), (0, 1), (0, 2)]
        log.append(0, made[0])  # (a duplicate: the first line of an episode is the one read)
        log.close()
        again = EpisodeLog.open(tmp_path, runs, seeds, {}, resume=True)
        again.close()
        assert sorted(again.done) == [(0, 0), (0, 1), (0, 2)]
    _same(log.done[(0, 2)], made[2])

    lines = (tmp_path / EPISODES).read_bytes().splitlines(keepends=True)
    (tmp_path / EPISODES).write_bytes(b"".join([lines[0], b"{not json\n", *lines[1:]]))
    with pytest.raises(StudyMismatch, match=rf"{EPISODES}:2: not an episode line"):
        EpisodeLog.open(tmp_path, runs, seeds, {}, resume=True)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit) as exit_info:
        load_script("compare_agents").parse_args(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_a_folder_that_holds_another_study_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    plan, out = tmp_path / "plan.toml", tmp_path / "out"
    plan.write_text(PLAN)
    script = load_script("compare_agents")
    argv = ["--plan", str(plan), "--out", str(out)]
    args = script.parse_args(argv)
    EpisodeLog.open(out, args.runs, args.seeds, args.arguments, resume=False).close()

    err = _refused(argv, capsys)  # started anew over the unfinished study
    assert f"{out} holds an unfinished study (6 episodes, started with plan={plan}" in err
    assert f"continue it with --resume {out}" in err
    for other in (["--seeds", "0", "1"], ["--agents", "ibvs"], ["--features", "pixels"]):
        err = _refused(["--resume", str(out), "--plan", str(plan), *other], capsys)
        assert f"{out} holds another study than these arguments give" in err
        assert "resume with its arguments (--resume alone reads them" in err
    err = _refused(["--resume", str(out), "--out", str(tmp_path)], capsys)
    assert "name different folders" in err
    err = _refused(["--resume", str(tmp_path / "none")], capsys)
    assert f"{tmp_path / 'none'} holds no study to resume" in err

    resumed = script.parse_args(["--resume", str(out)])  # its own arguments, read back
    assert resumed.seeds == [0, 1, 2] and resumed.arguments == args.arguments
    assert [r.label for r in resumed.runs] == [r.label for r in args.runs]
    assert script.parse_args(["--resume", str(out), *argv[:2]]).runs == args.runs
