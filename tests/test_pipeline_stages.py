"""The pipeline's stages and the agents' settings, one behaviour per test: each test was
written against a hand mutant of the stage's code that the rest of the suite let through
(docs/testing.md, "Pipeline stages: hand mutants")."""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

from agents.controllers import ModelFreeAgent, standard_stages
from agents.estimators import BroydenEstimator, RLSEstimator
from agents.factory import MICRO, PA10, PA10_6DOF, AgentSettings, task_defaults
from agents.flip import AVERAGE_FRAMES, TiltSweep, displacement_basis, frame_limit, outside
from agents.jumps import JumpGuard, JumpMemory, target_step_kind
from agents.laws import GaussNewtonLaw
from agents.pipeline import Frame, ServoState, Stage
from agents.planar import PlanarCarry
from agents.probing import Probing
from agents.screw import (
    GOAL_EVERY,
    GOAL_MAX_FRAMES,
    GOAL_TOL_RAD,
    MAX_GOALS,
    JointGoal,
    PlateFit,
    ScrewEstimator,
)
from agents.subgoal import TurnLimitedGoal
from agents.terms import Predictor
from uvs_gym.profile import ServoingProfile, servoing_profile

J2 = np.array([[2.0, 0.0], [0.0, 4.0]])
TUNING = Path(__file__).resolve().parents[1] / "docs" / "tuning.md"


def _obs(q: Any, s: Any, sd: Any) -> dict[str, np.ndarray]:
    return {
        "observation": np.asarray(q, float),
        "achieved_goal": np.asarray(s, float),
        "desired_goal": np.asarray(sd, float),
    }


# -- agents.factory -----------------------------------------------------------------------


def _glance() -> dict[str, dict[str, str]]:
    """docs/tuning.md's "defaults at a glance": {setting: {column: cell}}."""
    text = TUNING.read_text()
    table = text.split("## The defaults at a glance", 1)[1].split("\n\n")[2]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines()]
    header = rows[0]
    return {r[0].split("`")[1]: dict(zip(header[2:], r[2:], strict=True)) for r in rows[2:]}


def _cell_value(cell: str) -> Any:
    """The value a cell of the table names (``unset: X`` is the field's default X)."""
    words = cell.removeprefix("unset: ").split(" [")[0]
    by = re.search(r"by `micro_l` ([0-9.e+]+)", words)
    if by:
        return float(by.group(1))
    word = words.split()[0].rstrip(",")
    if word in ("None", "True", "False"):
        return {"None": None, "True": True, "False": False}[word]
    if word.startswith('"'):
        return word.strip('"')
    num, _, den = word.partition("/")
    return float(num) / float(den) if den else float(num)


def test_the_defaults_at_a_glance_in_tuning_md_are_the_values_task_defaults_gives() -> None:
    """Every cell of the table in docs/tuning.md (but the micro tracking column, which names
    two zooms) is the value task_defaults gives its case (a default changed in one place only
    fails here)."""
    cases = {}
    for column, env_id in (
        ("PA10 3-DOF", "uvs_gym/PA10ShapeAlign-v0"),
        ("PA10 6-DOF", "uvs_gym/PA10ShapeAlign6D-v0"),
        ("PA10 tracking", "uvs_gym/PA10Trajectory-v0"),
        ("micro 1X", "uvs_gym/MicroPosition-v0"),
    ):
        env = gym.make(env_id)
        assert isinstance(env.action_space, spaces.Box)
        cases[column] = (servoing_profile(env), env.action_space)
        env.close()
    micro, space = cases["micro 1X"]
    cases["micro 4X"] = (dataclasses.replace(micro, zoom=4.0), space)
    glance = _glance()
    assert {"kp", "l", "max_turn_deg", "flip_px", "interaction"} <= set(glance)
    for column, (profile, space) in cases.items():
        settings = task_defaults(profile, space)
        for name, cells in glance.items():
            want, got = _cell_value(cells[column]), getattr(settings, name)
            if isinstance(want, float):
                assert got == pytest.approx(want, rel=5e-3), (column, name)
            else:
                assert got == want, (column, name)


def _arm(features: str | None, axes: int = 6) -> ServoingProfile:
    names = tuple(f"j{i}" for i in range(axes))
    return ServoingProfile("pa10", "align", names, "rad", 1 / 30, 0, features=features)


