"""Which episodes the comparison study runs: a plan file (TOML), validated, then expanded.

A plan lists runs of (env ID, env kwargs, episode kind, agents, named conditions as env kwarg
overrides, episode length, thesis key). :func:`load_plan` validates a file in two passes, each
error a :class:`PlanError` that names the line and the value's path
(``plan.toml:12: run[4].conditions[0]: ...``), and builds a frozen :class:`Plan`:

1. its layout, against the JSON Schema ``plan.schema.json`` shipped beside it;
2. what a layout cannot say: packages that import, registered env IDs, known agents, distinct
   names, quick values that exist.

:func:`expand` turns a plan and a :class:`Selection` (the command line's tasks, agents,
features, ``--quick``, references and seeds) into :class:`Run` rows, after checking the
selection against the plan and each row of the study's own tables against what its table reads
(``agents.study.tables``). The default study is the shipped ``default_plan.toml``, read the
same way. docs/extending.md describes every key.
"""

from __future__ import annotations

import hashlib
import importlib
import itertools
import json
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym
import jsonschema

import uvs_gym  # noqa: F401 (registers the ids)
from agents.factory import (
    AGENT_NAMES,
    STUDY_AGENTS,
    THESIS_VARIANTS,
    agent_names,
    factory_of,
    is_factory_spec,
)
from agents.study.tables import TABLES, StudyTable
from agents.study.toml_lines import dotted, line_of, value_lines

PATHS = ("square", "circle", "sine")  # the envs' named references
KINDS = ("align", "position", "trajectory")
DEFAULT_PLAN = "default_plan.toml"  # in this package
SCHEMA = json.loads(resources.files(__package__).joinpath("plan.schema.json").read_text("utf-8"))
# (name, the envs' ``trajectory``): a named reference, or waypoints in px
Reference = tuple[str, str | list[list[float]]]
Where = tuple[str | int, ...]  # a value's path in the plan document


@dataclass
class Run:
    """One (task, env kwargs, agent, condition) row of the study, run over the seeds."""

    task: str
    env_id: str
    env_kwargs: dict[str, Any]
    agent: str
    kind: str  # "align" | "position" | "trajectory"
    condition: str = "default"
    key: Any = None  # the thesis lookup key: trajectory name, zoom, (zoom, trajectory)
    max_episode_steps: int | None = None
    agent_params: dict[str, Any] = field(default_factory=dict)
    reference: str | None = None  # the name of the reference of a trajectory-table run
    factory: str | None = None  # what ``agents.make`` builds, when not ``agent`` itself
    origin: str | None = None  # "file:line" of the plan's [[run]] table
    plan: str | None = None  # the plan file's SHA-256
    packages: tuple[str, ...] = ()  # the plan's packages, imported where the episode runs

    @property
    def label(self) -> str:
        named = {"trajectory": self.reference} if self.reference else {}  # not the waypoints
        args = ", ".join(f"{k}={v}" for k, v in {**self.env_kwargs, **named}.items())
        return f"{self.task} [{args}] {self.agent} ({self.condition})"

    @property
    def builds(self) -> str:
        """The name ``agents.make`` takes for this run's agent."""
        return self.factory or self.agent


class PlanError(ValueError):
    """A mistake in a plan file; the message starts with ``file:line:``."""


@dataclass(frozen=True)
class EnvSpec:
    env_id: str
    kind: str
    env_kwargs: Mapping[str, Any]
    max_episode_steps: int | None


@dataclass(frozen=True)
class Condition:
    """Named env kwarg overrides; ``only_agents``: the agents it runs (None: all)."""

    name: str
    env_kwargs: Mapping[str, Any]
    only_agents: tuple[str, ...] | None = None


@dataclass(frozen=True)
class Quick:
    """What ``--quick`` changes in a run (None: nothing)."""

    max_episode_steps: int | None = None
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    references: tuple[Reference, ...] | None = None
    conditions: tuple[str, ...] | None = None
    vary: Mapping[str, list[Any]] | None = None


