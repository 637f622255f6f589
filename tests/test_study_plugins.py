"""Agents and experiments from outside the project: ``agents.register``, the ``uvs_gym.agents``
entry points, ``module:callable`` names, plan files (``compare_agents.py --plan``), their
checks, and a third-party env ID in a plan."""

from __future__ import annotations

import hashlib
import json
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import jsonschema
import numpy as np
import pytest

import agents
from agents import factory
from agents.base import Agent
from agents.ibvs import IBVSAgent
from agents.study.plan import PlanError, Selection, expand, load_plan
from tests.conftest import load_script
from tests.test_compare_agents import _refused

ROOT = Path(__file__).resolve().parents[1]
SCHEMA = json.loads((ROOT / "agents" / "study" / "summary.schema.json").read_text())
HERE = "tests.test_study_plugins"


def make_ibvs(env: Any, **params: Any) -> Agent:
    """A user's factory: IBVS under another name."""
    return agents.make("ibvs", env, **params)


class Lazy(Agent):
    """A user's agent whose action has the wrong length (``bad="shape"``) or whose first step
    raises (``bad="raise"``)."""

    def __init__(self, bad: str) -> None:
        super().__init__(None)
        self.bad = bad

    def new_state(self, obs: Any, info: Any) -> Any:
        return None

    def compute_action(self, state: Any, obs: Any, info: Any) -> Any:
        if self.bad == "raise":
            raise RuntimeError("not today")
        return np.zeros(obs["observation"].size + 1)


def make_wrong_shape(env: Any) -> Agent:
    return Lazy("shape")


def make_raising(env: Any) -> Agent:
    return Lazy("raise")


def make_not_an_agent(env: Any) -> object:
    return object()


@pytest.fixture
def registry() -> Iterator[dict[str, Any]]:
    """The registered agents, restored after the test."""
    saved = dict(factory._REGISTERED)
    yield factory._REGISTERED
    factory._REGISTERED.clear()
    factory._REGISTERED.update(saved)


@pytest.fixture(scope="module")
def micro() -> Iterator[gym.Env[Any, Any]]:
    env = gym.make("uvs_gym/MicroPosition-v0", zoom=1.0)
    yield env
    env.close()


def test_register_adds_a_name_make_builds(registry: dict[str, Any], micro: Any) -> None:
    agents.register("my-ibvs", make_ibvs)
    agent = agents.make("my-ibvs", micro, gain=0.5)
    assert isinstance(agent, IBVSAgent) and float(agent.gain) == 0.5
    assert "my-ibvs" in agents.agent_names() and "my-ibvs" not in agents.AGENT_NAMES
    with pytest.warns(UserWarning, match="'my-ibvs' was registered already"):
        agents.register("my-ibvs", make_wrong_shape)
    with pytest.raises(ValueError, match="'ibvs' is built in"):
        agents.register("ibvs", make_ibvs)
    with pytest.raises(ValueError, match="without ':'"):
        agents.register("a:b", make_ibvs)
    with pytest.raises(TypeError, match="must be callable"):
        agents.register("x", "make_ibvs")  # type: ignore[arg-type]


def test_an_installed_entry_point_adds_a_name(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, micro: Any
) -> None:
    """A distribution on sys.path whose entry_points.txt has the group uvs_gym.agents."""
    info = tmp_path / "acme_servo-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: acme-servo\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(
        f"[uvs_gym.agents]\nacme-ibvs = {HERE}:make_ibvs\nacme-broken = {HERE}:nothing_here\n"
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    assert {"acme-ibvs", "acme-broken"} <= set(agents.agent_names())
    assert isinstance(agents.make("acme-ibvs", micro), IBVSAgent)
    with pytest.raises(ValueError, match=r"agent 'acme-broken': entry point .* does not load"):
        agents.make("acme-broken", micro)


