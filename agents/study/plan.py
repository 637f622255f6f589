"""Which episodes the comparison study runs: a plan file (TOML), loaded and checked.

A plan lists runs of (env ID, env kwargs, episode kind, agents, named conditions as env kwarg
overrides, episode length, thesis key); ``Plan.runs`` expands them into :class:`Run` rows,
filtered or overridden by the command line (tasks, agents, references, ``--quick``). The
default study (thesis chapter 5, then robustness beyond it) is the shipped
``agents/study/default_plan.toml``, read the same way. The schema is in docs/extending.md.
Every mistake in a plan file is a :class:`PlanError` naming the file and line, raised on
loading, before anything runs.
"""

from __future__ import annotations

import hashlib
import importlib
import itertools
import re
import tomllib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import gymnasium as gym

import uvs_gym  # noqa: F401 (registers the ids)
from agents.factory import (
    AGENT_NAMES,
    STUDY_AGENTS,
    THESIS_VARIANTS,
    agent_names,
    factory_of,
    is_factory_spec,
)

PATHS = ("square", "circle", "sine")  # the envs' named references
KINDS = ("align", "position", "trajectory")
DEFAULT_PLAN = "default_plan.toml"  # in this package
# (name, the envs' ``trajectory``): a named reference, or waypoints in px
Reference = tuple[str, str | list[list[float]]]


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


# The keys each table of a plan may have (docs/extending.md).
PLAN_KEYS = frozenset(
    {"name", "description", "packages", "agents", "seeds", "env_kwargs", "quick", "agent", "run"}
)
AGENT_KEYS = frozenset({"name", "factory", "params"})
ENV_KEYS = frozenset({"env_id", "kind", "env_kwargs", "max_episode_steps"})
RUN_KEYS = ENV_KEYS | {
    "task",
    "envs",
    "agents",
    "only_agents",
    "thesis_variants",
    "vary",
    "references",
    "conditions",
    "thesis_key",
    "quick",
    "pixels_only",
    "optional",
}
CONDITION_KEYS = frozenset({"name", "env_kwargs", "only_agents"})
QUICK_KEYS = frozenset({"max_episode_steps", "env_kwargs", "references", "conditions", "vary"})


Where = int | tuple[str, int] | None  # a [[run]] by index, ("agent", k): an [[agent]], None: top


class _Source:
    """Line numbers in a plan's text (``tomllib`` gives none for values): the k-th
    ``[[name]]`` table spans from its header to the next header that is not one of its
    subtables (``[name.sub]``)."""

    def __init__(self, name: str, text: str) -> None:
        self.name = name
        self.lines = text.splitlines()
        header = re.compile(r"\s*\[\[?\s*([A-Za-z0-9_.\-\"' ]+?)\s*\]")
        self.headers = [
            (i, m.group(1)) for i, line in enumerate(self.lines) if (m := header.match(line))
        ]

    def span(self, where: Where) -> tuple[int, int]:
        """The lines (start, end) of a table: the top of the file (None), or a table."""
        if where is None:
            return 0, self.headers[0][0] if self.headers else len(self.lines)
        kind, index = ("run", where) if isinstance(where, int) else where
        starts = [i for i, name in self.headers if name == kind]
        start = starts[index]
        after = [i for i, name in self.headers if i > start and not name.startswith(kind + ".")]
        return start, after[0] if after else len(self.lines)

    def line(self, where: Where, *needles: str) -> int:
        """The 1-based line of the first of ``needles`` (a key ``k=`` or a quoted value
        ``"v"``) in the table ``where``, else anywhere, or of the table's header."""
        start, end = self.span(where)
        for needle in needles:
            pattern = re.compile(rf"(^|[\s{{,.]){re.escape(needle)}\s*=|\"{re.escape(needle)}\"")
            for span in ((start, end), (0, len(self.lines))):
                for i in range(*span):
                    if pattern.search(self.lines[i].split("#")[0]):
                        return i + 1
        return start + 1

    def error(self, where: Where, message: str, *needles: str) -> PlanError:
        return PlanError(f"{self.name}:{self.line(where, *needles)}: {message}")


