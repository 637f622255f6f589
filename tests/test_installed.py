"""The installed package carries its tools: a wheel built from this tree, installed into a fresh
virtual environment outside the clone, runs ``uvs-compare`` and has the other console scripts.

The fresh environment gets the dependencies without reinstalling them (torch, MuJoCo, SB3 are
large and the machine may be offline): it is made with ``venv --without-pip``, the wheel is
installed into it by this interpreter's pip (``pip --python``, ``--no-deps``) while the
environment still holds nothing but the standard library, so pip sees no other uvs_gym; only
then a ``.pth`` line appends this environment's site-packages for the dependencies. A path line
in a ``.pth`` does not process the ``.pth`` files it points at, so the clone's editable install
there stays inert, and the wheel's copy comes first on ``sys.path`` (the test checks both).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import jsonschema
import pytest

ROOT = Path(__file__).resolve().parents[1]
SOURCES = ("pyproject.toml", "README.md", "LICENSE", "uvs_gym", "agents")
TOOLS = ("uvs-compare", "uvs-train", "uvs-record", "uvs-bench")
DATA = (  # package data the tools read
    "study/default_plan.toml",
    "study/plan.schema.json",
    "study/summary.schema.json",
    "hyperparams/sac.yml",
    "baselines/MicroPosition-v0_sac.zip",
    "baselines/MicroPosition-v0_sac_vecnormalize.pkl",
)


def _run(argv: list[str], cwd: Path, env: dict[str, str] | None = None) -> str:
    done = subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True, check=False)
    assert done.returncode == 0, f"{argv[:4]} exited {done.returncode}:\n{done.stderr[-3000:]}"
    return done.stdout


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A fresh virtual environment with the wheel of this working tree installed."""
    tmp = tmp_path_factory.mktemp("installed")
    source = tmp / "source"  # a copy: the build's egg-info and build/ stay out of the clone
    source.mkdir()
    for name in SOURCES:
        path = ROOT / name
        if path.is_dir():
            shutil.copytree(path, source / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(path, source / name)
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    _run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "--no-index", "-wdist", "./source"],
        tmp,
    )
    (wheel,) = (tmp / "dist").glob("uvs_gym-*.whl")
    env = tmp / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", str(env)], tmp)
    python = env / "bin" / "python"
    _run([*pip, "--python", str(python), "install", "--no-deps", "--no-index", str(wheel)], tmp)
    site = Path(
        _run(
            [str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], tmp
        ).strip()
    )
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}
    (site / "uvs_gym_dependencies.pth").write_text("".join(f"{p}\n" for p in sorted(ours)))
    return env


def _environ() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}


def test_the_wheel_installs_every_tool_and_imports_from_itself(venv: Path, tmp_path: Path) -> None:
    code = (
        "import agents, uvs_gym; from importlib.resources import files as f; "
        f"print(agents.__file__, uvs_gym.__file__, *(f('agents') / p for p in {DATA}))"
    )
    paths = [
        Path(p)
        for p in _run([str(venv / "bin" / "python"), "-c", code], tmp_path, _environ()).split()
    ]
    assert len(paths) == 2 + len(DATA)
    for path in paths:  # the wheel's copy, not the clone's
        assert path.is_file() and path.resolve().is_relative_to(venv.resolve()), path
    for tool in TOOLS:
        assert (venv / "bin" / tool).is_file(), f"{tool} is not installed"
    help_text = _run([str(venv / "bin" / "uvs-record"), "--help"], tmp_path, _environ())
    assert "--agent" in help_text


def test_uvs_compare_quick_from_the_installed_package(venv: Path, tmp_path: Path) -> None:
    out = tmp_path / "out"
    argv = [
        "--quick",
        "--tasks",
        "micro-position",
        "--agents",
        "rls-gauss-newton",
        "--workers",
        "1",
    ]
    stdout = _run(
        [str(venv / "bin" / "uvs-compare"), *argv, "--out", str(out)], tmp_path, _environ()
    )
    assert "Micropositioning" in stdout
    summary = json.loads((out / "summary.json").read_text())
    schema = json.loads((ROOT / "agents" / "study" / "summary.schema.json").read_text())
    jsonschema.validate(summary, schema)
    assert {(row["task"], row["agent"]) for row in summary["rows"]} == {
        ("micro-position", "rls-gauss-newton")
    }
    assert summary["meta"]["failed_episodes"] == 0
    assert summary["meta"]["versions"]["uvs_gym"] != "not installed"
    assert "rls-gauss-newton" in (out / "report.md").read_text()