@dataclass(frozen=True)
class RunSpec:
    """One ``[[run]]`` table, validated; ``origin`` is ``file:line`` of its header."""

    index: int
    task: str
    envs: tuple[EnvSpec, ...]
    agents: tuple[str, ...] | None
    only_agents: tuple[str, ...] | None
    thesis_variants: bool
    vary: Mapping[str, list[Any]]
    references: tuple[Reference, ...] | None
    conditions: tuple[Condition, ...]
    thesis_key: tuple[str, ...]
    quick: Quick
    origin: str
    pixels_only: bool  # it measures the vision pipeline: features = "pixels" only
    optional: bool  # not among the default tasks: run when asked for by name


@dataclass(frozen=True)
class Selection:
    """What the command line picks from a plan (None: the plan's own): ``tasks`` (default: the
    plan's default tasks), ``agents`` in place of the plan's (a run's ``only_agents`` still
    restricts them), ``features`` for the runs whose env kwargs have one, ``quick`` (each run's
    quick values), ``references`` in place of the runs' (:func:`parse_reference`) and
    ``seeds``. Checked at construction where the plan is not needed; :func:`expand` checks
    the rest."""

    tasks: Sequence[str] | None = None
    agents: Sequence[str] | None = None
    features: str | None = None
    quick: bool = False
    references: Sequence[Reference] | None = None
    seeds: Sequence[int] | None = None

    def __post_init__(self) -> None:
        for name in ("tasks", "agents", "references", "seeds"):
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(value))
        if self.features not in (None, "model", "pixels"):
            raise ValueError(f"features must be 'model' or 'pixels', got {self.features!r}")
        if self.tasks == () or self.agents == ():
            raise ValueError(
                f"the plan needs a task and an agent, got tasks={self.tasks}, agents={self.agents}"
            )
        seeds = self.seeds or ()
        if any(not isinstance(s, int) or isinstance(s, bool) or s < 0 for s in seeds):
            raise ValueError(f"seeds must be >= 0 (Gymnasium's seeds are), got {list(seeds)}")
        if len(set(seeds)) < len(seeds):
            raise ValueError(f"seeds must be distinct, got {list(seeds)}")
        if self.references is not None:
            names = [name for name, _ in self.references]
            if not names or len(set(names)) != len(names):
                raise ValueError(f"reference names must be distinct, got {names}")


@dataclass(frozen=True)
class Plan:
    """A loaded and validated plan file; :func:`expand` turns it into runs."""

    name: str
    path: str
    sha256: str
    description: str
    agents: tuple[str, ...]
    seeds: tuple[int, ...]
    quick_seeds: tuple[int, ...]
    env_kwargs: Mapping[str, Any]
    defined: Mapping[str, tuple[str, Mapping[str, Any]]]  # plan agent -> (factory, params)
    specs: tuple[RunSpec, ...]
    packages: tuple[str, ...] = ()

    @property
    def tasks(self) -> tuple[str, ...]:
        """The plan's tasks, in file order."""
        return tuple(dict.fromkeys(spec.task for spec in self.specs))

    def default_tasks(self, features: str | None = None) -> tuple[str, ...]:
        """The tasks that run when none are named: all but the optional ones, and those that
        run in pixel mode only unless ``features`` (None: the plan's) is ``"pixels"``."""
        return tuple(
            dict.fromkeys(
                spec.task
                for spec in self.specs
                if not spec.optional
                and (not spec.pixels_only or self._features(spec, features) == "pixels")
            )
        )

    def _features(self, spec: RunSpec, features: str | None) -> Any:
        """The ``features`` env kwarg of a run's first env (``features`` where it has one)."""
        given = {**self.env_kwargs, **spec.envs[0].env_kwargs}.get("features")
        return features if features is not None and given is not None else given

    @property
    def reference_tasks(self) -> dict[str, list[str]]:
        """The tasks whose references can be replaced (``--reference``): their env IDs."""
        out: dict[str, list[str]] = {}
        for spec in self.specs:
            if spec.references is not None:
                out.setdefault(spec.task, []).extend(env.env_id for env in spec.envs)
        return out

    def known_agent(self, name: str) -> bool:
        """Whether ``name`` is an agent this plan can run (its own, or one make knows)."""
        return name in self.defined or name in agent_names() or is_factory_spec(name)

    def seeds_for(self, selection: Selection) -> list[int]:
        """The seeds ``selection`` runs: its own, else the plan's (``--quick``: quick seeds)."""
        return list(selection.seeds or (self.quick_seeds if selection.quick else self.seeds))

    def meta(self) -> dict[str, str]:
        """What ``summary.json`` records of the plan: name, path and SHA-256 of its text."""
        return {"name": self.name, "path": self.path, "sha256": self.sha256}

    def check_references(self, references: Sequence[Reference], tasks: Sequence[str]) -> None:
        """ValueError unless each reference is a valid ``trajectory`` of every env of the runs
        with references in ``tasks`` (the env checks it fits its image)."""
        tables = self.reference_tasks
        if not any(task in tables for task in tasks):
            raise ValueError(f"references are for the tasks {list(tables)}; none is chosen")
        for task, env_ids in tables.items():
            for env_id in dict.fromkeys(env_ids) if task in tasks else ():
                for name, trajectory in references:
                    try:
                        gym.make(env_id, trajectory=trajectory).close()
                    except ValueError as error:
                        raise ValueError(f"reference {name!r} on {task}: {error}") from None