def test_module_callable_names_import_their_factory(micro: Any) -> None:
    assert isinstance(agents.make(f"{HERE}:make_ibvs", micro), IBVSAgent)
    for name, message in [
        ("tests.no_such_module:make", "cannot import 'tests.no_such_module'"),
        (f"{HERE}:no_such_factory", "has no 'no_such_factory'"),
        (f"{HERE}:HERE", "is not callable"),
        ("pid", "unknown agent 'pid'"),
    ]:
        with pytest.raises(ValueError, match=message):
            agents.make(name, micro)
    with pytest.raises(ValueError, match=r"not an agents\.base\.Agent"):
        agents.make(f"{HERE}:make_not_an_agent", micro)


def test_check_agent_takes_a_first_step(micro: Any) -> None:
    agents.check_agent("ibvs", agents.make("ibvs", micro), micro)
    with pytest.raises(ValueError, match=r"agent 'w': act returned an array of shape \(3,\)"):
        agents.check_agent("w", Lazy("shape"), micro)
    with pytest.raises(ValueError, match="agent 'r': its first step failed: RuntimeError"):
        agents.check_agent("r", Lazy("raise"), micro)
    with pytest.raises(ValueError, match=r"agent 'o' is a object, not an agents\.base\.Agent"):
        agents.check_agent("o", object(), micro)