@pytest.mark.parametrize("features", ["pair-midpoints", "marker", None])
def test_the_plane_point_stages_are_kept_to_features_that_are_points_of_one_plane(
    features: str | None,
) -> None:
    space = spaces.Box(-1.0, 1.0, (6,))
    plane = task_defaults(_arm("plane-points"), space)
    assert plane.planar_points and plane.max_turn_deg == 20.0 and plane.flip_px == 1.5
    other = task_defaults(_arm(features), space)
    assert (other.planar_points, other.max_turn_deg, other.flip_px) == (False, None, None)
    assert other.stages == ("probe", "jump guard", "predictor")
    assert other.kp == PA10_6DOF.kp  # the rest of the 6-DOF table stays


def test_a_zero_velocity_weight_is_a_setting_and_a_negative_one_is_refused() -> None:
    """L = 0 is the optimal law's dead-beat limit (OptimalLaw takes it); L < 0 is no weight."""
    assert dataclasses.replace(PA10, l=0.0).l == 0.0
    with pytest.raises(ValueError, match="AgentSettings l must be a finite number >= 0"):
        dataclasses.replace(PA10, l=-1.0)
    assert isinstance(MICRO[1], AgentSettings)


@pytest.mark.parametrize(
    ("zoom", "case"), [(1.9, "micro-1x"), (2.2, "micro-4x"), (0.75, "micro-1x")]
)
def test_the_micro_table_is_the_zoom_nearest_on_a_log_scale(zoom: float, case: str) -> None:
    """2.2X is nearer 4X than 1X by ratio (1.8x against 2.2x), though nearer 1X in difference."""
    profile = ServoingProfile("micro-stage", "position", ("x", "y"), "m", 1 / 33, 0, zoom=zoom)
    assert task_defaults(profile, spaces.Box(-1.0, 1.0, (2,))).case == case


# -- agents.jumps ---------------------------------------------------------------------------


def test_a_candidate_jump_the_next_step_repeats_is_retracted_as_the_new_velocity() -> None:
    memory = JumpMemory()
    assert target_step_kind(np.array([10.0, 0.0]), memory, 5.0) == "jump"
    np.testing.assert_array_equal(memory.pending_step, [10.0, 0.0])
    assert memory.prev_step is None  # the candidate is not the reference yet
    assert target_step_kind(np.array([10.0, 0.5]), memory, 5.0) == "retracted"
    np.testing.assert_array_equal(memory.prev_step, [10.0, 0.5])
    assert memory.pending_step is None
    # a candidate followed by the motion before it stays a jump; the reference is kept
    assert target_step_kind(np.array([60.0, 0.0]), memory, 5.0) == "jump"
    assert target_step_kind(np.array([10.0, 0.0]), memory, 5.0) == "smooth"
    np.testing.assert_array_equal(memory.prev_step, [10.0, 0.0])


def test_a_target_that_starts_moving_ends_the_hold_at_once_and_is_no_jump() -> None:
    """The target starting at 10 px per frame: the first step is a candidate jump (held still,
    no dynamic term); the second repeats it, so it was a velocity: the hold ends on that frame,
    though the latency is 3 frames, and the jump count goes back to 0."""
    guard = JumpGuard(jump_px=5.0, latency=3)
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(kp=1.0), (guard,), J0=J2)
    q, s = np.zeros(2), np.array([1.0, 1.0])
    agent.reset(_obs(q, s, [0.0, 0.0]))
    agent.act(_obs(q, s, [0.0, 0.0]))
    agent.act(_obs(q, s, [0.0, 0.0]))
    np.testing.assert_array_equal(agent.act(_obs(q, s, [10.0, 0.0])), [0.0, 0.0])
    memory = agent._state.memory["jump guard"]
    assert memory.n_target_jumps == 1 and memory.hold == 2
    u = agent.act(_obs(q, s, [20.0, 0.0]))
    assert memory.n_target_jumps == 0 and memory.hold == 0
    assert np.all(u != 0)  # the law, not the hold


