"""Plans generated from the plan schema, valid and broken: each is refused before any episode
runs, with a message naming the file and line, or runs to a written report."""

from __future__ import annotations

import contextlib
import copy
import importlib.util
import io
import json
import re
from pathlib import Path
from typing import Any

import jsonschema
import pytest
import tomli_w
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from agents.study.plan import SCHEMA

ROOT = Path(__file__).resolve().parents[1]
# repeats weigh the values (the generator samples an enum uniformly): mostly valid names
AGENTS = [*["ibvs", "rls-gauss-newton", "rls-gauss-newton-thesis"] * 6, "mine-rls", "pid"]
ENV_IDS = [
    *["uvs_gym/MicroPosition-v0", "uvs_gym/MicroTrajectory-v0", "uvs_gym/PA10ShapeAlign-v0"] * 3,
    "uvs_gym/Nowhere-v0",
]
TASKS = ["mine", "micro-position", "pa10-trajectory", "camera-bump", "speed", "robustness"]
# env kwargs every env takes; the table-specific ones come from vary and references, and a
# mutation adds unknown ones
KWARGS = {"noise_px": {"enum": [0.0, 1.0]}, "terminate_on_success": {"type": "boolean"}}


def _few(items: dict[str, Any], most: int = 2) -> dict[str, Any]:
    return {"type": "array", "minItems": 1, "maxItems": most, "items": items}


def _narrowed() -> dict[str, Any]:
    """The plan schema with every free string, number and list narrowed to a few values (some
    of them wrong: an unknown agent, env ID, package or env argument) so that a generated plan
    is small, quick to run and often valid."""
    schema = copy.deepcopy(SCHEMA)
    top, defs = schema["properties"], schema["$defs"]
    names = {"enum": ["a", "b", "c"]}
    agents = _few({"enum": AGENTS})
    top["name"] = top["description"] = names
    top["packages"] = {
        "type": "array",
        "maxItems": 1,
        "items": {"enum": ["json"] * 5 + ["nowhere_pkg"]},
    }
    top["agents"] = agents
    schema["required"] = ["run", "agents"]  # the study's agents take longer (a mutation drops it)
    top["agent"]["maxItems"] = 1
    top["run"]["maxItems"] = 2
    defs["seeds"] = {
        **defs["seeds"],
        "maxItems": 2,
        "items": {"enum": [0, 1, 2, 3] * 4 + [-1]},
    }
    defs["steps"] = {"enum": [1, 2, 3] * 4 + [0]}  # an enum's repeats weigh its values
    defs["kwargs"] = {"type": "object", "additionalProperties": False, "properties": KWARGS}
    defs["agent"]["properties"] = {
        "name": {"enum": ["mine-rls"] * 3 + ["ibvs"]},
        "factory": {"enum": ["rls-gauss-newton", "nowhere:make"]},
        "params": {
            "type": "object",
            "additionalProperties": False,
            "properties": {"forgetting": {"enum": [0.99, 2.0]}},
        },
    }
    defs["env"]["properties"]["env_id"] = {"enum": ENV_IDS}
    defs["env"]["required"] = ["env_id", "kind"]  # a mutation may drop it
    defs["condition"]["properties"].update(name=names, only_agents=agents)
    defs["vary"] = {
        "type": "object",
        "additionalProperties": False,
        "properties": {"zoom": _few({"enum": [1.0, 4.0]}), "noise_px": _few({"enum": [0.0]})},
    }
    waypoints = {"enum": [[[100.0, 100.0], [200.0, 150.0]], [[0.0, 0.0], [5.0, 5.0]]]}
    defs["reference"]["oneOf"] = [
        {"enum": ["circle", "square", "circle", "square", "triangle"]},
        {
            "type": "object",
            "additionalProperties": False,
            "required": ["name", "waypoints"],
            "properties": {
                "name": {"enum": ["tri", "tri2", "tri3"] * 3 + ["circle"]},
                "waypoints": waypoints,
            },
        },
    ]
    defs["references"]["maxItems"] = 2
    run = defs["run"]["properties"]
    run.update(task={"enum": TASKS}, env_id={"enum": ENV_IDS}, agents=agents, only_agents=agents)
    run["envs"]["maxItems"] = 2
    run["conditions"]["maxItems"] = 2
    run["thesis_key"] = {"enum": ["zoom", "reference"]}
    run["quick"]["properties"]["conditions"] = {"type": "array", "maxItems": 1, "items": names}
    return schema


