"""Mutation testing of the modules that hold the thesis's maths and the study's numbers.

Runs mutmut (``[tool.mutmut]`` in pyproject.toml holds the settings shared by every module)
once per module, each in its own copy of the repository under ``build/mutation/<module>``,
with only that module mutated and only the tests that cover it selected (mutmut then runs
each mutant against the selected tests that call the mutated function). Prints the score
per module and writes ``build/mutation/report.json``; the survivors, with their diffs, go to
``build/mutation/survivors.txt``.

    python scripts/mutation.py                      # every module (about an hour on 2 cores)
    python scripts/mutation.py agents/ibvs.py       # one module
    python scripts/mutation.py --report             # the scores of the last run, no re-run
    python scripts/mutation.py --survivors          # only the survivors, on today's code and tests
    python scripts/mutation.py --jobs 2 uvs_gym/vision/   # two mutants at a time

Not part of CI (``make mutation``). See docs/testing.md for the last run's figures and the
equivalent mutants.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BUILD = ROOT / "build" / "mutation"

# module (a file, or a package's folder) -> the pytest arguments selecting the tests that cover
# it: the fast, focused ones (closed-loop episodes and the SB3 runs are left to the suite)
FAST_AGENTS = "not closed_loop and not evaluate_policy and not pa10_circle and not dropped"
MODULES: dict[str, list[str]] = {
    "uvs_gym/metrics.py": ["tests/test_metrics.py"],
    "agents/study/summary.py": ["tests/test_study_stats.py", "tests/test_study_summary.py"],
    "agents/study/stats.py": ["tests/test_study_stats.py"],
    "agents/flip.py": ["tests/test_flip.py"],
    "agents/latency.py": ["tests/test_latency_measure.py"],
    "agents/sb3/conditions.py": ["tests/test_sb3_inputs.py"],  # the learned side's inputs
    "agents/sb3/history.py": ["tests/test_sb3_inputs.py"],
    "agents/sb3/residual.py": ["tests/test_sb3_residual.py"],
    "agents/study/toml_lines.py": ["tests/test_toml_lines.py"],
    "agents/base.py": ["tests/test_agent_interface.py", "tests/test_vector_agents.py"],
    "agents/study/plan.py": [
        "tests/test_study_plugins.py",
        "tests/test_study_references.py",
        "tests/test_study_plan_equivalence.py",
        "tests/test_plan_fuzz.py",
    ],
    "uvs_gym/vision/recognition.py": [  # also inside uvs_gym/vision/: on its own, the faster run
        "tests/test_recognition.py",
        "tests/test_vision_invariants_extra.py",
    ],
    "agents/ibvs.py": ["tests/test_agents_control.py", "-k", f"ibvs and {FAST_AGENTS}"],
    "agents/estimators.py": ["tests/test_agents_estimators.py"],
    "uvs_gym/envs/base.py": [
        "tests/test_common.py",
        "tests/test_rollouts.py",
        "tests/test_views.py",
        "tests/test_micro.py::test_zoom_change_in_pixel_mode_keeps_tracking",  # the rescale
        "-k",
        "not record_writes",
    ],
    "agents/controllers.py": [
        "tests/test_agents_control.py",
        "tests/test_agents_speed.py",
        "tests/test_agents_thesis.py",
        "tests/test_agents_latency.py",
        "tests/test_agents_arguments.py",
        "-k",
        FAST_AGENTS,
    ],
    "uvs_gym/vision/": [
        "tests/test_vision.py",
        "tests/test_tracking.py",
        "tests/test_recognition.py",
        "tests/test_shape_align_6d.py::test_the_order_survives_homographies_and_turns_up_to_180_deg",
        "tests/test_shape_align_6d.py::test_the_mismatch_is_a_projective_invariant_and_bad_input_is_refused",
        "tests/test_overlay.py",
        "tests/test_vision_contour.py",
        "tests/test_vision_invariants_extra.py",
        "tests/test_vision_refine.py",
    ],
}
KILLED = {"killed", "caught by type check"}


def _slug(module: str) -> str:
    return module.strip("/").removesuffix(".py").replace("/", ".")


def _toml_value(v: Any) -> str:
    """A TOML value of the simple types the settings use (JSON's strings are TOML's)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return json.dumps(v)


def _write_config(workdir: Path, module: str) -> None:
    """The copy's pyproject.toml: pytest's settings, and mutmut's with this module's scope."""
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]
    mutmut = dict(project.get("mutmut", {}))
    mutmut["only_mutate"] = [module + "*" if module.endswith("/") else module]
    mutmut["pytest_add_cli_args_test_selection"] = MODULES[module]
    lines = ["[tool.mutmut]"] + [f"{k} = {_toml_value(v)}" for k, v in mutmut.items()]
    lines += ["", "[tool.pytest.ini_options]"]
    lines += [f"{k} = {_toml_value(v)}" for k, v in project["pytest"]["ini_options"].items()]
    (workdir / "pyproject.toml").write_text("\n".join(lines) + "\n")