def test_a_feature_jump_restarts_the_estimate_from_its_first_covariance() -> None:
    """RLS moves shrink P; a jump of the features (20 px with no motion) refuses its update
    and resets P to P0, so the next updates weigh as at the start (J is kept)."""
    J0 = np.array([[10.0, 0.0], [0.0, 10.0]])
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(), (JumpGuard(),), J0=J0, P0=np.eye(2))
    q, s = np.zeros(2), 100.0 + np.zeros(2)
    agent.reset(_obs(q, s, [0.0, 0.0]))
    start = agent.estimator.P
    assert start is not None
    for k in range(1, 6):
        q = np.array([k, -0.5 * k * k], float)
        s = J0 @ q + 100.0
        agent.act(_obs(q, s, [0.0, 0.0]))
    learnt = agent.estimator.P
    assert learnt is not None and not np.allclose(learnt, start)  # the moves were learnt from
    J_before = agent.estimator.J
    agent.act(_obs(q, s + 20.0, [0.0, 0.0]))
    assert agent._state.memory["jump guard"].n_feature_jumps == 1
    restarted = agent.estimator.P
    assert restarted is not None
    np.testing.assert_allclose(restarted, start)
    np.testing.assert_array_equal(agent.estimator.J, J_before)


# -- agents.controllers.standard_stages -------------------------------------------------------


def test_the_standard_pipeline_runs_its_stages_in_the_documented_order() -> None:
    """Every stage at once (the screw estimator adds its two): the order of the module
    docstring of agents.controllers; the jump guard before the joint goal (a hold is no time
    to move to a goal), the predictor before the integral, the sub-goal before the sweep."""
    stages = standard_stages(
        ScrewEstimator(),
        action_space=spaces.Box(-1.0, 1.0, (6,)),
        planar_points=True,
        ki=0.5,
        max_turn_deg=20.0,
        flip_px=1.5,
    )
    assert tuple(s.name for s in stages) == (
        "plate fit",
        "probe",
        "planar carry",
        "jump guard",
        "joint goal",
        "predictor",
        "integral",
        "turn-limited goal",
        "tilt sweep",
    )
    negative = standard_stages(RLSEstimator(), J0=np.eye(2), ki=-0.5)  # a gain of either sign
    assert [s.name for s in negative] == ["jump guard", "predictor", "integral"]


# -- agents.screw: PlateFit and JointGoal ------------------------------------------------------


class _Levels(BroydenEstimator):
    """A LevelModel that records what it is fed."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[tuple[np.ndarray, np.ndarray]] = []
        self.moved: list[np.ndarray] = []

    def observe(self, q: Any, s: Any) -> None:
        self.seen.append((np.array(q), np.array(s)))

    def move_to(self, q: Any) -> None:
        self.moved.append(np.array(q))


def test_the_plate_fit_feeds_valid_levels_with_the_encoders_they_show_and_moves_to_now() -> None:
    """Two frames of latency: each valid frame's features go to the model with the encoders
    of two frames before; a frame without valid features is not fed; before every law the
    model moves to the encoders now."""
    agent = ModelFreeAgent(_Levels(), GaussNewtonLaw(), (PlateFit(),), J0=J2, feature_delay=2)
    qs = [np.array([0.1 * k, -0.2 * k]) for k in range(5)]
    agent.reset(_obs(qs[0], [1.0, 1.0], [0.0, 0.0]))
    for k, q in enumerate(qs):
        agent.act(_obs(q, [1.0 + k, 1.0], [0.0, 0.0]), {"features_valid": k != 3})
    model = agent.estimator
    assert isinstance(model, _Levels)
    np.testing.assert_array_equal([q for q, _ in model.seen], [qs[0], qs[0], qs[0], qs[2]])
    np.testing.assert_array_equal([s[0] for _, s in model.seen], [1.0, 2.0, 3.0, 5.0])
    np.testing.assert_array_equal(model.moved, qs)


class _Goals(BroydenEstimator):
    """A GoalModel that names ``goals`` in turn (None: none) and records when it was asked."""

    def __init__(self, goals: list[Any]) -> None:
        super().__init__()
        self.goals = list(goals)
        self.asked: list[np.ndarray] = []

    def joint_goal(self, q: Any, s_goal: Any) -> np.ndarray | None:
        self.asked.append(np.array(q))
        goal = self.goals.pop(0) if self.goals else None
        return None if goal is None else np.array(goal, float)


class _Ended(Stage):
    """Records the frames on which a joint-goal move ended."""

    name = "ended"

    def new_state(self, obs: Any, ep: ServoState) -> list[int]:
        return []

    def after_update(self, f: Frame, ep: ServoState, mine: list[int]) -> None:
        if f.goal_ended:
            mine.append(ep.frame)


def _asked(agent: ModelFreeAgent) -> list[np.ndarray]:
    model = agent.estimator
    assert isinstance(model, _Goals)
    return model.asked


def _goal_run(estimator: Any, frames: int, kp: float = 3.0, sd: Any = None) -> tuple[Any, list]:
    """A plant that integrates the agent's velocity (T = 0.1 s) at a static target."""
    agent = ModelFreeAgent(estimator, GaussNewtonLaw(kp=kp), (JointGoal(), _Ended()), J0=J2, dt=0.1)
    q, actions = np.zeros(2), []
    agent.reset(_obs(q, [1.0, 1.0], [0.0, 0.0]))
    for k in range(frames):
        target = [0.0, 0.0] if sd is None else sd(k)
        u = agent.act(_obs(q, J2 @ q + 1.0, target))
        actions.append((q.copy(), u))
        q = q + 0.1 * u
    return agent, actions