def _mutated(draw: st.DrawFn, plan: dict[str, Any]) -> dict[str, Any]:
    """``plan`` with at most one mistake: a key added or dropped, or a value of another type."""
    nodes: list[tuple[dict[str, Any], str]] = []

    def walk(node: Any) -> None:
        items = (
            node.items()
            if isinstance(node, dict)
            else enumerate(node)
            if isinstance(node, list)
            else ()
        )
        for key, value in items:
            if isinstance(node, dict):
                nodes.append((node, key))
            walk(value)

    walk(plan)
    how = draw(st.sampled_from(["none"] * 6 + ["add", "drop", "retype"]))
    if how == "none" or not nodes:
        return plan
    node, key = draw(st.sampled_from(nodes))
    if how == "add":
        node[key + "_x"] = 1
    elif how == "drop":
        del node[key]
    else:
        node[key] = "x" if not isinstance(node[key], str) else 1
    return plan


def from_schema(schema: dict[str, Any], root: dict[str, Any]) -> st.SearchStrategy[Any]:
    """Documents shaped by the JSON Schema ``schema`` (the keywords the plan schema uses):
    required keys always, optional ones at random, one branch of a ``oneOf``. Not every
    document satisfies the schema (a branch's ``if``/``then`` is not followed): the validator
    says which do."""
    if "$ref" in schema:
        target = root["$defs"][schema["$ref"].removeprefix("#/$defs/")]
        return st.deferred(lambda: from_schema(target, root))
    if "enum" in schema:
        return st.sampled_from(schema["enum"])
    if "oneOf" in schema and "properties" not in schema:
        return st.one_of([from_schema(branch, root) for branch in schema["oneOf"]])
    kind = schema.get("type")
    if kind == "array":
        return st.lists(
            from_schema(schema.get("items", {"enum": [0]}), root),
            min_size=schema.get("minItems", 0),
            max_size=schema.get("maxItems", 3),
            unique_by=(lambda v: json.dumps(v)) if schema.get("uniqueItems") else None,
        )
    if kind == "object":
        return _object(schema, root)
    if kind == "integer":
        return st.integers(schema.get("minimum", -1), schema.get("maximum", 3))
    if kind == "boolean":
        return st.booleans()
    return st.sampled_from(["a", "b"])  # a string: the narrowed schema names its values


@st.composite
def _object(draw: st.DrawFn, schema: dict[str, Any], root: dict[str, Any]) -> dict[str, Any]:
    required = set(schema.get("required", ()))
    forbidden: set[str] = set()
    if "oneOf" in schema:
        branch = draw(st.sampled_from(schema["oneOf"]))
        required |= set(branch.get("required", ()))
        forbidden = set(branch.get("not", {}).get("required", ()))
    out = {}
    for key, sub in schema.get("properties", {}).items():
        if key not in forbidden and (key in required or draw(st.booleans())):
            out[key] = draw(from_schema(sub, root))
    return out


@st.composite
def plans(draw: st.DrawFn) -> dict[str, Any]:
    narrowed = _narrowed()
    return _mutated(draw, draw(from_schema(narrowed, narrowed)))


def _compare_agents() -> Any:
    spec = importlib.util.spec_from_file_location(
        "compare_agents", ROOT / "scripts" / "compare_agents.py"
    )
    assert spec and spec.loader
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


COMPARE = _compare_agents()
VALID = jsonschema.Draft202012Validator(SCHEMA)


@settings(
    max_examples=200,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(plan=plans())
def test_a_plan_is_refused_before_it_runs_or_runs_to_a_report(
    plan: dict[str, Any],
    tmp_path_factory: pytest.TempPathFactory,
) -> None:
    folder = tmp_path_factory.mktemp("plan")
    path = folder / "plan.toml"
    path.write_text(tomli_w.dumps(plan))
    argv = ["--plan", str(path), "--workers", "1", "--out", str(folder / "out")]
    stderr = io.StringIO()
    try:
        with contextlib.redirect_stderr(stderr):
            args = COMPARE.parse_args(argv)
    except SystemExit as exit:
        err = stderr.getvalue()
        event("refused by the schema" if not VALID.is_valid(plan) else "refused by a check")
        assert exit.code == 2 and "error: " in err, err
        assert not (folder / "out").exists()
        if not VALID.is_valid(plan):  # a layout error names its line and path
            assert re.search(rf"error: {re.escape(str(path))}:\d+: ", err), err
        return
    assert VALID.is_valid(plan), "a plan the schema refuses was accepted"
    event("ran")
    assert COMPARE.main(argv) == 0  # no episode failed
    assert (folder / "out" / "report.md").read_text().startswith("#")
    summary = json.loads((folder / "out" / "summary.json").read_text())
    assert len(summary["rows"]) == len(args.runs)