@pytest.mark.parametrize(
    ("agent", "message"),
    [
        (f"{HERE}:make_wrong_shape", "act returned an array of shape (3,)"),
        (f"{HERE}:make_raising", "its first step failed: RuntimeError: not today"),
        (f"{HERE}:make_not_an_agent", "its factory returned a object, not an agents.base.Agent"),
        (f"{HERE}:missing", f"agent '{HERE}:missing': '{HERE}' has no 'missing'"),
        ("tests.nowhere:make", "agent 'tests.nowhere:make': cannot import 'tests.nowhere'"),
    ],
)
def test_a_bad_agent_is_refused_by_name_before_anything_runs(
    agent: str, message: str, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    argv = ["--quick", "--tasks", "micro-position", "--agents", "ibvs", agent]
    err = _refused(argv, capsys, tmp_path)
    assert message in err and agent in err


def test_a_module_callable_agent_runs_beside_the_baselines(tmp_path: Path) -> None:
    spec = f"{HERE}:make_ibvs"
    argv = ["--quick", "--workers", "1", "--tasks", "micro-position", "--agents", "ibvs", spec]
    assert load_script("compare_agents").main([*argv, "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    mine = {(r["agent"], r["env_kwargs"]["zoom"]): r for r in rows}
    for zoom in (1.0, 4.0):  # the same agent under two names: the same numbers
        same = mine[(spec, zoom)], mine[("ibvs", zoom)]
        assert same[0]["per_seed"] == same[1]["per_seed"]
    report = (tmp_path / "report.md").read_text()
    assert f"| 1X | {spec} |" in report and f"| 4X | {spec} |" in report
    steps = "### Micropositioning step responses and control signals (Figs. 5.17-5.18)"
    assert f"{steps}; agents ibvs, {spec}; seed 0" in report  # the figure draws it too


def test_agents_registered_in_code_reach_the_pool_workers(
    registry: dict[str, Any], tmp_path: Path
) -> None:
    """The pool's workers start fresh from a fork server: they receive the agents registered
    in this process; a factory that cannot reach them is refused, named, before any runs."""
    agents.register("my-ibvs", make_ibvs)
    argv = ["--quick", "--workers", "2", "--tasks", "micro-position", "--agents", "my-ibvs"]
    assert load_script("compare_agents").main([*argv, "--out", str(tmp_path)]) == 0
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    assert {r["agent"] for r in rows} == {"my-ibvs"} and len(rows) == 2
    assert all(r["success_rate"] == 1.0 for r in rows)
    agents.register("my-lambda", lambda env, **params: make_ibvs(env, **params))
    with pytest.raises(ValueError, match="agent 'my-lambda' was registered with a factory"):
        load_script("compare_agents").main([*argv[:-1], "my-lambda", "--out", str(tmp_path)])


def _plan(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "plan.toml"
    path.write_text(textwrap.dedent(text).lstrip())
    return path


GOOD = """
name = "mine"
agents = ["ibvs"]

[[run]]
task = "step"
env_id = "uvs_gym/MicroPosition-v0"
kind = "position"
conditions = [{ name = "noise 1 px", env_kwargs = { noise_px = 1.0 } }]
"""


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            'name = "mine"',
            'nmae = "mine"',
            "plan.toml:1: nmae: unknown key 'nmae'; valid: ['agent'",
        ),
        ('kind = "position"', 'knid = "position"', "plan.toml:7: run[0].knid: unknown key 'knid'"),
        ('kind = "position"', 'kind = "pose"', "plan.toml:7: run[0].kind: 'pose' is not one of"),
        (
            "MicroPosition-v0",
            "MicroPose-v0",
            "plan.toml:6: run[0].env_id: env ID 'uvs_gym/MicroPose",
        ),
        ('["ibvs"]', '["ibvs", "pid"]', "plan.toml:2: agents[1]: unknown agent 'pid'"),
        (
            'kind = "position"',
            'kind = "position"\nagents = ["pdi"]',
            ":8: run[0].agents[0]: unknown agent 'pdi'",
        ),
        (
            'kind = "position"',
            'kind = "position"\nquick = { conditions = ["noise 2 px"] }',
            "plan.toml:8: run[0].quick.conditions[0]: unknown condition 'noise 2 px'; valid: "
            "['noise 1 px']",
        ),
        (
            "noise_px = 1.0 } }",
            'noise_px = 1.0 }, agents = ["ibvs"] }',
            "plan.toml:8: run[0].conditions[0].agents: unknown key 'agents'",
        ),
        ('name = "mine"', "name = mine", "plan.toml: not valid TOML: Invalid value (at line 1"),
        (
            'name = "mine"',
            'packages = ["nowhere_pkg"]',
            "plan.toml:1: packages[0]: package 'nowhere_pkg'",
        ),
        (
            'task = "step"',
            'task = "step"\nmax_episode_steps = 0',
            ":6: run[0].max_episode_steps: 0 is less than the minimum of 1",
        ),
        # these four broke the hand-written checker: an IndexError, a doubled brace, a message
        # about None for an empty file, and a report crashing after every episode had run
        ('name = "mine"', 'agent = ["ibvs"]', "plan.toml:1: agent[0]: 'ibvs' is not of type"),
        (
            'kind = "position"',
            'kind = "trajectory"\nreferences = ["triangle"]',
            "plan.toml:8: run[0].references[0]: a reference is one of square, circle, sine, or "
            "{ name = ..., waypoints = [[x, y], ...] } in px",
        ),
        (GOOD, "", "plan.toml:1: 'run' is a required property"),
        (
            'task = "step"',
            'task = "micro-position"',
            "plan.toml:4: run[0]: task 'micro-position' is the study's table 'Micropositioning, "
            "50 px steps (thesis Tables 5.3 and 5.4)', whose rows are position episodes that set "
            "['zoom'] (got kind 'position', missing ['zoom'])",
        ),
        ('kind = "position"', "", "plan.toml:4: run[0]: a run gives env_id and kind, or envs"),
        (
            'env_id = "uvs_gym/MicroPosition-v0"',
            'env_id = "uvs_gym/MicroPosition-v0"\nenvs = [{ env_id = "uvs_gym/MicroPosition-v0" }]',
            "plan.toml:4: run[0]: a run gives env_id and kind, or envs",
        ),
    ],
)
def test_a_bad_plan_is_refused_naming_the_line(
    old: str, new: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert old in GOOD
    path = _plan(tmp_path, GOOD.replace(old, new))
    with pytest.raises(PlanError) as error:
        expand(load_plan(path))
    assert str(error.value).startswith(str(path)) and message in str(error.value)
    assert message in _refused(["--plan", str(path)], capsys, tmp_path)


def test_a_plans_own_agents_are_factories_with_parameters(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from agents.study.execute import cannot_run

    own = """
    [[agent]]
    name = "rls-slow"
    factory = "rls-gauss-newton"
    params = { forgetting = 0.99 }
    """
    text = GOOD.replace('["ibvs"]', '["ibvs", "rls-slow"]').replace(
        "\n\n[[run]]", own + "\n[[run]]"
    )
    runs = expand(load_plan(_plan(tmp_path, text)))
    assert [(r.agent, r.builds, r.agent_params) for r in runs] == [
        ("ibvs", "ibvs", {}),
        ("rls-slow", "rls-gauss-newton", {"forgetting": 0.99}),
    ]
    assert cannot_run(runs) == []
    bad = _plan(tmp_path, text.replace("forgetting", "forgeting"))
    err = _refused(["--plan", str(bad)], capsys, tmp_path)
    assert (
        "rls-slow (noise 1 px): ValueError: agent 'rls-gauss-newton' got unknown parameter" in err
    )
    again = _plan(tmp_path, text.replace('name = "rls-slow"', 'name = "ibvs"'))
    with pytest.raises(
        PlanError, match=r"plan.toml:4: agent\[0\]\.name: agent 'ibvs' is defined already"
    ):
        load_plan(again)


def test_optional_and_pixel_only_runs_are_left_out_of_the_default_tasks(tmp_path: Path) -> None:
    more = """
    [[run]]
    task = "extra"
    env_id = "uvs_gym/MicroPosition-v0"
    kind = "position"
    optional = true

    [[run]]
    task = "vision"
    env_id = "uvs_gym/MicroPosition-v0"
    kind = "position"
    env_kwargs = { features = "model" }
    pixels_only = true
    """
    plan = load_plan(_plan(tmp_path, GOOD + textwrap.dedent(more)))
    assert plan.tasks == ("step", "extra", "vision")
    assert plan.default_tasks() == ("step",)
    assert plan.default_tasks("pixels") == ("step", "vision")
    assert [r.task for r in expand(plan, Selection(features="pixels"))] == ["step", "vision"]
    assert [r.task for r in expand(plan, Selection(["extra"]))] == ["extra"]
    with pytest.raises(ValueError, match=r"\['vision'\] measure the vision pipeline"):
        expand(plan, Selection(["vision"]))


def test_a_run_of_a_plan_that_cannot_start_names_its_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _plan(tmp_path, GOOD.replace("noise_px = 1.0", "noise = 1.0"))  # not an env kwarg
    err = _refused(["--plan", str(path)], capsys, tmp_path)
    assert f"{path}:4: step [noise=1.0] ibvs (noise 1 px): ValueError" in err
    assert "unknown argument(s) ['noise']" in err


class AcmeServoEnv(gym.Wrapper[Any, Any, Any, Any]):
    """A third-party env: another package's ID around one of ours."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(gym.make("uvs_gym/MicroPosition-v0", **kwargs).unwrapped)


@pytest.fixture
def acme_id() -> Iterator[str]:
    env_id = "acme/StageServo-v0"
    gym.register(env_id, entry_point=f"{HERE}:AcmeServoEnv", max_episode_steps=60)
    yield env_id
    del gym.registry[env_id]


def test_a_plan_runs_a_third_party_env_id_beside_the_baselines(
    acme_id: str, tmp_path: Path
) -> None:
    text = GOOD.replace("uvs_gym/MicroPosition-v0", acme_id).replace(
        '["ibvs"]', '["ibvs", "rls-optimal"]'
    )
    text += 'vary = { zoom = [1.0, 4.0] }\nquick = { conditions = ["noise 1 px"] }\n'
    path = _plan(tmp_path, text)
    argv = ["--plan", str(path), "--quick", "--workers", "1", "--out", str(tmp_path / "out")]
    assert load_script("compare_agents").main(argv) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    jsonschema.validate(summary, SCHEMA)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    assert summary["meta"]["plan"] == {"name": "mine", "path": str(path), "sha256": digest}
    rows = summary["rows"]
    assert [(r["env_id"], r["env_kwargs"]["zoom"], r["agent"]) for r in rows] == [
        (acme_id, z, a) for z in (1.0, 4.0) for a in ("ibvs", "rls-optimal")
    ]
    assert {r["plan"] for r in rows} == {digest}
    report = (tmp_path / "out" / "report.md").read_text()
    assert f"Plan: mine (`{path}`, SHA-256 {digest[:12]})" in report
    assert f"| {acme_id} | zoom=4.0 | noise 1 px | rls-optimal |" in report


def test_rows_of_different_plans_are_not_reported_together() -> None:
    from agents.study.report import tables

    row = {"task": "t", "plan": "a" * 64}
    with pytest.raises(ValueError, match="2 different plans"):
        tables([row, {**row, "plan": "b" * 64}])


def test_the_default_plan_is_package_data() -> None:
    """pip install (editable or not) ships agents/study/*.toml: the default plan file."""
    import fnmatch
    import tomllib

    setup = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    globs = setup["package-data"]["agents"]
    assert any(fnmatch.fnmatch("study/default_plan.toml", g) for g in globs)
    plan = load_plan()
    assert plan.name == "default" and plan.path == "agents/study/default_plan.toml"
    assert plan.agents == agents.STUDY_AGENTS


EXAMPLES = ROOT / "docs" / "examples"


@pytest.fixture
def examples(registry: dict[str, Any], monkeypatch: pytest.MonkeyPatch) -> Iterator[None]:
    """docs/examples on sys.path; its agent module (which registers "pbvs" when imported)
    imported afresh, and forgotten after the test."""
    monkeypatch.syspath_prepend(str(EXAMPLES))
    sys.modules.pop("pbvs_agent", None)
    yield
    sys.modules.pop("pbvs_agent", None)


@pytest.mark.usefixtures("examples")
def test_the_worked_example_gives_the_tables_of_its_guide(tmp_path: Path) -> None:
    """docs/extending.md end to end: its agent (a file outside the package) and its plan,
    run as the guide says; the guide shows the tables the run prints."""
    out = tmp_path / "out"
    plan = EXAMPLES / "pbvs_plan.toml"
    argv = ["--plan", str(plan), "--workers", "1", "--out", str(out)]
    assert load_script("compare_agents").main(argv) == 0
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert {(r["task"], r["agent"]) for r in rows} == {
        (task, agent)
        for task in ("pa10-trajectory", "fast-triangle")
        for agent in ("pbvs", "rls-gauss-newton", "ibvs")
    }
    assert all(not r["failures"] for r in rows)
    guide = (ROOT / "docs" / "extending.md").read_text()
    from agents.study.report import tables

    for title, table in tables(rows):
        assert f"{title}\n{table}\n" in guide, title
    report = (out / "report.md").read_text()
    assert "a plan's conditions vary" in report and "robustness table" not in report
    caption = "### pa10-trajectory: trajectories and tracking error, pbvs; agent pbvs; seed 0"
    assert caption in report
    assert (out / "pa10_trajectory_pbvs.png").read_bytes().startswith(b"\x89PNG")


def test_an_episode_imports_its_plans_packages_where_it_runs(
    registry: dict[str, Any], examples: None
) -> None:
    """A Ray worker has imported nothing of the plan: the episode imports its packages, which
    register the agent."""
    from agents.study.execute import run_job

    plan = load_plan(EXAMPLES / "pbvs_plan.toml")
    (run,) = [
        r
        for r in expand(plan, Selection(quick=True))
        if r.agent == "pbvs" and r.task == "fast-triangle"
    ]
    assert run.packages == ("pbvs_agent",)
    registry.clear()  # as in a fresh worker
    del sys.modules["pbvs_agent"]
    _, episode = run_job((0, run, 0))
    assert episode.failed is None and episode.truncated


@pytest.mark.usefixtures("examples")
def test_the_command_line_filters_and_overrides_a_plan(tmp_path: Path) -> None:
    plan = EXAMPLES / "pbvs_plan.toml"
    argv = ["--plan", str(plan), "--tasks", "fast-triangle", "--agents", "ibvs", "pbvs"]
    argv += ["--seeds", "3", "--quick", "--workers", "1", "--out", str(tmp_path)]
    assert load_script("compare_agents").main(argv) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert [(r["task"], r["condition"], r["agent"], r["seeds"]) for r in summary["rows"]] == [
        ("fast-triangle", "noise 1 px", "ibvs", [3]),
        ("fast-triangle", "noise 1 px", "pbvs", [3]),
    ]
    assert summary["meta"]["tasks"] == ["fast-triangle"] and summary["meta"]["seeds"] == [3]