# -- expanding ---------------------------------------------------------------------------------


def expand(plan: Plan, selection: Selection = Selection()) -> list[Run]:
    """The runs of ``plan`` that ``selection`` picks, in plan order. ValueError for an unknown
    task or agent, an agent factory that does not load, a pixel-only task out of pixel mode,
    a reference that does not fit, a task none of the agents runs, or a row of one of the
    study's own tables that is not what its table reads (:class:`PlanError`, naming the
    run's line)."""
    chosen = selection.tasks or plan.default_tasks(selection.features)
    bad = [t for t in chosen if t not in plan.tasks]
    if bad:
        raise ValueError(f"unknown task(s) {bad}; valid: {list(plan.tasks)}")
    for name in selection.agents or ():
        if not plan.known_agent(name):
            raise ValueError(
                f"unknown agent(s) {[name]}; valid: {[*agent_names(), *plan.defined]}, or "
                "module:callable"
            )
        if is_factory_spec(name):
            factory_of(name)  # ValueError naming what does not load
    bad = [
        spec.task
        for spec in plan.specs
        if spec.task in chosen and spec.pixels_only
        if plan._features(spec, selection.features) != "pixels"
    ]
    if bad:
        raise ValueError(
            f"task(s) {list(dict.fromkeys(bad))} measure the vision pipeline: run them in "
            "pixel mode"
        )
    if selection.references is not None:
        plan.check_references(selection.references, chosen)
    runs = [
        run for spec in plan.specs if spec.task in chosen for run in _rows(plan, spec, selection)
    ]
    idle = [t for t in chosen if not any(r.task == t for r in runs)]
    if idle:
        every = (*AGENT_NAMES, *plan.defined, *plan.agents)
        takes = {
            t: sorted({r.agent for r in expand(plan, Selection((t,), every, selection.features))})
            for t in idle
        }
        raise ValueError(
            f"no agent of {list(selection.agents or plan.agents)} runs task(s) {idle}; "
            + "; ".join(f"{t} runs {', '.join(a)}" for t, a in takes.items())
        )
    return runs


