"""scripts/compare_agents.py --quick end to end: outputs, schema, numbers, bad input."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import jsonschema
import numpy as np
import pytest

from tests.conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "agents" / "study" / "summary.schema.json"
PNG = b"\x89PNG\r\n\x1a\n"


Panel = tuple[str, str, bool, int]  # (x label, y label, has a legend, lines and patches drawn)


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path, dict[str, list[Panel]]]:
    """The quick study's exit code, output folder and each figure's panels as drawn."""
    from agents.study import figures

    out = tmp_path_factory.mktemp("study")
    drawn: dict[str, list[Panel]] = {}
    save = figures._save

    def recording_save(fig: Any, out: Path, name: str, *rest: Any) -> None:
        drawn[name] = [
            (
                ax.get_xlabel(),
                ax.get_ylabel(),
                ax.get_legend() is not None,
                len(ax.lines + ax.patches),
            )
            for ax in fig.axes
        ]
        save(fig, out, name, *rest)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(figures, "_save", recording_save)
        code = load_script("compare_agents").main(["--quick", "--workers", "1", "--out", str(out)])
    return code, out, drawn


def test_quick_study_writes_a_valid_summary(quick: tuple[int, Path, Any]) -> None:
    code, out, _ = quick
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    jsonschema.validate(summary, json.loads(SCHEMA.read_text()))
    tasks = {row["task"] for row in summary["rows"]}
    assert tasks == {
        "shape-align",
        "pa10-trajectory",
        "micro-position",
        "micro-trajectory",
        "zoom-change",
        "camera-bump",
        "shape-align-6d",
        "robustness",
        "speed",
    }
    thesis = [row for row in summary["rows"] if row["thesis"]]
    assert {row["thesis"]["source"] for row in thesis} >= {
        "thesis Table 5.1",
        "thesis Table 5.3",
        "thesis Table 5.4",
        "thesis Table 5.5",
        "thesis Table 5.6",
    }
    assert summary["meta"]["failed_episodes"] == 0


def test_report_and_figures_exist(quick: tuple[int, Path, Any]) -> None:
    _, out, _ = quick
    report = (out / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(figures) >= 7
    for name in figures:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 5000


def test_report_numbers_are_the_summary_numbers(quick: tuple[int, Path, Any]) -> None:
    _, out, _ = quick
    report = (out / "report.md").read_text()
    rows = json.loads((out / "summary.json").read_text())["rows"]
    checked = 0
    for row in rows:
        if row["task"] == "micro-position" and row["accuracy_m"] is not None:
            assert f"| {row['accuracy_m'] * 1e6:.2f} |" in report
            if row["thesis"]:  # the thesis column beside ours, where the thesis has a value
                assert f"| {row['thesis']['accuracy']:.2f} |" in report
            checked += 1
        if row["task"] == "pa10-trajectory" and row["accuracy_px"] is not None:
            assert f"| {row['accuracy_px']:.2f} |" in report
            checked += 1
    assert checked >= 8


def test_bad_names_are_rejected_before_anything_runs(capsys: pytest.CaptureFixture[str]) -> None:
    script = load_script("compare_agents")
    for argv, word in ((["--agents", "pid"], "agent"), (["--tasks", "juggling"], "task")):
        with pytest.raises(SystemExit) as exit_info:
            script.main(argv)
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert f"unknown {word}" in err and ("rls-gauss-newton" in err or "shape-align" in err)


def test_a_failing_agent_is_reported_and_sets_the_exit_code(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from agents.controllers import GaussNewtonAgent

    def explode(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        raise RuntimeError("boom")

    monkeypatch.setattr(GaussNewtonAgent, "compute_action", explode)
    code = load_script("compare_agents").main(
        [
            "--quick",
            "--workers",
            "1",
            "--tasks",
            "micro-position",
            "--agents",
            "rls-gauss-newton",
            "ibvs",
            "--out",
            str(tmp_path),
        ]
    )
    assert code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    failed = [row for row in summary["rows"] if row["failures"]]
    assert failed and all(row["agent"] == "rls-gauss-newton" for row in failed)
    assert "boom" in failed[0]["failures"][0]
    assert any(row["agent"] == "ibvs" and row["success_rate"] == 1.0 for row in summary["rows"])
    assert "boom" in (tmp_path / "report.md").read_text()


def test_the_learned_baseline_runs_in_every_row_of_the_study() -> None:
    """sb3 is in every (task, env kwargs, condition) row but those that perturb the
    calibration only IBVS reads; a model is shipped for every registered ID."""
    import uvs_gym
    from agents.sb3 import shipped_env_ids
    from agents.study.plan import build_plan, default_tasks

    def key(run: object) -> str:
        return repr((run.task, run.env_id, sorted(run.env_kwargs.items()), run.condition))  # type: ignore[attr-defined]

    runs = build_plan()
    rows = {key(r) for r in runs if "calibration_error" not in r.env_kwargs}
    assert rows == {key(r) for r in runs if r.agent == "sb3"}
    assert {r.task for r in runs if r.agent == "sb3"} == set(default_tasks("model"))
    assert shipped_env_ids() == list(uvs_gym.ENV_IDS)


def test_every_figure_labels_its_axes_and_names_agents_and_seeds(
    quick: tuple[int, Path, dict[str, list[Panel]]],
) -> None:
    _, out, drawn = quick
    assert {"shape_align.png", "micro_steps.png", "ellipses.png", "jacobian_error.png"} <= set(
        drawn
    )
    assert {"speed.png", "camera_bump.png"} <= set(drawn)
    for name, panels in drawn.items():
        for xlabel, ylabel, legend, artists in panels:
            assert "(" in xlabel and "(" in ylabel, (name, xlabel, ylabel)  # with units
            assert legend or artists <= 1, (name, xlabel, ylabel)  # overlays are legended
    report = (out / "report.md").read_text()
    captions = re.findall(r"^### (.+)$", report, flags=re.MULTILINE)
    assert len(captions) == len(drawn)
    for caption in captions:
        assert re.search(r"; agents? [a-z0-9-]+(, [a-z0-9-]+)*; seeds? 0$", caption), caption
    assert re.search(r"### PA10 circle: accuracy against target speed; agents [^;]*sb3", report)


def test_the_header_states_quick_mode_features_and_noise(
    quick: tuple[int, Path, Any],
) -> None:
    from agents.study.report import markdown

    _, out, _ = quick
    report = (out / "report.md").read_text()
    assert report.startswith("# uvs_gym agent comparison (quick run)\n")
    assert "**Quick run** (`--quick`, seeds [0])" in report
    assert "model features" in report and "noise of std 0.2 px" in report
    meta = {"features": "pixels", "noise_px": None, "latency_frames": 3, "seeds": [1, 2]}
    pixels = markdown([], {**meta, "quick": False}, [])
    assert "quick" not in pixels.lower()
    assert "pixel features" in pixels and "no noise is added" in pixels and " px (" not in pixels
    assert "latency 3 frame(s)" in pixels and "Seeds: [1, 2]" in pixels


def test_json_outputs_are_strict(quick: tuple[int, Path, Any]) -> None:
    from agents.jsonio import dumps

    data = {"a": math.nan, "b": [math.inf, -math.inf, 1.5], "c": np.float32("nan"), 2: (np.inf,)}
    data["d"] = np.array([1.0, np.nan])
    text = dumps(data)
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text) == {"a": None, "b": [None, None, 1.5], "c": None, "2": [None]} | {
        "d": [1.0, None]
    }

    def refuse(token: str) -> None:
        raise AssertionError(f"non-strict JSON token {token}")

    _, out, _ = quick
    for path in out.glob("*.json"):
        json.loads(path.read_text(), parse_constant=refuse)


def _refused(argv: list[str], capsys: pytest.CaptureFixture[str], tmp_path: Path) -> str:
    """The message the main job exits 2 with, before anything is written."""
    with pytest.raises(SystemExit) as exit_info:
        load_script("compare_agents").main([*argv, "--out", str(tmp_path / "out")])
    assert exit_info.value.code == 2
    assert not (tmp_path / "out").exists()
    return capsys.readouterr().err


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seeds", "-1"], "error: seeds must be >= 0 (Gymnasium's seeds are), got [-1]"),
        (["--seeds", "0", "3", "0"], "error: seeds must be distinct, got [0, 3, 0]"),
        (
            ["--tasks", "speed", "shape-align", "--agents", "ibvs"],
            "no agent of ['ibvs'] runs task(s) ['speed']; speed runs rls-gauss-newton, sb3",
        ),
    ],
)
def test_bad_plans_are_refused_before_anything_runs(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    assert message in _refused(["--quick", *argv], capsys, tmp_path)


def test_a_run_that_cannot_start_is_refused_before_anything_runs(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import agents.study.execute as execute

    real = execute.make

    def make(name: str, env: Any, **params: Any) -> Any:
        if name == "ibvs":
            raise ValueError("no calibration for this env")
        return real(name, env, **params)

    monkeypatch.setattr(execute, "make", make)
    argv = ["--quick", "--tasks", "micro-position", "--agents", "ibvs", "rls-optimal"]
    err = _refused(argv, capsys, tmp_path)
    assert "these runs cannot start" in err
    assert "micro-position [features=model, terminate_on_success=False, zoom=1.0] ibvs" in err
    assert "ValueError: no calibration for this env" in err and "rls-optimal" not in err


def test_the_command_line_exits_non_zero_with_the_message() -> None:
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "compare_agents.py"), "--seeds", "-2"],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=120,
        check=False,
    )
    assert done.returncode == 2
    assert "seeds must be >= 0" in done.stderr and "episodes" not in done.stdout


def test_a_runs_own_agents_list_is_kept_unless_agents_are_named() -> None:
    script = load_script("compare_agents")
    default = script.parse_args(["--tasks", "shape-align-6d", "shape-align"])
    six = {r.agent for r in default.runs if r.task == "shape-align-6d"}
    planar = {r.agent for r in default.runs if r.task == "shape-align"}
    assert "screw-gauss-newton" in six and "screw-gauss-newton" not in planar
    assert "screw-gauss-newton" in default.agents  # the summary lists every agent that ran
    named = script.parse_args(["--tasks", "shape-align-6d", "--agents", "ibvs"])
    assert {r.agent for r in named.runs} == {"ibvs"} and named.agents == ["ibvs"]