def _copy_repo(workdir: Path, under: str = "") -> None:
    """The repository's files (tracked, and new ones not ignored) into ``workdir``: all of
    them into a fresh one, or only those ``under`` a folder."""
    if not under:
        shutil.rmtree(workdir, ignore_errors=True)
    listed = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard", *([under] if under else [])],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout.split()
    for name in listed:
        src = ROOT / name
        if src.is_file():
            dst = workdir / name
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)


def run_module(module: str, survivors: bool = False, jobs: int = 1) -> float:
    """Run mutmut on one module in its own copy; returns the wall time (s). ``survivors``:
    re-run only the last run's mutants that were not killed, with the tests as they are now
    (mutmut collects the new tests' coverage first). ``jobs``: mutants run at once."""
    workdir = BUILD / _slug(module)
    names: list[str] = []
    if survivors:
        names = [n for n, s in _statuses(module).items() if s not in KILLED]
        # the tests and the module as they are now: mutmut mutates a changed file again, and
        # forgets the results of the functions that changed (their mutants: "not checked")
        _copy_repo(workdir, "tests")
        _copy_repo(workdir, module)
        (workdir / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)  # tests changed
        if not names:
            return 0.0
    else:
        _copy_repo(workdir)
    _write_config(workdir, module)
    start = time.monotonic()
    _mutmut(module, workdir, names, jobs)
    if survivors:  # the mutants of the functions changed since the last run
        fresh = [n for n, s in _statuses(module).items() if s == "not checked"]
        if fresh:
            _mutmut(module, workdir, fresh, jobs)
    return time.monotonic() - start


def _mutmut(module: str, workdir: Path, names: list[str], jobs: int) -> None:
    """``mutmut run`` in ``workdir`` on ``names`` (all mutants if empty)."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env.setdefault("MUJOCO_GL", "egl")
    mutmut = Path(sys.executable).parent / "mutmut"
    print(f"== {module}: mutmut in {workdir} ({len(names) or 'all'} mutants)", flush=True)
    subprocess.run([str(mutmut), "run", "--max-children", str(jobs), *names], cwd=workdir, env=env)


def _statuses(module: str) -> dict[str, str]:
    """mutant name -> mutmut's status, from the copy's mutants/ folder."""
    from mutmut.stats import status_by_exit_code

    out: dict[str, str] = {}
    for meta in sorted((BUILD / _slug(module) / "mutants").rglob("*.py.meta")):
        codes = json.loads(meta.read_text())["exit_code_by_key"]
        out.update({name: status_by_exit_code[code] for name, code in codes.items()})
    return out


def _diff(module: str, name: str) -> str:
    mutmut = Path(sys.executable).parent / "mutmut"
    shown = subprocess.run(
        [str(mutmut), "show", name], cwd=BUILD / _slug(module), capture_output=True, text=True
    )
    return shown.stdout


def report(modules: list[str], seconds: dict[str, float]) -> dict[str, Any]:
    """Per module: mutants, killed, survivors, timeouts, no tests; the score killed / total."""
    rows: dict[str, Any] = {}
    survivors_text: list[str] = []
    for module in modules:
        status = _statuses(module)
        if not status:
            continue
        counts: dict[str, int] = {}
        for s in status.values():
            counts[s] = counts.get(s, 0) + 1
        killed = sum(counts.get(s, 0) for s in KILLED)
        alive = sorted(n for n, s in status.items() if s not in KILLED)
        rows[module] = {
            "mutants": len(status),
            "killed": killed,
            "score": killed / len(status),
            "counts": counts,
            "not_killed": {n: status[n] for n in alive},
            "seconds": seconds.get(module),
        }
        shown = [n for n in alive if status[n] != "not checked"]
        survivors_text += [f"## {n} ({status[n]})\n{_diff(module, n)}" for n in shown]
        score = 100 * killed / len(status)
        print(f"{module:24s} {killed:4d} / {len(status):4d} ({score:5.1f} %)  {counts}", flush=True)
    BUILD.mkdir(parents=True, exist_ok=True)
    (BUILD / "report.json").write_text(json.dumps(rows, indent=1) + "\n")
    (BUILD / "survivors.txt").write_text("\n".join(survivors_text))
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("modules", nargs="*", help=f"default: all of {list(MODULES)}")
    parser.add_argument("--report", action="store_true", help="only report the last run")
    parser.add_argument(
        "--survivors", action="store_true", help="re-run only the last run's survivors"
    )
    parser.add_argument("--jobs", type=int, default=1, help="mutants run at once (default 1)")
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, got {args.jobs}")
    modules = args.modules or list(MODULES)
    unknown = sorted(set(modules) - set(MODULES))
    if unknown:
        parser.error(f"unknown module(s) {unknown}; choose from {list(MODULES)}")
    seconds: dict[str, float] = {}
    if not args.report:
        for module in modules:
            seconds[module] = run_module(module, args.survivors, args.jobs)
            print(f"== {module}: {seconds[module]:.0f} s", flush=True)
    report(modules, seconds)


if __name__ == "__main__":
    main()