def test_a_joint_goal_is_moved_to_at_the_laws_rate_until_within_tolerance() -> None:
    """The model names a goal on the first frame; the agent moves at Kp (goal - q), ends the
    move within GOAL_TOL_RAD (the frame flags it to the stages after) and servoes on; a goal
    is asked every GOAL_EVERY frames, at most MAX_GOALS are taken."""
    goal = np.array([0.5, -0.25])
    agent, actions = _goal_run(_Goals([goal, goal, goal, goal]), 4 * GOAL_EVERY)
    q0, u0 = actions[0]
    np.testing.assert_allclose(u0, 3.0 * (goal - q0))
    first = actions[:GOAL_EVERY]
    moving = [k for k, (q, u) in enumerate(first) if np.allclose(u, 3.0 * (goal - q))]
    ended = agent._state.memory["ended"]
    assert len(ended) == MAX_GOALS and moving == list(range(ended[0]))  # until it ends
    q_end = actions[ended[0]][0]
    assert np.max(np.abs(goal - q_end)) < GOAL_TOL_RAD
    assert np.max(np.abs(goal - actions[ended[0] - 1][0])) >= GOAL_TOL_RAD
    memory = agent._state.memory["joint goal"]
    assert memory.n_goals == MAX_GOALS
    assert len(_asked(agent)) == MAX_GOALS  # asked on frames 0 and 15, then no more


def test_a_joint_goal_is_asked_every_goal_every_frames_and_only_named_goals_count() -> None:
    agent, _ = _goal_run(_Goals([None, None, [0.1, 0.0]]), 3 * GOAL_EVERY + 1)
    assert len(_asked(agent)) == 4  # frames 0, 15, 30, 45
    assert agent._state.memory["joint goal"].n_goals == 1


def test_a_joint_goal_move_that_does_not_arrive_is_given_up_after_its_frames() -> None:
    """A goal the plant never reaches (the encoders do not follow): the move is given up
    after GOAL_MAX_FRAMES frames."""
    agent = ModelFreeAgent(
        _Goals([[1.0, 1.0]]), GaussNewtonLaw(), (JointGoal(), _Ended()), J0=J2, dt=0.1
    )
    agent.reset(_obs([0, 0], [1.0, 1.0], [0.0, 0.0]))
    for _ in range(GOAL_MAX_FRAMES + 2):
        agent.act(_obs([0, 0], [1.0, 1.0], [0.0, 0.0]))
    assert agent._state.memory["ended"] == [GOAL_MAX_FRAMES]


def test_no_joint_goal_on_a_moving_target_or_a_target_jump() -> None:
    """The target moving (frames 1-20) and jumping (frame 30): no goal asked then."""
    guard = JumpGuard(jump_px=5.0)
    agent = ModelFreeAgent(_Goals([]), GaussNewtonLaw(), (guard, JointGoal()), J0=J2, dt=0.1)
    agent.reset(_obs([0, 0], [1.0, 1.0], [0.0, 0.0]))
    for k in range(46):
        sd = [0.1 * min(k, 20), 0.0] if k < 30 else [52.0, 0.0]
        agent.act(_obs([0, 0], [1.0, 1.0], sd))
    assert agent._state.memory["jump guard"].n_target_jumps == 1
    assert len(_asked(agent)) == 2  # frames 0 and 45, not 15 (moving) or 30 (jump)


