"""The shipped default plan gives the same runs as the study's code did before it became data.

``tests/data/study_plan_golden.json`` holds ``build_plan``'s runs for several argument
combinations, recorded from the hard-coded plan before the TOML replaced it. Regenerate it
only for a deliberate change of the default study:
``python -c "from tests.test_study_plan_equivalence import record; record()"``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from agents.study.plan import build_plan, parse_reference
from agents.study.thesis import thesis_entry

GOLDEN = Path(__file__).parent / "data" / "study_plan_golden.json"
FIELDS = (
    "task",
    "env_id",
    "env_kwargs",
    "agent",
    "kind",
    "condition",
    "key",
    "max_episode_steps",
    "agent_params",
    "reference",
)
TRIANGLE = "triangle=110,70;210,70;160,170;110,70"
CASES: dict[str, dict[str, Any]] = {
    "default": {},
    "quick": {"quick": True},
    "pixels": {"features": "pixels"},
    "quick pixels": {"features": "pixels", "quick": True},
    "tasks subset": {"tasks": ("micro-position", "zoom-change", "robustness")},
    "agents subset": {"agents": ("rls-optimal", "ibvs", "rls-gauss-newton")},
    "thesis variant asked": {"agents": ("rls-gauss-newton-thesis", "sb3")},
    "speed agents": {"tasks": ("speed", "shape-align"), "agents": ("rls-gauss-newton",)},
    "quick subsets": {"tasks": ("robustness", "speed"), "agents": ("ibvs", "sb3"), "quick": True},
    "references": {
        "tasks": ("pa10-trajectory", "micro-trajectory", "speed"),
        "references": ("circle", TRIANGLE),
    },
    "quick references": {"references": (TRIANGLE,), "quick": True},
    "recognition": {
        "tasks": ("recognition", "shape-align"),
        "agents": ("ibvs", "sb3", "rls-gauss-newton"),
        "features": "pixels",
    },
    "quick recognition": {"tasks": ("recognition",), "features": "pixels", "quick": True},
    "six dof": {"tasks": ("shape-align-6d", "micro-position"), "agents": ("rls-optimal", "ibvs")},
    "quick six dof": {"tasks": ("shape-align-6d",), "quick": True},
}


def _arguments(case: dict[str, Any]) -> dict[str, Any]:
    args = dict(case)
    if "references" in args:
        args["references"] = [parse_reference(spec) for spec in args["references"]]
    return args


def _record(run: Any) -> dict[str, Any]:
    """A run as JSON data (tuples become lists), with the thesis entry its key selects."""
    fields = {name: getattr(run, name) for name in FIELDS}
    fields["env_kwargs"] = [list(item) for item in run.env_kwargs.items()]  # keep the order
    fields["thesis"] = thesis_entry(run.task, run.agent, run.key)
    return json.loads(json.dumps(fields))


def record() -> None:
    """Write the golden runs of :data:`CASES` (see the module docstring)."""
    cases = []  # one run a line, for readable diffs
    for name, case in CASES.items():
        runs = ",\n".join(json.dumps(_record(r)) for r in build_plan(**_arguments(case)))
        cases.append(f"{json.dumps(name)}: [\n{runs}\n]")
    GOLDEN.write_text("{\n" + ",\n".join(cases) + "\n}\n")


@pytest.mark.parametrize("case", list(CASES))
def test_the_default_plan_gives_the_recorded_runs(case: str) -> None:
    golden = json.loads(GOLDEN.read_text())[case]
    runs = [_record(r) for r in build_plan(**_arguments(CASES[case]))]
    assert len(runs) == len(golden)
    for k, (run, expected) in enumerate(zip(runs, golden, strict=True)):
        assert run == expected, f"run {k} of case {case!r}"
