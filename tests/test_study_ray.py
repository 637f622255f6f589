"""The study on Ray: ``--ray`` with no address starts a private local instance and never joins
a running cluster, and a Ray worker that dies costs only its episode (Ray's task retries)."""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests import crashing_agents
from tests.conftest import ROOT, load_script
from tests.test_study_execute import SMALL_PLAN

ray = pytest.importorskip("ray")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _port(address: str) -> int:
    return int(address.rsplit(":", 1)[1])


def _started_with(folder: str) -> list[int]:
    """The processes whose command line names ``folder`` (those of the side cluster)."""
    pids = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and folder.encode() in (entry / "cmdline").read_bytes():
                pids.append(int(entry.name))
        except OSError:  # gone meanwhile
            pass
    return pids


@pytest.fixture
def side_cluster() -> Iterator[tuple[str, dict[str, str]]]:
    """Another job's Ray cluster on this machine: ``ray start --head`` in a subprocess, on free
    loopback ports, with its own temp dir and token; and the environment in which
    ``ray.init()`` alone would join it (``RAY_ADDRESS``, the token). Stopped after."""
    folder = tempfile.mkdtemp(prefix="rayside", dir="/tmp")  # short: Ray's socket paths
    token = Path(folder) / "token"
    token.write_text(secrets.token_hex(32))
    port = _free_port()
    ports = {
        "--port": port,
        "--ray-client-server-port": _free_port(),
        "--dashboard-agent-listen-port": _free_port(),
        "--dashboard-agent-grpc-port": _free_port(),
        "--runtime-env-agent-port": _free_port(),
    }
    command = [
        str(Path(sys.executable).with_name("ray")),
        "start",
        "--head",
        "--block",
        "--node-ip-address=127.0.0.1",
        "--num-cpus=1",
        "--include-dashboard=false",
        "--disable-usage-stats",
        f"--temp-dir={folder}",
        *(f"{name}={value}" for name, value in ports.items()),
    ]
    env = {**os.environ, "RAY_AUTH_TOKEN_PATH": str(token)}
    log_path = Path(folder) / "ray_start.log"
    with log_path.open("w") as log:
        cluster = subprocess.Popen(command, stdout=log, stderr=log, env=env, start_new_session=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 180
        while "Ray runtime started" not in (text := log_path.read_text()):
            assert cluster.poll() is None and time.monotonic() < deadline, text[-2000:]
            time.sleep(0.5)
        yield address, {**env, "RAY_ADDRESS": address}
    finally:
        os.killpg(cluster.pid, signal.SIGTERM)
        try:
            cluster.wait(5)
        except subprocess.TimeoutExpired:
            os.killpg(cluster.pid, signal.SIGKILL)
            cluster.wait()
        for pid in _started_with(folder):  # any that left the process group
            os.kill(pid, signal.SIGKILL)
        shutil.rmtree(folder, ignore_errors=True)


# The study under ``--ray`` with no address, in a process of its own (Ray keeps a process's
# token once read), printing the address of every cluster its ray.init joined.
JOINS = """
import sys
import ray
from tests.conftest import ROOT, load_script

init = ray.init


def recording_init(*args, **kwargs):
    context = init(*args, **kwargs)
    print("joined", context.address_info["gcs_address"], flush=True)
    return context


ray.init = recording_init
sys.exit(load_script("compare_agents").main(sys.argv[1:]))
"""


def _study(tmp_path: Path, *argv: str) -> tuple[int, dict[str, Any]]:
    plan, out = tmp_path / "plan.toml", tmp_path / "out"
    plan.write_text(SMALL_PLAN)
    code = load_script("compare_agents").main(["--plan", str(plan), *argv, "--out", str(out)])
    return code, json.loads((out / "summary.json").read_text())


def test_ray_with_no_address_never_joins_a_running_cluster(
    side_cluster: tuple[str, dict[str, str]], tmp_path: Path
) -> None:
    side, env = side_cluster
    plan, out = tmp_path / "plan.toml", tmp_path / "out"
    plan.write_text(SMALL_PLAN)
    done = subprocess.run(
        [sys.executable, "-c", JOINS, "--plan", str(plan), "--ray", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        cwd=ROOT,
        env={**env, "PYTHONPATH": str(ROOT)},
    )
    assert done.returncode == 0, done.stderr[-3000:]
    joined = [line.split()[1] for line in done.stdout.splitlines() if line.startswith("joined")]
    assert len(joined) == 1 and _port(joined[0]) != _port(side), (joined, side)
    assert len(json.loads((out / "summary.json").read_text())["rows"]) == 1


def test_a_ray_worker_that_dies_costs_only_its_episode(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """On Ray (a private local instance): the segfaulting agent's episodes fail after Ray's
    one retry each, the agent that aborts once has its episode retried and run."""
    segfaults, aborts = "tests.crashing_agents:segfaults", "tests.crashing_agents:aborts_once"
    marker = tmp_path / "aborted"
    monkeypatch.setenv(crashing_agents.CRASHES, str(marker))  # the Ray workers inherit it
    agents = ["--agents", "ibvs", segfaults, aborts]
    code, summary = _study(tmp_path, "--seeds", "0", "1", *agents, "--ray")
    assert code == 1 and marker.exists() and summary["meta"]["failed_episodes"] == 2
    rows = {r["agent"]: r for r in summary["rows"]}
    assert rows["ibvs"]["failures"] == rows[aborts]["failures"] == []
    failures = rows[segfaults]["failures"]
    assert len(failures) == 2
    for failure in failures:
        assert failure.startswith("Ray worker died: WorkerCrashedError: ")
        assert failure.endswith("(the episode was retried once in a fresh worker)")