def test_the_screw_stages_need_the_models_methods() -> None:
    for stage, kind in ((PlateFit(), "LevelModel"), (JointGoal(), "GoalModel")):
        agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(), (stage,), J0=J2)
        with pytest.raises(ValueError, match=f"needs an estimator with {kind}'s methods"):
            agent.reset(_obs([0, 0], [1.0, 1.0], [0.0, 0.0]))


def test_after_a_retracted_jump_the_predictor_extrapolates_the_new_velocity() -> None:
    """The target starts at 10 px per frame: on the second step (the candidate retracted) the
    predictor extrapolates from the candidate, the new velocity, not from the rest before it:
    at constant velocity the law's dynamic term is the velocity itself, -v / T."""
    dt = 0.1
    stages = (JumpGuard(jump_px=5.0), Predictor())
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(kp=1.0), stages, J0=J2, dt=dt)
    q, s = np.zeros(2), np.array([1.0, 1.0])
    for k, x in enumerate([0.0, 0.0, 10.0, 20.0]):
        if k == 0:
            agent.reset(_obs(q, s, [x, 0.0]))
        u = agent.act(_obs(q, s, [x, 0.0]))
    e, v = s - [20.0, 0.0], np.array([10.0, 0.0])
    np.testing.assert_allclose(u, -np.linalg.solve(J2, e - v))  # e + (de/dt) T, de/dt = -v/T


def test_the_predictor_extrapolates_an_accelerating_targets_next_step() -> None:
    """Steps of 1 then 2 px per frame: the law's dynamic term is the next step extrapolated
    from the last two, -(2 x 2 - 1) / T, not the last one."""
    dt = 0.1
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(kp=1.0), (Predictor(),), J0=J2, dt=dt)
    q, s = np.zeros(2), np.array([1.0, 1.0])
    for k, x in enumerate([0.0, 1.0, 3.0]):
        if k == 0:
            agent.reset(_obs(q, s, [x, 0.0]))
        u = agent.act(_obs(q, s, [x, 0.0]))
    e = s - [3.0, 0.0]
    np.testing.assert_allclose(u, -np.linalg.solve(J2, e - [3.0, 0.0]))


# -- agents.subgoal.TurnLimitedGoal -----------------------------------------------------------


def _square(turn_deg: float, shift: float = 0.0) -> np.ndarray:
    """Four points, a square of half-width 50 about (200, 200), turned and shifted in x."""
    a = np.deg2rad(turn_deg)
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * 50.0
    R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    return (corners @ R.T + 200.0 + [shift, 0.0]).ravel()


def test_the_sub_goal_is_turned_from_the_features_predicted_over_the_latency() -> None:
    """One frame of latency and a joint step that turns the points by 30 deg more (J = I):
    the goal is turned to within max_turn of the features predicted now (90 deg from s*),
    not of those seen (60 deg)."""
    sd, seen, now = _square(0.0), _square(60.0), _square(90.0)
    stages = (Predictor(), TurnLimitedGoal(30.0))
    agent = ModelFreeAgent(
        BroydenEstimator(), GaussNewtonLaw(kp=1.0), stages, J0=np.eye(8), feature_delay=1
    )
    agent.reset(_obs(np.zeros(8), seen, sd))
    agent.act(_obs(np.zeros(8), seen, sd))
    u = agent.act(_obs(now - seen, seen, sd))  # theta_k - theta_{k-1} moves s to ``now``
    np.testing.assert_allclose(u, -(now - _square(60.0)), atol=1e-9)


# -- agents.flip.TiltSweep ----------------------------------------------------------------


NON_AFFINE = np.array([3.0, 0.0, -3.0, 0.0, 3.0, 0.0, -3.0, 0.0])  # no affine map explains it


