"""Scaling out: vector envs driven by batched agents, and the study on a local Ray instance."""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import agents
import uvs_gym
from tests.conftest import load_script

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize("mode", ["sync", "async"])
def test_make_vec_with_a_batched_agent(env_id: str, mode: str) -> None:
    envs = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode)
    single = gym.make(env_id)
    agent = agents.make("ibvs", single)
    obs, _ = envs.reset(seed=[3, 4])
    assert obs["achieved_goal"].shape[0] == 2
    state, starts = None, np.ones(2, dtype=bool)
    for _ in range(5):
        actions, state = agent.predict(obs, state=state, episode_start=starts)
        assert actions.shape == (2, *single.action_space.shape)
        assert all(single.action_space.contains(a) for a in actions)
        obs, _, terminated, truncated, _ = envs.step(actions)
        starts = terminated | truncated
    # the vector env's first sub-env is the single env with the same seed
    first = single.reset(seed=3)[0]
    again = gym.make_vec(env_id, num_envs=2, vectorization_mode=mode).reset(seed=[3, 4])[0]
    np.testing.assert_array_equal(again["desired_goal"][0], first["desired_goal"])
    envs.close()
    single.close()


AFTER_RENDERING = """
import gymnasium as gym, numpy as np, uvs_gym
def main():
    first = gym.make(uvs_gym.ENV_IDS[0], features="pixels")
    first.reset(seed=0)  # this process has rendered: forked children would inherit its display
    first.close()
    for env_id in uvs_gym.ENV_IDS:
        for features in ("model", "pixels"):
            envs = gym.make_vec(env_id, num_envs=2, vectorization_mode="async", features=features)
            envs.reset(seed=[0, 1])
            envs.step(np.zeros((2, *envs.single_action_space.shape), np.float32))
            envs.close()
            print("ok", env_id, features, flush=True)
    try:
        envs = gym.vector.AsyncVectorEnv(
            [lambda: gym.make(uvs_gym.ENV_IDS[2], features="pixels")] * 2, context="fork"
        )
        envs.reset(seed=0)
    except RuntimeError as exc:
        print("fork refused:", exc, flush=True)
if __name__ == "__main__":
    main()
"""


def test_async_vector_envs_work_after_the_process_rendered(tmp_path: Path) -> None:
    """Mesa's display does not survive fork: after this process rendered, async vector envs
    start from a fork server, and an explicit "fork" context is refused with the fix named,
    never a hang (a timeout fails the test)."""
    script = tmp_path / "after_rendering.py"
    script.write_text(AFTER_RENDERING)
    done = subprocess.run(
        [sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    assert sum(line.startswith("ok ") for line in lines) == 2 * len(uvs_gym.ENV_IDS), lines
    assert any("fork refused" in line and "forkserver" in line for line in lines), lines


STUDY_AFTER_FORK_CHOSEN = """
import multiprocessing, sys
import gymnasium as gym, uvs_gym
from tests.conftest import load_script
def main():
    multiprocessing.set_start_method("fork")  # a user's choice, made before anything rendered
    first = gym.make(uvs_gym.ENV_IDS[0], features="pixels")
    first.reset(seed=0)  # this process has rendered: forked workers could not
    first.close()
    args = ["--quick", "--features", "pixels", "--tasks", "micro-position", "shape-align"]
    sys.exit(load_script("compare_agents").main([*args, "--agents", "ibvs", "--workers", "2",
                                                 "--out", sys.argv[1]]))
if __name__ == "__main__":
    main()
"""


def test_the_study_pool_starts_clean_workers_whatever_this_process_did(tmp_path: Path) -> None:
    """The study's workers come from a fork server, so a parent that has rendered (and chose
    "fork" for its own processes) still gets every pixel-mode episode run, not failed."""
    script = tmp_path / "study_after_fork_chosen.py"
    script.write_text(STUDY_AFTER_FORK_CHOSEN)
    out = tmp_path / "out"
    done = subprocess.run(
        [sys.executable, str(script), str(out)],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert done.returncode == 0, (done.stdout[-2000:], done.stderr[-2000:])
    summary = json.loads((out / "summary.json").read_text())
    assert summary["meta"]["failed_episodes"] == 0 and len(summary["rows"]) >= 3


def test_local_ray_gives_the_process_pool_rows(tmp_path: Path) -> None:
    ray = pytest.importorskip("ray")
    script = load_script("compare_agents")
    args = ["--quick", "--tasks", "micro-position", "robustness", "--out"]
    assert script.main([*args, str(tmp_path / "pool"), "--workers", "2"]) == 0
    ray.init(address="local", num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        assert script.main([*args, str(tmp_path / "ray"), "--ray"]) == 0
    finally:
        ray.shutdown()
    pool = json.loads((tmp_path / "pool" / "summary.json").read_text())
    on_ray = json.loads((tmp_path / "ray" / "summary.json").read_text())
    assert on_ray["rows"] == pool["rows"] and len(pool["rows"]) >= 8
    assert on_ray["meta"]["backend"].startswith("ray")


def test_ray_missing_gives_the_install_command(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "ray" else real(name, *a)
    )
    for script, argv in (
        ("compare_agents", ["--quick", "--ray"]),
        ("train_baseline", ["--env", "uvs_gym/MicroPosition-v0", "--seeds", "0", "--ray"]),
    ):
        with pytest.raises(SystemExit):
            load_script(script).main(argv)
        assert "pip install -e '.[distributed]'" in capsys.readouterr().err
