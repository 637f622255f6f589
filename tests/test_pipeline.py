"""The model-free agents' pipeline (agents.pipeline): stages, their order and their effect."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import agents
from agents.controllers import ModelFreeAgent
from agents.estimators import BroydenEstimator, RLSEstimator
from agents.jumps import JumpGuard
from agents.laws import GaussNewtonLaw
from agents.pipeline import Frame, ServoState, Stage
from agents.probing import Probing
from agents.terms import Integral, Predictor

SIX_DOF = "uvs_gym/PA10ShapeAlign6D-v0"
J = np.array([[2.0, 0.0], [0.0, 4.0]])


def _obs(q: Any, s: Any, sd: Any = (0.0, 0.0)) -> dict[str, np.ndarray]:
    return {
        "observation": np.asarray(q, float),
        "achieved_goal": np.asarray(s, float),
        "desired_goal": np.asarray(sd, float),
    }


class _Tally(Stage):
    """Counts its hooks; returns ``action`` from after_update when given."""

    name = "tally"

    def __init__(self, action: np.ndarray | None = None) -> None:
        self.action = action

    def new_state(self, obs: Any, ep: ServoState) -> dict[str, int]:
        return {"before": 0, "after": 0}

    def before_update(self, f: Frame, ep: ServoState, mine: dict[str, int]) -> None:
        mine["before"] += 1

    def after_update(self, f: Frame, ep: ServoState, mine: dict[str, int]) -> np.ndarray | None:
        mine["after"] += 1
        return self.action


def test_a_pipeline_of_no_stages_is_the_law_on_the_error_as_seen() -> None:
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(kp=0.5), (), J0=J)
    agent.reset(_obs([0, 0], [2.0, 8.0]))
    np.testing.assert_allclose(agent.act(_obs([0, 0], [2.0, 8.0])), [-0.5, -1.0])


def test_each_stage_keeps_its_memory_by_name_and_an_action_ends_the_frame() -> None:
    stop = np.array([0.25, -0.25])
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(kp=0.5), (_Tally(stop),), J0=J)
    agent.reset(_obs([0, 0], [2.0, 8.0]))
    for _ in range(3):
        np.testing.assert_array_equal(agent.act(_obs([0, 0], [2.0, 8.0])), stop)
    assert agent._state.memory["tally"] == {"before": 3, "after": 3}


def test_the_pipeline_is_checked_when_the_agent_is_built() -> None:
    law = GaussNewtonLaw()
    with pytest.raises(ValueError, match="give J0, or a Probing stage"):
        ModelFreeAgent(RLSEstimator(), law, ())
    with pytest.raises(ValueError, match="J0 is given: the pipeline must not probe"):
        ModelFreeAgent(RLSEstimator(), law, (Probing(np.ones(2)),), J0=J)
    with pytest.raises(ValueError, match="distinct names"):
        ModelFreeAgent(RLSEstimator(), law, (_Tally(), _Tally()), J0=J)
    with pytest.raises(ValueError, match="Stage objects"):
        ModelFreeAgent(RLSEstimator(), law, ("probe",), J0=J)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="law must have command"):
        ModelFreeAgent(RLSEstimator(), object(), (), J0=J)  # type: ignore[arg-type]


def test_the_predictor_feeds_the_law_the_features_predicted_over_the_latency() -> None:
    """Two frames of latency: the law sees s_k + J (theta_k - theta_{k-2})."""
    agent = ModelFreeAgent(
        BroydenEstimator(), GaussNewtonLaw(kp=1.0), (Predictor(),), J0=J, feature_delay=2
    )
    plain = ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(kp=1.0), (), J0=J, feature_delay=2)
    qs = ([0.0, 0.0], [0.1, 0.0], [0.2, 0.1])
    for a in (agent, plain):
        a.reset(_obs(qs[0], [1.0, 1.0]))
    for q in qs:
        u, u_plain = agent.act(_obs(q, [1.0, 1.0])), plain.act(_obs(q, [1.0, 1.0]))
    e_hat = np.array([1.0, 1.0]) + J @ (np.array(qs[2]) - qs[0])
    np.testing.assert_allclose(u, -np.linalg.solve(J, e_hat))
    np.testing.assert_allclose(u_plain, -np.linalg.solve(J, [1.0, 1.0]))


def test_the_integral_adds_ki_times_the_error_integrated_over_the_frames() -> None:
    dt, ki = 0.1, 2.0
    agent = ModelFreeAgent(BroydenEstimator(), GaussNewtonLaw(kp=1.0), (Integral(ki),), J0=J, dt=dt)
    agent.reset(_obs([0, 0], [1.0, 2.0]))
    for k in range(1, 4):
        u = agent.act(_obs([0, 0], [1.0, 2.0]))
        e = np.array([1.0, 2.0])
        np.testing.assert_allclose(u, -np.linalg.solve(J, e + ki * k * dt * e))
    with pytest.raises(ValueError, match="ki must be a finite non-zero gain"):
        Integral(0.0)


def test_the_jump_guard_holds_still_over_the_latency_after_a_target_jump() -> None:
    guard = JumpGuard(jump_px=5.0, latency=2)
    agent = ModelFreeAgent(RLSEstimator(), GaussNewtonLaw(kp=1.0), (guard,), J0=J)
    agent.reset(_obs([0, 0], [1.0, 1.0]))
    agent.act(_obs([0, 0], [1.0, 1.0]))
    held = [agent.act(_obs([0, 0], [1.0, 1.0], [30.0, 0.0])) for _ in range(2)]
    np.testing.assert_array_equal(held, np.zeros((2, 2)))
    assert agent._state.memory["jump guard"].n_target_jumps == 1
    assert np.any(agent.act(_obs([0, 0], [1.0, 1.0], [30.0, 0.0])) != 0)  # servoing again


def _stage_names(agent: Any) -> tuple[str, ...]:
    return tuple(stage.name for stage in agent.stages)


def test_the_six_dof_setup_runs_every_stage_and_each_one_acts() -> None:
    """The factory's 6-DOF pipeline, and that dropping any one of its stages changes what the
    agent does within the first 10 s of an episode (no stage is dead weight)."""
    env = gym.make(SIX_DOF)
    full = agents.make("rls-gauss-newton", env)
    names = _stage_names(full)
    assert names == (
        "probe",
        "planar carry",
        "jump guard",
        "predictor",
        "turn-limited goal",
        "tilt sweep",
    )
    assert _stage_names(agents.make("screw-gauss-newton", env)) == (
        "plate fit",
        "probe",
        "jump guard",
        "joint goal",
        "predictor",
        "turn-limited goal",
        "tilt sweep",
    )

    def actions(agent: ModelFreeAgent, seed: int, frames: int) -> np.ndarray:
        obs, info = env.reset(seed=seed)
        agent.reset(obs, info)
        out = []
        for _ in range(frames):
            a = agent.act(obs, info)
            out.append(a)
            obs, _, term, trunc, info = env.step(a)
            if term or trunc:
                break
        return np.array(out)

    # seed 2 reaches every stage within 300 frames: the probe ends at frame 41, the tilt
    # sweep starts at 161, the jump guard's first feature-jump restart is at 274
    reference = actions(full, 2, 300)
    for dropped in names:
        keep = tuple(s for s in full.stages if s.name != dropped)
        if dropped == "probe":
            continue  # without J0 a pipeline must probe (checked above)
        b = actions(full.with_stages(keep), 2, 300)
        same = reference.shape == b.shape and np.array_equal(reference, b)
        assert not same, f"dropping {dropped!r} changed nothing"
    env.close()


def test_the_dead_band_example_holds_still_inside_its_band() -> None:
    """docs/examples/deadband_stage.py: a user's stage added to a made agent's pipeline."""
    import importlib.util
    import sys
    from pathlib import Path

    path = Path(__file__).parent.parent / "docs" / "examples" / "deadband_stage.py"
    spec = importlib.util.spec_from_file_location("deadband_stage", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    env = gym.make("uvs_gym/MicroPosition-v0", terminate_on_success=False)
    made = agents.make("rls-gauss-newton", env)
    agent = made.with_stages((*made.stages, module.DeadBand(band_px=0.5)))
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    held = 0
    for _ in range(150):
        u = agent.act(obs, info)
        now = agent._state.memory["dead band"].frames
        if now > held:  # a frame in the band: no motion
            np.testing.assert_array_equal(u, 0.0)
        held = now
        obs, _, _, _, info = env.step(u)
    assert 0 < held < 150 and info["error_px"] < 0.5
    env.close()
