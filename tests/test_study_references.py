"""The study's own references: ``compare_agents.py --reference`` and ``build_plan(references=)``."""

from __future__ import annotations

import json
from pathlib import Path

import jsonschema
import pytest

from agents.study.plan import build_plan, parse_reference
from tests.conftest import load_script

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = ROOT / "agents" / "study" / "summary.schema.json"
TRIANGLE = "triangle=110,70;210,70;160,170;110,70"
POINTS = [[110.0, 70.0], [210.0, 70.0], [160.0, 170.0], [110.0, 70.0]]


def test_references_parse_as_names_or_waypoints() -> None:
    assert parse_reference("sine") == ("sine", "sine")
    assert parse_reference(TRIANGLE) == ("triangle", POINTS)
    assert parse_reference("line=100,100;200,120;") == ("line", [[100.0, 100.0], [200.0, 120.0]])
    for bad, pattern in [
        ("spiral", "one of square, circle, sine or NAME="),
        ("circle=100,100;200,100", "NAME not a named"),  # would pass for the thesis's circle
        ("=100,100;200,100", "NAME="),
        ("tri=100,100;200", "x,y pairs"),
        ("tri=100,100", "at least 2"),
        ("tri=a,b;1,2", "not numbers"),
    ]:
        with pytest.raises(ValueError, match=pattern):
            parse_reference(bad)


def test_references_replace_the_trajectory_tables_references() -> None:
    refs = [parse_reference("circle"), parse_reference(TRIANGLE)]
    runs = build_plan(("pa10-trajectory", "micro-trajectory"), ("ibvs",), references=refs)
    pa10 = [
        (r.reference, r.key, r.env_kwargs["trajectory"])
        for r in runs
        if r.task == "pa10-trajectory"
    ]
    assert pa10 == [("circle", "circle", "circle"), ("triangle", "triangle", POINTS)]
    micro = {r.key for r in runs if r.task == "micro-trajectory"}
    assert micro == {(z, n) for z in (1.0, 4.0) for n in ("circle", "triangle")}
    assert "trajectory=triangle" in runs[1].label  # named, not the waypoints
    unchanged = build_plan(("pa10-trajectory",), ("ibvs",))
    assert [r.key for r in unchanged] == ["square", "circle", "sine"]
    near_edge = parse_reference("edge=10,100;200,100")
    with pytest.raises(ValueError, match=r"reference 'edge' on pa10-trajectory: trajectory:.*left"):
        build_plan(("pa10-trajectory",), ("ibvs",), references=[near_edge])
    with pytest.raises(ValueError, match="distinct"):
        build_plan(("pa10-trajectory",), ("ibvs",), references=[near_edge, near_edge])
    with pytest.raises(ValueError, match="none is chosen"):
        build_plan(("shape-align",), ("ibvs",), references=refs)


def test_a_named_reference_runs_from_the_command_line(tmp_path: Path) -> None:
    argv = ["--quick", "--workers", "1", "--tasks", "pa10-trajectory", "--agents", "ibvs"]
    code = load_script("compare_agents").main(
        [*argv, "--reference", TRIANGLE, "--out", str(tmp_path)]
    )
    assert code == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    jsonschema.validate(summary, json.loads(SCHEMA.read_text()))
    (row,) = summary["rows"]
    assert row["reference"] == "triangle" and row["env_kwargs"]["trajectory"] == POINTS
    assert row["per_seed"]["accuracy_px"][0] is not None
    assert "| triangle | ibvs |" in (tmp_path / "report.md").read_text()


@pytest.mark.parametrize(
    ("spec", "message"),
    [("tri=1,2;3", "x,y pairs"), ("tri=100,5;200,100", "top by 20 px")],
)
def test_bad_references_are_refused_before_anything_runs(
    spec: str, message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        load_script("compare_agents").main(["--reference", spec])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "error: reference 'tri'" in err and message in err


def test_the_figures_follow_the_references_the_plan_ran() -> None:
    from types import SimpleNamespace

    from agents.study.figures import _first, _references

    refs = [parse_reference("circle"), parse_reference(TRIANGLE)]
    runs = build_plan(("pa10-trajectory",), ("rls-gauss-newton",), references=refs)
    episode = SimpleNamespace(failed=None, seed=0)
    results = [(run, [episode]) for run in runs]
    assert _references(results, "pa10-trajectory") == ["circle", "triangle"]
    (picked,) = _first(
        results, task="pa10-trajectory", agent="rls-gauss-newton", reference="triangle"
    )
    assert picked[0].reference == "triangle"