class _GoalEndsAt(Stage):
    """Flags the frame ``at`` as the end of a joint-goal move."""

    name = "goal ends"

    def __init__(self, at: int) -> None:
        self.at = at

    def after_update(self, f: Frame, ep: ServoState, mine: None) -> None:
        f.goal_ended = ep.frame == self.at
        return None


def _sweep_agent(*stages: Stage) -> ModelFreeAgent:
    J = np.random.default_rng(3).normal(0.0, 50.0, (8, 6))
    return ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(), (*stages, TiltSweep(1.0)), J0=J)


def test_the_watch_starts_afresh_where_a_joint_goal_move_ended() -> None:
    """A wholly non-affine error at a static target triggers the sweep after AVERAGE_FRAMES
    frames; a joint-goal move ending on frame 10 restarts the count there."""
    sd = _square(0.0)
    for ends, first in ((-1, AVERAGE_FRAMES - 1), (10, 10 + AVERAGE_FRAMES - 1)):
        agent = _sweep_agent(_GoalEndsAt(ends))
        agent.reset(_obs(np.zeros(6), sd + NON_AFFINE, sd))
        phases = []
        for _ in range(30):
            agent.act(_obs(np.zeros(6), sd + NON_AFFINE, sd))
            phases.append(agent._state.memory["tilt sweep"].phase)
        assert phases.index("sweep") == first


def test_no_mirror_is_watched_for_on_a_moving_target() -> None:
    sd = _square(0.0)
    agent = _sweep_agent()
    agent.reset(_obs(np.zeros(6), sd + NON_AFFINE, sd))
    for k in range(30):
        agent.act(_obs(np.zeros(6), sd + NON_AFFINE + 0.01 * k, sd + 0.01 * k))
    flip = agent._state.memory["tilt sweep"]
    assert flip.phase == "watch" and len(flip.errors) == 1  # the first frame: no step yet


def test_the_watch_reads_the_error_at_the_features_predicted_over_the_latency() -> None:
    """One frame of latency and a joint step: the non-affine part is taken of the predicted
    error in the displacement basis of the predicted points, as the law will see them."""
    sd = _square(0.0)
    J = np.random.default_rng(3).normal(0.0, 50.0, (8, 6))
    agent = ModelFreeAgent(
        BroydenEstimator(),
        GaussNewtonLaw(),
        (Predictor(), TiltSweep(1.0)),
        J0=J,
        feature_delay=1,
    )
    s, dq = sd + NON_AFFINE, np.full(6, 0.1)
    agent.reset(_obs(np.zeros(6), s, sd))
    agent.act(_obs(np.zeros(6), s, sd))
    agent.act(_obs(dq, s, sd))
    s_hat = s + J @ dq
    na = np.linalg.norm(outside(displacement_basis(s_hat, True), s_hat - sd))
    assert agent._state.memory["tilt sweep"].na[-1] == pytest.approx(na, rel=1e-9)


# -- agents.controllers.ModelFreeAgent: the frame and the update ------------------------------


def test_across_a_dropped_frame_the_targets_velocity_is_its_step_over_the_time_elapsed() -> None:
    """A target at 2 px per frame, frame 3 without valid features: the feed-forward law (with
    the predictor's extrapolation) sees the same velocity before and after the gap, -v / T."""
    dt, v = 0.1, np.array([2.0, 0.0])
    law = GaussNewtonLaw(kp=1.0, feedforward=True)
    agent = ModelFreeAgent(RLSEstimator(), law, (Predictor(),), J0=J2, dt=dt)
    q, s = np.zeros(2), np.array([1.0, 1.0])
    agent.reset(_obs(q, s, [0.0, 0.0]))
    for k in range(7):
        sd = k * v
        u = agent.act(_obs(q, s, sd), {"features_valid": k != 3})
        dynamic = 0.0 if k in (0, 3) else -v / dt
        np.testing.assert_allclose(u, -np.linalg.solve(J2, (s - sd) + dynamic), err_msg=f"{k}")


def _estimate_after(features: list[Any], valid: list[bool], *stages: Stage) -> np.ndarray:
    """Broyden's estimate after frames of a linear plant (true J = 3 J2), from J0 = J2."""
    agent = ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(), stages, J0=J2)
    qs = [np.array([0.0, 0.0]), [0.2, 0.0], [0.2, 0.3], [0.5, 0.1], [0.6, 0.4]]
    agent.reset(_obs(qs[0], 3 * J2 @ qs[0], [0.0, 0.0]))
    for q, s, ok in zip(qs, features, valid, strict=True):
        agent.act(_obs(q, 3 * J2 @ q if s is None else s, [0.0, 0.0]), {"features_valid": ok})
    return agent.estimator.J


