"""scripts/compare_agents.py --quick end to end: outputs, schema, numbers, bad input."""

from __future__ import annotations

import json
import re
from pathlib import Path

import jsonschema
import pytest

from tests.conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "agents" / "study" / "summary.schema.json"
PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path]:
    out = tmp_path_factory.mktemp("study")
    code = load_script("compare_agents").main(["--quick", "--workers", "1", "--out", str(out)])
    return code, out


def test_quick_study_writes_a_valid_summary(quick: tuple[int, Path]) -> None:
    code, out = quick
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


def test_report_and_figures_exist(quick: tuple[int, Path]) -> None:
    _, out = quick
    report = (out / "report.md").read_text()
    figures = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", report)
    assert len(figures) >= 7
    for name in figures:
        data = (out / name).read_bytes()
        assert data.startswith(PNG) and len(data) > 5000


def test_report_numbers_are_the_summary_numbers(quick: tuple[int, Path]) -> None:
    _, out = quick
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

    monkeypatch.setattr(GaussNewtonAgent, "_act", explode)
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
    from agents.study.plan import TASKS, build_plan

    def key(run: object) -> str:
        return repr((run.task, run.env_id, sorted(run.env_kwargs.items()), run.condition))  # type: ignore[attr-defined]

    runs = build_plan()
    rows = {key(r) for r in runs if "calibration_error" not in r.env_kwargs}
    assert rows == {key(r) for r in runs if r.agent == "sb3"}
    assert {r.task for r in runs if r.agent == "sb3"} == set(TASKS)
    assert shipped_env_ids() == list(uvs_gym.ENV_IDS)