def _rows(plan: Plan, spec: RunSpec, selection: Selection) -> Iterator[Run]:
    """Conditions, then envs, then ``vary`` (outer to inner), then references, then agents:
    the order of the rows in the report's tables."""
    fast = spec.quick if selection.quick else Quick()
    names = list(selection.agents or spec.agents or plan.agents)
    if spec.thesis_variants:
        variants = (THESIS_VARIANTS[a] for a in names if a in THESIS_VARIANTS)
        names += [v for v in variants if v not in names]
    if spec.only_agents is not None:
        names = [a for a in spec.only_agents if a in names]
    conditions = spec.conditions
    if fast.conditions is not None:
        conditions = tuple(c for c in conditions if c.name in fast.conditions)
    vary = fast.vary if fast.vary is not None else spec.vary
    refs: Sequence[Reference | None] = selection.references or fast.references or ()
    if spec.references is None:
        refs = [None]
    elif not refs:
        refs = spec.references
    grid = [dict(zip(vary, v, strict=True)) for v in itertools.product(*vary.values())]
    table = TABLES.get(spec.task)
    for condition, env, point, ref in itertools.product(conditions, spec.envs, grid, refs):
        kwargs = {**plan.env_kwargs, **env.env_kwargs, **point}
        if ref is not None:
            kwargs["trajectory"] = ref[1]
        kwargs.update(fast.env_kwargs)
        kwargs.update(condition.env_kwargs)
        if selection.features is not None and "features" in kwargs:
            kwargs["features"] = selection.features
        if table is not None:
            _fits(table, spec, env, kwargs)
        named = {"reference": ref[0] if ref else None, **kwargs}
        key = [named.get(k) for k in spec.thesis_key]
        only = condition.only_agents
        for agent in names if only is None else [a for a in names if a in only]:
            factory, params = plan.defined.get(agent, (None, {}))
            yield Run(
                spec.task,
                env.env_id,
                dict(kwargs),
                agent,
                env.kind,
                condition=condition.name,
                key=None if not key else key[0] if len(key) == 1 else tuple(key),
                max_episode_steps=fast.max_episode_steps or env.max_episode_steps,
                agent_params=dict(params),
                reference=ref[0] if ref else None,
                factory=factory,
                origin=spec.origin,
                plan=plan.sha256,
                packages=plan.packages,
            )


def _fits(table: StudyTable, spec: RunSpec, env: EnvSpec, kwargs: Mapping[str, Any]) -> None:
    """PlanError unless a row of the study's own table ``spec.task`` has its kind and keys."""
    missing = [k for k in table.needs if k not in kwargs]
    if (table.kind is not None and env.kind != table.kind) or missing:
        raise PlanError(
            f"{spec.origin}: run[{spec.index}]: task {spec.task!r} is the study's table "
            f"'{table.title}', whose rows are {table.kind or 'any'} episodes that set "
            f"{list(table.needs) or 'no env kwarg'} (got kind {env.kind!r}, missing "
            f"{missing}); give them, or name the task otherwise"
        )


def parse_reference(spec: str) -> Reference:
    """A reference of the command line: a named one (``"circle"``) or ``NAME=x1,y1;x2,y2;...``,
    waypoints in px (a polyline, closed when the first and last points coincide)."""
    if spec in PATHS:
        return spec, spec
    name, sep, text = spec.partition("=")
    name = name.strip()
    if not sep or not name or name in PATHS:
        raise ValueError(
            f"reference {spec!r} must be one of {', '.join(PATHS)} or NAME=x1,y1;x2,y2;... "
            "(waypoints in px; NAME not a named reference's)"
        )
    try:
        points = [[float(v) for v in point.split(",")] for point in text.split(";") if point]
    except ValueError:
        raise ValueError(f"reference {name!r}: waypoints {text!r} are not numbers") from None
    if len(points) < 2 or any(len(p) != 2 for p in points):
        raise ValueError(
            f"reference {name!r}: give at least 2 waypoints as x,y pairs, got {text!r}"
        )
    return name, points


# -- loading -----------------------------------------------------------------------------------


def load_plan(path: str | Path | None = None) -> Plan:
    """The plan in the TOML file ``path`` (default: the shipped default study), validated
    against the schema, then checked (:class:`PlanError` naming the line and the value's
    path). Its ``packages`` are imported while it is checked (they may register env IDs and
    agents)."""
    if path is None:
        text = resources.files(__package__).joinpath(DEFAULT_PLAN).read_text(encoding="utf-8")
        shown = f"{__package__.replace('.', '/')}/{DEFAULT_PLAN}"
    else:
        try:
            text = Path(path).read_text(encoding="utf-8")
        except OSError as error:
            raise PlanError(f"{path}: cannot read the plan: {error.strerror}") from None
        shown = str(path)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise PlanError(f"{shown}: not valid TOML: {error}") from None
    lines = value_lines(text)

    def fail(where: Where, message: str) -> PlanError:
        at = f" {dotted(where)}:" if where else ""
        return PlanError(f"{shown}:{line_of(lines, where)}:{at} {message}")

    invalid = jsonschema.exceptions.best_match(_VALIDATOR.iter_errors(data))
    if invalid is not None:
        raise fail(*_schema_message(invalid))
    return _build(data, shown, hashlib.sha256(text.encode("utf-8")).hexdigest(), fail, lines)