@dataclass(frozen=True)
class _Env:
    env_id: str
    kind: str
    env_kwargs: dict[str, Any]
    max_episode_steps: int | None


@dataclass
class _RunSpec:
    """One ``[[run]]`` table, checked."""

    index: int
    task: str
    envs: list[_Env]
    agents: list[str] | None
    only_agents: list[str] | None
    thesis_variants: bool
    vary: dict[str, list[Any]]
    references: list[Reference] | None
    conditions: list[tuple[str, dict[str, Any], list[str] | None]] | None
    thesis_key: list[str]
    quick: dict[str, Any]
    origin: str
    pixels_only: bool  # it measures the vision pipeline: features = "pixels" only
    optional: bool  # not among the default tasks: run when asked for by name


@dataclass
class Plan:
    """A loaded and checked plan file; :meth:`runs` expands it."""

    name: str
    path: str
    sha256: str
    description: str
    agents: list[str]
    seeds: list[int]
    quick_seeds: list[int]
    env_kwargs: dict[str, Any]
    defined: dict[str, tuple[str, dict[str, Any]]]  # plan agent name -> (factory, params)
    specs: list[_RunSpec]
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

    def _features(self, spec: _RunSpec, features: str | None) -> Any:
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

    def meta(self) -> dict[str, str]:
        """What ``summary.json`` records of the plan: name, path and SHA-256 of its text."""
        return {"name": self.name, "path": self.path, "sha256": self.sha256}

    def runs(
        self,
        tasks: Sequence[str] | None = None,
        agents: Sequence[str] | None = None,
        features: str | None = None,
        quick: bool = False,
        references: Sequence[Reference] | None = None,
    ) -> list[Run]:
        """The plan's runs, in plan order: only ``tasks`` (default: :meth:`default_tasks`),
        with ``agents`` in place of the plan's (a run's ``only_agents`` still restricts them),
        ``features`` for the runs whose env kwargs have one, each run's ``quick`` values, and
        ``references`` (:func:`parse_reference`) in place of the runs' references. ValueError
        for an unknown task or agent, a pixel-only task out of pixel mode, or a task none of
        ``agents`` runs."""
        chosen = self.default_tasks(features) if tasks is None else tuple(tasks)
        if not chosen or (agents is not None and not agents):
            raise ValueError(
                f"the plan needs a task and an agent, got tasks={tuple(chosen)}, agents={agents}"
            )
        bad = [t for t in chosen if t not in self.tasks]
        if bad:
            raise ValueError(f"unknown task(s) {bad}; valid: {list(self.tasks)}")
        bad = [a for a in agents or () if not self.known_agent(a)]
        if bad:
            raise ValueError(
                f"unknown agent(s) {bad}; valid: {[*agent_names(), *self.defined]}, or "
                "module:callable"
            )
        bad = [
            spec.task
            for spec in self.specs
            if spec.task in chosen
            and spec.pixels_only
            and self._features(spec, features) != "pixels"
        ]
        if bad:
            raise ValueError(
                f"task(s) {list(dict.fromkeys(bad))} measure the vision pipeline: run them in "
                "pixel mode"
            )
        if references is not None:
            self.check_references(references, chosen)
        runs = [
            run
            for spec in self.specs
            if spec.task in chosen
            for run in self._expand(spec, agents, features, quick, references)
        ]
        idle = [t for t in chosen if not any(r.task == t for r in runs)]
        if idle:
            every = list(dict.fromkeys([*AGENT_NAMES, *self.defined, *self.agents]))
            takes = {
                t: sorted({r.agent for r in self.runs((t,), every, features, quick)}) for t in idle
            }
            raise ValueError(
                f"no agent of {list(agents or self.agents)} runs task(s) {idle}; "
                + "; ".join(f"{t} runs {', '.join(a)}" for t, a in takes.items())
            )
        return runs

    def check_references(self, references: Sequence[Reference], tasks: Sequence[str]) -> None:
        """ValueError unless the references have distinct names and each is a valid
        ``trajectory`` of every env of the runs with references in ``tasks`` (the env checks
        it fits its image)."""
        tables = self.reference_tasks
        if not any(task in tables for task in tasks):
            raise ValueError(f"references are for the tasks {list(tables)}; none is chosen")
        names = [name for name, _ in references]
        if len(set(names)) != len(names):
            raise ValueError(f"reference names must be distinct, got {names}")
        for task, env_ids in tables.items():
            for env_id in dict.fromkeys(env_ids) if task in tasks else ():
                for name, trajectory in references:
                    try:
                        gym.make(env_id, trajectory=trajectory).close()
                    except ValueError as error:
                        raise ValueError(f"reference {name!r} on {task}: {error}") from None

    def _expand(
        self,
        spec: _RunSpec,
        agents: Sequence[str] | None,
        features: str | None,
        quick: bool,
        references: Sequence[Reference] | None,
    ) -> Iterator[Run]:
        """Conditions, then envs, then ``vary`` (outer to inner), then references, then
        agents: the order of the rows in the report's tables."""
        fast = spec.quick if quick else {}
        names = list(agents if agents is not None else spec.agents or self.agents)
        if spec.thesis_variants:
            variants = (THESIS_VARIANTS[a] for a in names if a in THESIS_VARIANTS)
            names += [v for v in variants if v not in names]
        if spec.only_agents is not None:
            names = [a for a in spec.only_agents if a in names]
        conditions = spec.conditions or [("default", {}, None)]
        if "conditions" in fast:
            conditions = [c for c in conditions if c[0] in fast["conditions"]]
        vary = fast.get("vary", spec.vary)
        refs: list[Reference | None] = list(references or fast.get("references") or [])
        if spec.references is None:
            refs = [None]
        elif not refs:
            refs = list(spec.references)
        grid = [dict(zip(vary, v, strict=True)) for v in itertools.product(*vary.values())]
        cells = itertools.product(conditions, spec.envs, grid, refs)
        for (condition, overrides, only), env, point, ref in cells:
            kwargs = {**self.env_kwargs, **env.env_kwargs, **point}
            if ref is not None:
                kwargs["trajectory"] = ref[1]
            kwargs.update(fast.get("env_kwargs", {}))
            kwargs.update(overrides)
            if features is not None and "features" in kwargs:
                kwargs["features"] = features
            named = {"reference": ref[0] if ref else None, **kwargs}
            key = [named.get(k) for k in spec.thesis_key]
            for agent in names if only is None else [a for a in names if a in only]:
                factory, params = self.defined.get(agent, (None, {}))
                yield Run(
                    spec.task,
                    env.env_id,
                    dict(kwargs),
                    agent,
                    env.kind,
                    condition=condition,
                    key=None if not key else key[0] if len(key) == 1 else tuple(key),
                    max_episode_steps=fast.get("max_episode_steps", env.max_episode_steps),
                    agent_params=dict(params),
                    reference=ref[0] if ref else None,
                    factory=factory,
                    origin=spec.origin,
                    plan=self.sha256,
                    packages=self.packages,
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
    return _waypoints(name, points, text)


def _waypoints(name: str, points: Any, given: object) -> Reference:
    if (
        not isinstance(points, list)
        or len(points) < 2
        or any(not isinstance(p, list) or len(p) != 2 for p in points)
    ):
        raise ValueError(
            f"reference {name!r}: give at least 2 waypoints as x,y pairs, got {given!r}"
        )
    return name, [[float(v) for v in p] for p in points]


# -- loading ---------------------------------------------------------------------------------


def load_plan(path: str | Path | None = None) -> Plan:
    """The plan in the TOML file ``path`` (default: the shipped default study), checked:
    PlanError naming the file and line for an unknown key, env ID, agent, condition or a
    value of the wrong type. Its ``packages`` are imported first (they may register env IDs
    and agents)."""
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
    return _Checker(_Source(shown, text), data).plan(
        hashlib.sha256(text.encode("utf-8")).hexdigest()
    )


class _Checker:
    """Checks a parsed plan, with line numbers from its source."""

    def __init__(self, source: _Source, data: dict[str, Any]) -> None:
        self.src = source
        self.data = data
        self.defined: dict[str, tuple[str, dict[str, Any]]] = {}

    def fail(self, run: Where, message: str, *needles: str) -> PlanError:
        kind, index = ("run", run) if isinstance(run, int) else run or ("", -1)
        table = f"[[{kind}]] {index + 1}: " if kind else ""
        return self.src.error(run, table + message, *needles)

    def keys(self, table: Any, allowed: frozenset[str], run: Where, what: str) -> None:
        if not isinstance(table, dict):
            raise self.fail(run, f"{what} must be a table, got {table!r}")
        unknown = sorted(set(table) - allowed)
        if unknown:
            raise self.fail(
                run, f"unknown key {unknown[0]!r} in {what}; valid: {sorted(allowed)}", *unknown
            )

    def typed(self, value: Any, kind: type | tuple[type, ...], run: Where, key: str) -> Any:
        ok = isinstance(value, kind) and not (isinstance(value, bool) and kind is int)
        if not ok:
            names = (
                kind.__name__ if isinstance(kind, type) else " or ".join(k.__name__ for k in kind)
            )
            raise self.fail(run, f"{key} must be a {names}, got {value!r}", key)
        return value

    def strings(self, value: Any, run: Where, key: str) -> list[str]:
        if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
            raise self.fail(run, f"{key} must be a list of strings, got {value!r}", key)
        return value

    def agent_list(self, value: Any, run: Where, key: str) -> list[str]:
        names = self.strings(value, run, key)
        for name in names:
            self.agent(name, run)
        return names

    def agent(self, name: str, run: Where) -> None:
        if name in self.defined or name in agent_names():
            return
        if is_factory_spec(name):
            try:
                factory_of(name)
            except ValueError as error:
                raise self.fail(run, str(error), name) from None
            return
        valid = [*agent_names(), *self.defined]
        raise self.fail(run, f"unknown agent {name!r}; valid: {valid}, or module:callable", name)

    def plan(self, sha256: str) -> Plan:
        data = self.data
        self.keys(data, PLAN_KEYS, None, "the plan")
        packages = self.strings(data.get("packages", []), None, "packages")
        for module in packages:
            try:
                importlib.import_module(module)
            except ImportError as error:
                raise self.fail(
                    None, f"package {module!r} does not import: {error}", module
                ) from None
        for k, entry in enumerate(self.typed(data.get("agent", []), list, None, "agent")):
            at = ("agent", k)
            self.keys(entry, AGENT_KEYS, at, "[[agent]]")
            name = self.typed(entry.get("name"), str, at, "name")
            if name in agent_names() or name in self.defined:
                raise self.fail(at, f"agent {name!r} is defined already", "name")
            factory = self.typed(entry.get("factory"), str, at, "factory")
            self.agent(factory, at)
            self.defined[name] = (
                factory,
                dict(self.typed(entry.get("params", {}), dict, at, "params")),
            )
        seeds = data.get("seeds", [0, 1, 2, 3, 4])
        quick = data.get("quick", {})
        self.keys(quick, frozenset({"seeds"}), None, "the plan's quick")
        specs = self.typed(data.get("run"), list, None, "run")
        if not specs:
            raise self.fail(None, "the plan has no [[run]] table")
        return Plan(
            name=self.typed(data.get("name", Path(self.src.name).stem), str, None, "name"),
            path=self.src.name,
            sha256=sha256,
            description=self.typed(data.get("description", ""), str, None, "description"),
            agents=self.agent_list(data.get("agents", list(STUDY_AGENTS)), None, "agents"),
            seeds=self.seeds(seeds, "seeds"),
            quick_seeds=self.seeds(quick.get("seeds", seeds[:1]), "seeds"),
            env_kwargs=dict(self.typed(data.get("env_kwargs", {}), dict, None, "env_kwargs")),
            defined=self.defined,
            specs=[self.run(k, spec) for k, spec in enumerate(specs)],
            packages=tuple(packages),
        )

    def seeds(self, value: Any, key: str) -> list[int]:
        if (
            not isinstance(value, list)
            or not value
            or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in value)
            or len(set(value)) != len(value)
        ):
            raise self.fail(None, f"{key} must be distinct integers >= 0, got {value!r}", key)
        return value

    def env(self, table: dict[str, Any], run: int, inherited: dict[str, Any]) -> _Env:
        env_id = self.typed(table.get("env_id"), str, run, "env_id")
        try:
            gym.spec(env_id)
        except gym.error.Error as error:
            raise self.fail(
                run,
                f"env ID {env_id!r} is not registered ({error}); import the package that "
                "registers it with packages = [...], or write it as 'module:ID'",
                env_id,
            ) from None
        except ModuleNotFoundError as error:
            raise self.fail(run, f"env ID {env_id!r}: {error}", env_id) from None
        kind = table.get("kind", inherited.get("kind"))
        if kind not in KINDS:
            raise self.fail(run, f"kind must be one of {list(KINDS)}, got {kind!r}", "kind")
        steps = table.get("max_episode_steps", inherited.get("max_episode_steps"))
        if steps is not None:
            self.positive(steps, run, "max_episode_steps")
        kwargs = {
            **self.typed(inherited.get("env_kwargs", {}), dict, run, "env_kwargs"),
            **self.typed(table.get("env_kwargs", {}), dict, run, "env_kwargs"),
        }
        return _Env(env_id, kind, kwargs, steps)

    def positive(self, value: Any, run: int, key: str) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise self.fail(run, f"{key} must be an integer >= 1, got {value!r}", key)
        return value

    def references(self, value: Any, run: int, key: str) -> list[Reference]:
        out: list[Reference] = []
        for ref in self.typed(value, list, run, key):
            try:
                if isinstance(ref, str):
                    if ref not in PATHS:
                        raise ValueError(
                            f"reference {ref!r} is not one of {', '.join(PATHS)}; give "
                            "waypoints as {{ name = ..., waypoints = [[x, y], ...] }}"
                        )
                    out.append((ref, ref))
                    continue
                self.keys(ref, frozenset({"name", "waypoints"}), run, f"a reference of {key}")
                name = self.typed(ref.get("name"), str, run, "name")
                if name in PATHS:
                    raise ValueError(f"reference {name!r}: that name is a named reference's")
                out.append(_waypoints(name, ref.get("waypoints"), ref.get("waypoints")))
            except ValueError as error:
                if isinstance(error, PlanError):
                    raise
                raise self.fail(run, str(error), key) from None
        names = [name for name, _ in out]
        if not out or len(set(names)) != len(names):
            raise self.fail(run, f"{key} must be distinct references, got {names}", key)
        return out

    def vary(self, value: Any, run: int, key: str) -> dict[str, list[Any]]:
        vary = self.typed(value, dict, run, key)
        for name, values in vary.items():
            if not isinstance(values, list) or not values:
                raise self.fail(run, f"{key}.{name} must be a non-empty list", name)
        return vary

    def run(self, index: int, spec: Any) -> _RunSpec:
        self.keys(spec, RUN_KEYS, index, "[[run]]")
        task = self.typed(spec.get("task"), str, index, "task")
        if "envs" in spec:
            shared = ENV_KEYS - {"env_id"}
            if "env_id" in spec:
                raise self.fail(index, "give env_id or envs, not both", "envs")
            envs = []
            for table in self.typed(spec["envs"], list, index, "envs"):
                self.keys(table, ENV_KEYS, index, "an entry of envs")
                envs.append(self.env(table, index, {k: spec[k] for k in shared if k in spec}))
            if not envs:
                raise self.fail(index, "envs must not be empty", "envs")
        else:
            envs = [self.env(spec, index, {})]
        conditions = None
        if "conditions" in spec:
            conditions = []
            for table in self.typed(spec["conditions"], list, index, "conditions"):
                self.keys(table, CONDITION_KEYS, index, "a condition")
                name = self.typed(table.get("name"), str, index, "name")
                only = table.get("only_agents")
                conditions.append(
                    (
                        name,
                        dict(self.typed(table.get("env_kwargs", {}), dict, index, "env_kwargs")),
                        None if only is None else self.agent_list(only, index, "only_agents"),
                    )
                )
            names = [c[0] for c in conditions]
            if not names or len(set(names)) != len(names):
                raise self.fail(
                    index, f"conditions must have distinct names, got {names}", "conditions"
                )
        quick = spec.get("quick", {})
        self.keys(quick, QUICK_KEYS, index, "quick")
        checked: dict[str, Any] = {}
        if "max_episode_steps" in quick:
            checked["max_episode_steps"] = self.positive(
                quick["max_episode_steps"], index, "max_episode_steps"
            )
        if "env_kwargs" in quick:
            checked["env_kwargs"] = dict(self.typed(quick["env_kwargs"], dict, index, "env_kwargs"))
        if "vary" in quick:
            checked["vary"] = self.vary(quick["vary"], index, "vary")
        references = None
        if "references" in spec:
            references = self.references(spec["references"], index, "references")
        if "references" in quick:
            if references is None:
                raise self.fail(index, "quick.references needs the run's references", "references")
            checked["references"] = self.references(quick["references"], index, "references")
        if "conditions" in quick:
            keep = self.strings(quick["conditions"], index, "conditions")
            known = [c[0] for c in conditions or []]
            for name in keep:
                if name not in known:
                    raise self.fail(
                        index, f"quick: unknown condition {name!r}; valid: {known}", name
                    )
            checked["conditions"] = keep
        thesis_key = spec.get("thesis_key", [])
        thesis_key = [thesis_key] if isinstance(thesis_key, str) else thesis_key
        self.strings(thesis_key, index, "thesis_key")
        return _RunSpec(
            index=index,
            task=task,
            envs=envs,
            agents=None
            if "agents" not in spec
            else self.agent_list(spec["agents"], index, "agents"),
            only_agents=None
            if "only_agents" not in spec
            else self.agent_list(spec["only_agents"], index, "only_agents"),
            thesis_variants=self.typed(
                spec.get("thesis_variants", False), bool, index, "thesis_variants"
            ),
            vary=self.vary(spec.get("vary", {}), index, "vary"),
            references=references,
            conditions=conditions,
            thesis_key=thesis_key,
            quick=checked,
            origin=f"{self.src.name}:{self.src.line(index)}",
            pixels_only=self.typed(spec.get("pixels_only", False), bool, index, "pixels_only"),
            optional=self.typed(spec.get("optional", False), bool, index, "optional"),
        )


