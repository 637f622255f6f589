"""The PA10-7C model: geometry, gravity compensation, velocity servos, locked joints."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from uvs_gym.sim.pa10 import JOINTS, PA10
from uvs_gym.sim.scene import DARK, Plate, build_pa10_scene
from uvs_gym.sim.shapes import three_concavity_shape

ACTUATED = (1, 3, 5)
HOLD = np.deg2rad([10.0, -50.9, 5.0, 97.6, -5.0, -46.7, 3.0])


@pytest.fixture(scope="module")
def arm() -> tuple[mujoco.MjModel, PA10]:
    scene = build_pa10_scene((Plate(three_concavity_shape(), DARK),), ACTUATED, HOLD)
    return scene.model, PA10(scene.model, ACTUATED, HOLD)


def test_geometry_and_limits(arm: tuple[mujoco.MjModel, PA10]) -> None:
    model, robot = arm
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)  # zero pose: the arm points straight up
    flange = data.xpos[model.body("flange").id]
    np.testing.assert_allclose(flange, [0, 0, 0.317 + 0.45 + 0.48 + 0.07], atol=1e-12)
    limits = np.rad2deg(model.jnt_range[:, 1])
    np.testing.assert_allclose(limits, [177, 94, 174, 137, 255, 165, 255])
    arm_mass = model.body_subtreemass[model.body("link1").id]
    assert 28.0 < arm_mass < 45.0  # the PA10-7C arm weighs about 35 kg (plus its base)
    np.testing.assert_allclose(robot.max_speed, [1.0, 2.0, 2 * np.pi])


def test_gravity_compensated_arm_holds_still(arm: tuple[mujoco.MjModel, PA10]) -> None:
    model, robot = arm
    data = mujoco.MjData(model)
    robot.reset(data, HOLD[list(ACTUATED)])
    mujoco.mj_step(model, data, nstep=int(10.0 / model.opt.timestep))  # 10 s, zero command
    np.testing.assert_allclose(data.qpos[:7], HOLD, atol=1e-6)


def test_velocity_servo_lag_saturation_and_locked_joints(
    arm: tuple[mujoco.MjModel, PA10],
) -> None:
    model, robot = arm
    data = mujoco.MjData(model)
    robot.reset(data, HOLD[list(ACTUATED)])
    command = np.array([0.2, -0.4, 0.8])
    robot.command(data, command)
    mujoco.mj_step(model, data, nstep=int(0.005 / model.opt.timestep))
    qdot = data.qvel[robot.dof_adr[list(ACTUATED)]]
    assert np.all(np.abs(qdot) < 0.5 * np.abs(command))  # a lag: not there after 5 ms
    mujoco.mj_step(model, data, nstep=int(0.2 / model.opt.timestep))
    qdot = data.qvel[robot.dof_adr[list(ACTUATED)]]
    np.testing.assert_allclose(qdot, command, rtol=0.02)  # ... but there after 0.2 s
    locked = [i for i in range(len(JOINTS)) if i not in ACTUATED]
    np.testing.assert_allclose(data.qpos[locked], HOLD[locked], atol=2e-3)
    robot.command(data, np.array([50.0, 0.0, 0.0]))  # beyond the 1 rad/s limit of S2
    mujoco.mj_step(model, data, nstep=int(0.3 / model.opt.timestep))
    assert data.qvel[robot.dof_adr[1]] == pytest.approx(1.0, rel=0.02)


def test_screw_jacobian_matches_finite_differences(arm: tuple[mujoco.MjModel, PA10]) -> None:
    """The robot Jacobian of eq. 3.3: V of the body point at the origin, and Omega."""
    model, robot = arm
    data = mujoco.MjData(model)
    body = model.body("plate").id
    q = HOLD[list(ACTUATED)]
    jac = robot.screw_jacobian(q, body)

    def pose(qa: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        data.qpos[:7] = robot.full_q(qa)
        mujoco.mj_kinematics(model, data)
        return data.xpos[body].copy(), data.xmat[body].reshape(3, 3).copy()

    p0, r0 = pose(q)
    h = 1e-6
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = h
        p1, r1 = pose(q + dq)
        omega_hat = (r1 - r0) @ r0.T / h
        omega = np.array([omega_hat[2, 1], omega_hat[0, 2], omega_hat[1, 0]])
        v_origin = (p1 - p0) / h - np.cross(omega, p0)  # velocity of the point at the origin
        np.testing.assert_allclose(jac[:, i], np.concatenate([v_origin, omega]), atol=1e-5)


def test_the_drawn_plate_is_its_outline_thinned_within_tolerance() -> None:
    shape = three_concavity_shape()
    tol = 1e-5
    _, full_faces = shape.mesh()
    verts, faces = shape.mesh(tol)
    assert len(faces) * 3 < len(full_faces)  # far fewer triangles to draw
    ring = verts[: (len(verts) - 2) // 2, :2]  # the front ring, in outline order
    index = [int(np.flatnonzero((shape.outline == p).all(axis=1))[0]) for p in ring]
    assert index == sorted(index)  # a subset of the outline's own points, in order
    a, b = ring, np.roll(ring, -1, axis=0)  # every outline point within tol of a chord
    ab = b - a
    t = np.clip(((shape.outline[:, None] - a) * ab).sum(2) / (ab * ab).sum(1), 0.0, 1.0)
    gap = np.linalg.norm(shape.outline[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)
    assert gap.max() <= tol * 1.001


def test_the_plate_is_simulated_from_its_full_outline_and_drawn_from_the_thin_one() -> None:
    from uvs_gym.sim.scene import HIDDEN_GROUP

    scene = build_pa10_scene((Plate(three_concavity_shape(), DARK),), ACTUATED, HOLD)
    m = scene.model
    full, drawn = m.geom("three_concavity"), m.geom("three_concavity_drawn")
    assert full.group[0] == HIDDEN_GROUP and drawn.group[0] < 3  # mjvOption shows 0-2
    assert drawn.bodyid[0] == full.bodyid[0] == scene.plate_body
    assert m.body_mass[scene.plate_body] == 0.4  # the drawn copy adds no mass
    assert m.mesh_facenum[drawn.dataid[0]] * 3 < m.mesh_facenum[full.dataid[0]]


@pytest.mark.parametrize("actuated", [(1, 3, 5), (0, 1, 2), (4,), (0, 2, 3)])
def test_encoders_and_commands_address_the_actuated_joints(actuated: tuple[int, ...]) -> None:
    scene = build_pa10_scene((Plate(three_concavity_shape(), DARK),), actuated, HOLD)
    robot = PA10(scene.model, actuated, HOLD)
    data = mujoco.MjData(scene.model)
    data.qpos[:] = np.arange(scene.model.nq) * 0.1
    np.testing.assert_array_equal(robot.encoders(data), data.qpos[robot.qpos_adr[list(actuated)]])
    reading = robot.encoders(data)
    reading += 1.0  # a copy, not a view of the state
    assert data.qpos[robot.qpos_adr[actuated[0]]] == actuated[0] * 0.1
    robot.command(data, [0.5 + i for i in range(len(actuated))])
    np.testing.assert_array_equal(
        data.ctrl[robot.act_ids[list(actuated)]], 0.5 + np.arange(len(actuated))
    )
    others = np.setdiff1d(np.arange(7), actuated)
    assert not np.isin(data.ctrl[robot.act_ids[others]], 0.5 + np.arange(len(actuated))).any()


def test_a_thinned_outline_is_found_among_its_points_by_copy_or_else_by_nearest() -> None:
    from uvs_gym.sim.shapes import _indices_of

    points = three_concavity_shape().outline
    picked = np.array([40, 7, 900, 7, 1500])  # unordered, one twice
    copies = points[picked].astype(np.float32)
    np.testing.assert_array_equal(_indices_of(points, copies), np.sort(picked))
    nudged = copies + np.float32(3e-6)  # no longer copies: the nearest rows
    nearest = np.linalg.norm(points[None] - nudged[:, None], axis=2).argmin(axis=1)
    np.testing.assert_array_equal(_indices_of(points, nudged), np.sort(nearest))