_VALIDATOR = jsonschema.Draft202012Validator(SCHEMA)


def _schema_message(error: jsonschema.ValidationError) -> tuple[Where, str]:
    """The path and words of a schema error: an unknown key by its own line, with the valid
    ones; a choice (``oneOf``) by its description."""
    where: Where = tuple(error.absolute_path)
    if error.validator == "additionalProperties":
        valid = sorted(error.schema.get("properties", {}))
        unknown = sorted(set(error.instance) - set(valid))[0]
        return (*where, unknown), f"unknown key {unknown!r}; valid: {valid}"
    if error.validator == "oneOf" and "description" in error.schema:
        return where, error.schema["description"]
    return where, error.message


def _build(
    data: dict[str, Any], shown: str, sha256: str, fail: Any, lines: Mapping[Where, int]
) -> Plan:
    """The :class:`Plan` of schema-valid ``data``, after the checks a schema cannot make."""
    packages = tuple(data.get("packages", ()))
    for k, module in enumerate(packages):
        try:
            importlib.import_module(module)
        except ImportError as error:
            raise fail(("packages", k), f"package {module!r} does not import: {error}") from None
    defined: dict[str, tuple[str, Mapping[str, Any]]] = {}

    def agent(name: str, where: Where) -> str:
        if name in defined or name in agent_names():
            return name
        if is_factory_spec(name):
            try:
                factory_of(name)
            except ValueError as error:
                raise fail(where, str(error)) from None
            return name
        valid = [*agent_names(), *defined]
        raise fail(where, f"unknown agent {name!r}; valid: {valid}, or module:callable")

    def agent_list(names: list[str] | None, where: Where) -> tuple[str, ...] | None:
        if names is None:
            return None
        return tuple(agent(name, (*where, k)) for k, name in enumerate(names))

    def distinct(names: list[str], where: Where, what: str) -> None:
        if len(set(names)) != len(names):
            raise fail(where, f"{what} must have distinct names, got {names}")

    for k, entry in enumerate(data.get("agent", ())):
        if entry["name"] in agent_names() or entry["name"] in defined:
            raise fail(("agent", k, "name"), f"agent {entry['name']!r} is defined already")
        defined[entry["name"]] = (
            agent(entry["factory"], ("agent", k, "factory")),
            dict(entry.get("params", {})),
        )

    def references(refs: list[Any] | None, where: Where) -> tuple[Reference, ...] | None:
        if refs is None:
            return None
        out = tuple(
            (r, r)
            if isinstance(r, str)
            else (r["name"], [[float(v) for v in p] for p in r["waypoints"]])
            for r in refs
        )
        distinct([name for name, _ in out], where, "references")
        return out

    def env(table: dict[str, Any], run: dict[str, Any], where: Where) -> EnvSpec:
        try:
            gym.spec(table["env_id"])
        except (gym.error.Error, ModuleNotFoundError) as error:
            raise fail(
                (*where, "env_id"),
                f"env ID {table['env_id']!r} is not registered ({error}); import the package "
                "that registers it with packages = [...], or write it as 'module:ID'",
            ) from None
        return EnvSpec(
            table["env_id"],
            table.get("kind") or run["kind"],  # the schema asks for one of them
            {**run.get("env_kwargs", {}), **table.get("env_kwargs", {})},
            table.get("max_episode_steps", run.get("max_episode_steps")),
        )

    def run(k: int, spec: dict[str, Any]) -> RunSpec:
        at: Where = ("run", k)
        envs = [(spec, at)] if "env_id" in spec else []
        envs += [(table, (*at, "envs", j)) for j, table in enumerate(spec.get("envs", ()))]
        given = spec.get("conditions", [{"name": "default"}])
        conditions = tuple(
            Condition(
                c["name"],
                dict(c.get("env_kwargs", {})),
                agent_list(c.get("only_agents"), (*at, "conditions", j, "only_agents")),
            )
            for j, c in enumerate(given)
        )
        distinct([c.name for c in conditions], (*at, "conditions"), "conditions")
        quick = spec.get("quick", {})
        if "references" in quick and "references" not in spec:
            raise fail((*at, "quick", "references"), "quick.references needs the run's references")
        for j, name in enumerate(quick.get("conditions", ())):
            if name not in [c.name for c in conditions]:
                raise fail(
                    (*at, "quick", "conditions", j),
                    f"unknown condition {name!r}; valid: {[c.name for c in conditions]}",
                )
        key = spec.get("thesis_key", [])
        return RunSpec(
            index=k,
            task=spec["task"],
            envs=tuple(env(table, spec, where) for table, where in envs),
            agents=agent_list(spec.get("agents"), (*at, "agents")),
            only_agents=agent_list(spec.get("only_agents"), (*at, "only_agents")),
            thesis_variants=spec.get("thesis_variants", False),
            vary=dict(spec.get("vary", {})),
            references=references(spec.get("references"), (*at, "references")),
            conditions=conditions,
            thesis_key=(key,) if isinstance(key, str) else tuple(key),
            quick=Quick(
                max_episode_steps=quick.get("max_episode_steps"),
                env_kwargs=dict(quick.get("env_kwargs", {})),
                references=references(quick.get("references"), (*at, "quick", "references")),
                conditions=None if "conditions" not in quick else tuple(quick["conditions"]),
                vary=quick.get("vary"),
            ),
            origin=f"{shown}:{lines.get(at, 1)}",
            pixels_only=spec.get("pixels_only", False),
            optional=spec.get("optional", False),
        )

    seeds = tuple(data.get("seeds", (0, 1, 2, 3, 4)))
    return Plan(
        name=data.get("name", Path(shown).stem),
        path=shown,
        sha256=sha256,
        description=data.get("description", ""),
        agents=agent_list(data.get("agents", list(STUDY_AGENTS)), ("agents",)) or (),
        seeds=seeds,
        quick_seeds=tuple(data.get("quick", {}).get("seeds", seeds[:1])),
        env_kwargs=dict(data.get("env_kwargs", {})),
        defined=defined,
        specs=tuple(run(k, spec) for k, spec in enumerate(data["run"])),
        packages=packages,
    )


