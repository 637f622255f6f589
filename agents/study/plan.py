"""Which episodes the comparison study runs (thesis chapter 5, then robustness beyond it)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

import uvs_gym  # noqa: F401 (registers the ids)
from agents.factory import AGENT_NAMES, STUDY_AGENTS, THESIS_VARIANTS

TASKS = (
    "shape-align",  # thesis 5.1.1: IBVS vs RLS-Gauss-Newton (and the others)
    "pa10-trajectory",  # Table 5.1
    "micro-position",  # Tables 5.3-5.4
    "micro-trajectory",  # Tables 5.5-5.6
    "zoom-change",  # beyond the thesis: 1X -> 4X during the episode
    "camera-bump",  # beyond the thesis: the PA10's camera knocked 10 deg, 2 cm mid-episode
    "recognition",  # beyond the thesis: the plate recognised among 0, 2 and 4 look-alikes
    "robustness",  # noise, dropouts, latency, calibration error
    "speed",  # PA10 circle accuracy against the target speed n_p x fps
)
PIXEL_TASKS = ("recognition",)  # what they measure needs the vision pipeline
PATHS = ("square", "circle", "sine")
TRAJECTORY_TABLES = {  # the trajectory tasks whose references can be chosen
    "pa10-trajectory": "uvs_gym/PA10Trajectory-v0",
    "micro-trajectory": "uvs_gym/MicroTrajectory-v0",
}
# (name, the envs' ``trajectory``): a named reference, or waypoints in px
Reference = tuple[str, str | list[list[float]]]
ZOOMS = (1.0, 4.0)
ZOOM_CHANGE_S = 0.6  # during the step response, while the error is still large
ALIGN_STEPS = 600  # 20 s: IBVS at the thesis's Lambda = 0.3/s needs about 16 s
CAMERA_BUMP = (8.0, 10.0, 0.02)  # at 8 s (aligned by then) a 10 deg turn and a 2 cm shift
SPEED_AGENTS = ("rls-gauss-newton", "sb3")  # the speed sweep's agents (of those asked for)
DISTRACTORS = (0, 2, 4)  # look-alikes in view on the recognition rows
RECOGNITION_AGENTS = ("rls-gauss-newton", "ibvs")  # the recognition rows' agents (ditto)


def default_tasks(features: str) -> tuple[str, ...]:
    """The study's tasks in a feature mode: every task, the pixel-only ones in pixel mode."""
    return tuple(t for t in TASKS if features == "pixels" or t not in PIXEL_TASKS)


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

    @property
    def label(self) -> str:
        named = {"trajectory": self.reference} if self.reference else {}  # not the waypoints
        args = ", ".join(f"{k}={v}" for k, v in {**self.env_kwargs, **named}.items())
        return f"{self.task} [{args}] {self.agent} ({self.condition})"


# (condition name, env kwargs) of the robustness table; "calibration error" only for IBVS
CONDITIONS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("noise 0 px", {"noise_px": 0.0}),
    ("noise 0.5 px", {"noise_px": 0.5}),
    ("noise 2 px", {"noise_px": 2.0}),
    ("dropout 20 %", {"dropout_prob": 0.2}),
    ("latency 1 frame", {"latency_frames": 1}),
    ("latency 3 frames", {"latency_frames": 3}),
    ("calibration error 0 %", {"calibration_error": 0.0}),
    ("calibration error 10 %", {"calibration_error": 0.1}),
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
    if len(points) < 2 or any(len(point) != 2 for point in points):
        raise ValueError(
            f"reference {name!r}: give at least 2 waypoints as x,y pairs, got {text!r}"
        )
    return name, points


def check_references(references: Sequence[Reference], tasks: Sequence[str]) -> None:
    """ValueError unless the references have distinct names and each is a valid ``trajectory``
    of every trajectory task in ``tasks`` (the env checks it fits its image)."""
    if not any(task in TRAJECTORY_TABLES for task in tasks):
        raise ValueError(f"references are for the tasks {list(TRAJECTORY_TABLES)}; none is chosen")
    names = [name for name, _ in references]
    if len(set(names)) != len(names):
        raise ValueError(f"reference names must be distinct, got {names}")
    for task, env_id in TRAJECTORY_TABLES.items():
        for name, trajectory in references if task in tasks else ():
            try:
                gym.make(env_id, trajectory=trajectory).close()
            except ValueError as error:
                raise ValueError(f"reference {name!r} on {task}: {error}") from None