# -- the default study -------------------------------------------------------------------------

DEFAULT = load_plan()
TASKS: tuple[str, ...] = DEFAULT.default_tasks("pixels")  # all but the optional ones
TRAJECTORY_TABLES = {task: ids[0] for task, ids in DEFAULT.reference_tasks.items()}
_RECOGNITION = next(spec for spec in DEFAULT.specs if spec.task == "recognition")
DISTRACTORS = tuple(c[1]["distractors"] for c in _RECOGNITION.conditions or [])
RECOGNITION_AGENTS = tuple(_RECOGNITION.only_agents or ())


def default_tasks(features: str | None = None, plan: Plan | None = None) -> tuple[str, ...]:
    """:meth:`Plan.default_tasks` of ``plan`` (default: the default study)."""
    return (plan or DEFAULT).default_tasks(features)


def check_references(
    references: Sequence[Reference], tasks: Sequence[str], plan: Plan = DEFAULT
) -> None:
    """:meth:`Plan.check_references` of ``plan`` (default: the default study)."""
    plan.check_references(references, tasks)


def build_plan(
    tasks: Sequence[str] | None = None,
    agents: Sequence[str] | None = None,
    features: str | None = None,
    quick: bool = False,
    references: Sequence[Reference] | None = None,
    plan: Plan = DEFAULT,
) -> list[Run]:
    """The runs of ``plan`` (default: the default study) for these arguments (:meth:`Plan.runs`;
    None: the plan's tasks, agents and features).
    ``quick``: each run's quick values (for the default study: one trajectory per family, a
    short step response and two robustness conditions). On the trajectory tables each law in
    ``agents`` that has a thesis-literal variant (``THESIS_VARIANTS``) runs beside it.
    ``references`` (from :func:`parse_reference`) replace the trajectory tables' references
    (default: square, circle, sine; quick: circle); the speed sweep keeps the circle."""
    return plan.runs(tasks, agents, features, quick, references)