# -- the default study -------------------------------------------------------------------------

DEFAULT = load_plan()
TASKS: tuple[str, ...] = DEFAULT.default_tasks("pixels")  # all but the optional ones
TRAJECTORY_TABLES = {task: ids[0] for task, ids in DEFAULT.reference_tasks.items()}
_RECOGNITION = next(spec for spec in DEFAULT.specs if spec.task == "recognition")
DISTRACTORS = tuple(c.env_kwargs["distractors"] for c in _RECOGNITION.conditions)
RECOGNITION_AGENTS = tuple(_RECOGNITION.only_agents or ())


def default_tasks(features: str | None = None, plan: Plan | None = None) -> tuple[str, ...]:
    """:meth:`Plan.default_tasks` of ``plan`` (default: the default study)."""
    return (plan or DEFAULT).default_tasks(features)


def build_plan(
    tasks: Sequence[str] | None = None,
    agents: Sequence[str] | None = None,
    features: str | None = None,
    quick: bool = False,
    references: Sequence[Reference] | None = None,
    plan: Plan = DEFAULT,
) -> list[Run]:
    """``expand(plan, Selection(...))`` (default: the default study): ``quick`` takes each
    run's quick values (for the default study: one trajectory per family, a short step
    response and two robustness conditions); on the trajectory tables each law in ``agents``
    that has a thesis-literal variant (``THESIS_VARIANTS``) runs beside it; ``references``
    (from :func:`parse_reference`) replace the trajectory tables' references (default:
    square, circle, sine; quick: circle); the speed sweep keeps the circle."""
    return expand(plan, Selection(tasks, agents, features, quick, references))