def build_plan(
    tasks: tuple[str, ...] | None = None,
    agents: tuple[str, ...] = STUDY_AGENTS,
    features: str = "model",
    quick: bool = False,
    references: Sequence[Reference] | None = None,
) -> list[Run]:
    """The study's runs. ``quick``: one trajectory per family, a short step response and two
    robustness conditions (for tests and a first look). On the trajectory tables each law in
    ``agents`` that has a thesis-literal variant (``THESIS_VARIANTS``) runs beside it.
    ``references`` (from :func:`parse_reference`) replace the trajectory tables' references
    (default: square, circle, sine; quick: circle); the speed sweep keeps the circle.
    ``tasks`` default to :func:`default_tasks`. ValueError for an unknown name, a pixel-only
    task in model mode, or a task that none of ``agents`` runs (an empty plan)."""
    tasks = default_tasks(features) if tasks is None else tasks
    if not tasks or not agents:
        raise ValueError(f"the plan needs a task and an agent, got tasks={tasks}, agents={agents}")
    bad = [t for t in tasks if t not in TASKS]
    if bad:
        raise ValueError(f"unknown task(s) {bad}; valid: {list(TASKS)}")
    bad = [a for a in agents if a not in AGENT_NAMES]
    if bad:
        raise ValueError(f"unknown agent(s) {bad}; valid: {list(AGENT_NAMES)}")
    bad = [t for t in tasks if t in PIXEL_TASKS and features != "pixels"]
    if bad:
        raise ValueError(f"task(s) {bad} measure the vision pipeline: run them in pixel mode")
    if references is None:
        paths: Sequence[Reference] = [(p, p) for p in (("circle",) if quick else PATHS)]
    else:
        check_references(references, tasks)
        paths = references
    fast = {"n_p": 4.0} if quick else {}
    base: dict[str, Any] = {"features": features, "terminate_on_success": False}
    runs: list[Run] = []

    def add(task: str, env_id: str, kwargs: dict[str, Any], kind: str, **more: Any) -> None:
        names = list(agents)
        if kind == "trajectory":
            thesis = (THESIS_VARIANTS[a] for a in agents if a in THESIS_VARIANTS)
            names += [v for v in thesis if v not in names]
        for agent in names:
            runs.append(Run(task, env_id, {**base, **kwargs}, agent, kind, **more))

    if "shape-align" in tasks:
        add(
            "shape-align",
            "uvs_gym/PA10ShapeAlign-v0",
            {},
            "align",
            max_episode_steps=90 if quick else ALIGN_STEPS,
        )
    if "pa10-trajectory" in tasks:
        for name, path in paths:
            add(
                "pa10-trajectory",
                "uvs_gym/PA10Trajectory-v0",
                {"trajectory": path, **fast},
                "trajectory",
                key=name,
                reference=name,
            )
    if "micro-position" in tasks:
        for zoom in ZOOMS:
            add(
                "micro-position",
                "uvs_gym/MicroPosition-v0",
                {"zoom": zoom},
                "position",
                key=zoom,
                max_episode_steps=100 if quick else None,
            )
    if "micro-trajectory" in tasks:
        for zoom in ZOOMS:
            for name, path in paths:
                add(
                    "micro-trajectory",
                    "uvs_gym/MicroTrajectory-v0",
                    {"zoom": zoom, "trajectory": path, **fast},
                    "trajectory",
                    key=(zoom, name),
                    reference=name,
                )
    if "zoom-change" in tasks:
        add(
            "zoom-change",
            "uvs_gym/MicroPosition-v0",
            {"zoom": 1.0, "zoom_schedule": [(ZOOM_CHANGE_S, 4.0)]},
            "position",
            condition=f"zoom 1X -> 4X at {ZOOM_CHANGE_S:g} s",
            max_episode_steps=330,
        )
    if "camera-bump" in tasks:
        time_s, turn, shift = CAMERA_BUMP
        add(
            "camera-bump",
            "uvs_gym/PA10ShapeAlign-v0",
            {"camera_bump": CAMERA_BUMP},
            "align",
            condition=f"camera turned {turn:g} deg, shifted {100 * shift:g} cm at {time_s:g} s",
            max_episode_steps=ALIGN_STEPS,
        )
    if "shape-align-6d" in tasks:
        add(
            "shape-align-6d",
            "uvs_gym/PA10ShapeAlign6D-v0",
            {},
            "align",
            max_episode_steps=90 if quick else ALIGN_STEPS,
        )
    if "recognition" in tasks:
        for n in DISTRACTORS[:2] if quick else DISTRACTORS:
            for agent in (a for a in RECOGNITION_AGENTS if a in agents):
                runs.append(
                    Run(
                        "recognition",
                        "uvs_gym/PA10ShapeAlign-v0",
                        {**base, "distractors": n},
                        agent,
                        "align",
                        condition=f"{n} look-alikes",
                        max_episode_steps=90 if quick else ALIGN_STEPS,
                    )
                )
    if "robustness" in tasks:
        conditions = CONDITIONS[1:3] if quick else CONDITIONS
        steps: dict[str, int | None] = {"align": ALIGN_STEPS, "position": None}
        for name, kwargs in conditions:
            calibration = "calibration_error" in kwargs
            for env_id, extra, kind in (
                ("uvs_gym/PA10ShapeAlign-v0", {}, "align"),
                ("uvs_gym/MicroPosition-v0", {"zoom": 1.0}, "position"),
            ):
                for agent in agents:
                    if calibration and agent != "ibvs":  # the only agent that reads it
                        continue
                    runs.append(
                        Run(
                            "robustness",
                            env_id,
                            {**base, **extra, **kwargs},
                            agent,
                            kind,
                            condition=name,
                            max_episode_steps=90 if quick else steps[kind],
                        )
                    )
    speed_agents = [a for a in SPEED_AGENTS if a in agents]
    if "speed" in tasks:
        for n_p in (1.0, 4.0) if quick else (0.5, 1.0, 2.0, 3.0, 4.0, 6.0):
            for agent in speed_agents:
                runs.append(
                    Run(
                        "speed",
                        "uvs_gym/PA10Trajectory-v0",
                        {**base, "trajectory": "circle", "n_p": n_p},
                        agent,
                        "trajectory",
                        condition=f"v_mid {30 * n_p:g} px/s",
                        key="circle",
                    )
                )
    idle = [t for t in tasks if not any(r.task == t for r in runs)]
    if idle:
        takes = {
            t: sorted({r.agent for r in build_plan((t,), AGENT_NAMES, features)}) for t in idle
        }
        raise ValueError(
            f"no agent of {list(agents)} runs task(s) {idle}; "
            + "; ".join(f"{t} runs {', '.join(a)}" for t, a in takes.items())
        )
    return runs
