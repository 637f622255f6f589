"""The narrow task interface: a task runs on a context without an env, and the env keeps the
kinematics current with one pass per frame."""

from __future__ import annotations

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import uvs_gym
from uvs_gym.envs.micro import STAGE_ANGLE_MAX_DEG
from uvs_gym.envs.micro_position import MicroPositionTask
from uvs_gym.envs.task import TaskContext


def _fake_context(model: mujoco.MjModel, data: mujoco.MjData, seed: int) -> TaskContext:
    rng = np.random.default_rng(seed)

    def no_sensor(*_: object) -> None:
        raise AssertionError("a model-mode reset of this task needs no sensor")

    return TaskContext(
        model, data, lambda: rng, lambda: mujoco.mj_kinematics(model, data), no_sensor, no_sensor
    )


def test_a_task_resets_and_steps_on_a_fake_context() -> None:
    """MicroPosition's task on a hand-made context: the stage angle and start come from the
    context's generator, the tip lands on the drawn pixel, the zoom schedule reports its
    ratio, all without an env."""
    task = MicroPositionTask(1.0, [(0.05, 2.0)], np.array([50.0, 50.0]))
    model = task.scene.model
    data = mujoco.MjData(model)
    task.reset(_fake_context(model, data, 3), {})
    replay = np.random.default_rng(3)
    angle = np.deg2rad(replay.uniform(-STAGE_ANGLE_MAX_DEG, STAGE_ANGLE_MAX_DEG))
    start = replay.uniform(*task.start_region())
    mujoco.mj_kinematics(model, data)
    assert task.camera.angle == pytest.approx(angle)
    np.testing.assert_allclose(task.true_features(data), start, atol=0.05)  # 50 nm encoders
    ctx = _fake_context(model, data, 3)
    assert task.on_frame(ctx) is None  # t = 0: no change yet
    data.time = 0.06
    assert task.on_frame(ctx) == 2.0 and task.camera.zoom == 2.0


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
@pytest.mark.parametrize("features", ["model", "pixels"])
def test_one_kinematics_pass_per_frame(
    env_id: str, features: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    env = gym.make(env_id, features=features)
    env.reset(seed=0)
    calls = []
    kinematics = mujoco.mj_kinematics
    monkeypatch.setattr(mujoco, "mj_kinematics", lambda m, d: calls.append(1) or kinematics(m, d))
    for _ in range(3):
        env.step(np.zeros(env.action_space.shape, np.float32))
    assert len(calls) == 3, len(calls)
    env.close()