def test_the_features_of_a_frame_without_valid_ones_are_never_read() -> None:
    """Frame 2 invalid: whatever features it carries (held ones, or garbage), the estimate
    after frame 3 is the same: the secant spans frames 1 to 3."""
    held = 3 * J2 @ np.array([0.2, 0.0])
    valid = [True, True, False, True, True]
    a = _estimate_after([None, None, held, None, None], valid)
    b = _estimate_after([None, None, np.array([1e3, -1e3]), None, None], valid)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, J2)  # it learnt


class _DeadBand(Stage):
    """Hands the law no error below 1e3 px (before the update): the estimator's data stay."""

    name = "dead band"

    def before_update(self, f: Frame, ep: ServoState, mine: None) -> None:
        f.e = np.where(np.abs(f.e) < 1e3, 0.0, f.e)
        return None


def test_a_stage_changing_the_laws_error_leaves_the_secants_of_the_features_as_seen() -> None:
    plain = _estimate_after([None] * 5, [True] * 5)
    banded = _estimate_after([None] * 5, [True] * 5, _DeadBand())
    np.testing.assert_array_equal(plain, banded)
    assert not np.allclose(plain, J2)


# -- agents.planar.PlanarCarry ----------------------------------------------------------------


def test_the_planar_carry_ignores_the_features_of_a_frame_without_valid_ones() -> None:
    """A frame without valid features carrying points turned by 40 deg: the estimate is not
    carried to them (and is carried to a valid frame's turned points)."""
    J = np.random.default_rng(5).normal(0.0, 20.0, (8, 3))
    agent = ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(), (PlanarCarry(),), J0=J)
    sd, q = _square(0.0), np.zeros(3)
    agent.reset(_obs(q, _square(0.0), sd))
    agent.act(_obs(q, _square(0.0), sd))
    kept = agent.estimator.J
    agent.act(_obs(q, _square(40.0), sd), {"features_valid": False})
    np.testing.assert_array_equal(agent.estimator.J, kept)
    agent.act(_obs(q, _square(40.0), sd))
    assert not np.allclose(agent.estimator.J, kept)


def test_the_sweep_takes_the_agents_camera_period_and_needs_point_features() -> None:
    """The sweep's frame limit is that of the agent's T (0.1 s here, not 1/30 s); features
    that are not (x, y) pairs are refused when the episode starts."""
    J = np.random.default_rng(3).normal(0.0, 50.0, (8, 6))
    agent = ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(), (TiltSweep(1.0),), J0=J, dt=0.1)
    agent.reset(_obs(np.zeros(6), _square(0.0), _square(0.0)))
    assert agent._state.memory["tilt sweep"].limit == frame_limit(0.1) != frame_limit(1 / 30)
    odd = ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(), (TiltSweep(1.0),), J0=J[:7])
    with pytest.raises(ValueError, match="the tilt sweep needs point features"):
        odd.reset(_obs(np.zeros(6), np.zeros(7), np.zeros(7)))


def test_the_planar_carry_takes_up_the_estimate_where_the_probe_starts_it() -> None:
    """Probing first: the carry starts on the frame the probe hands over its J0 (about the
    features of that frame) and follows the points from there."""

    def plant(q: np.ndarray) -> np.ndarray:  # a shift in x, y and a turn of the square
        a = q[2]
        corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * 50.0
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        return (corners @ R.T + 200.0 + 100.0 * q[:2]).ravel()

    dt = 0.1
    probe = Probing(np.array([0.3, 0.3, 0.3]), move_frames=2, settle_frames=1)
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(), (probe, PlanarCarry()), dt=dt)
    q, sd = np.zeros(3), _square(0.0)
    agent.reset(_obs(q, plant(q), sd))
    for _ in range(30):
        s = plant(q)
        q = q + dt * agent.act(_obs(q, s, sd))
    assert agent._state.started
    np.testing.assert_array_equal(agent._state.memory["planar carry"].s, s)
