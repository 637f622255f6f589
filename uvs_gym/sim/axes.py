"""Servo-driven axes shared by the PA10 arm and the micro stage.

Each actuated axis gets a velocity servo (a first-order lag on the command, a stiff velocity
loop, saturation at the speed and force limits); an axis a task does not actuate is held at
its configured position by a stiff position servo. Gains follow the axis inertia
(:func:`tune_servos`), so one bandwidth sets every loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def add_servo(
    spec: mujoco.MjSpec,
    joint: str,
    actuated: bool,
    max_speed: float,
    max_force: float,
    hold_range: float,
    lag_s: float,
) -> None:
    """A velocity servo (ctrl = speed, saturated at ``max_speed``) or a position hold on
    ``joint``; gains are placeholders until :func:`tune_servos` runs on the compiled model."""
    act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    act.forcerange = [-max_force, max_force]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    if actuated:
        act.set_to_velocity(kv=1.0)
        act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
        act.dynprm[0] = lag_s
        act.ctrlrange = [-max_speed, max_speed]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    else:
        act.set_to_position(kp=1.0, kv=1.0)
        act.ctrlrange = [-hold_range, hold_range]


def tune_servos(
    model: mujoco.MjModel, q: FloatArray, actuated: Sequence[int], bandwidth: float
) -> None:
    """Set servo gains from the joint-space inertia at pose ``q`` (actuators in joint order):
    velocity loops get kv = bandwidth x M_ii (a 1/bandwidth time constant), position holds a
    critically damped loop at a quarter of that bandwidth."""
    data = mujoco.MjData(model)
    data.qpos[: len(q)] = q
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    for i, m_ii in enumerate(np.diag(full)[: len(q)]):
        if i in actuated:
            kv = bandwidth * m_ii
            model.actuator_gainprm[i, 0] = kv
            model.actuator_biasprm[i, :3] = [0.0, 0.0, -kv]
        else:
            kp = (bandwidth / 4.0) ** 2 * m_ii
            model.actuator_gainprm[i, 0] = kp
            model.actuator_biasprm[i, :3] = [0.0, -kp, -2.0 * np.sqrt(kp * m_ii)]


def _as_slice(indices: NDArray[np.int_]) -> slice | NDArray[np.int_]:
    """``indices`` as the equivalent slice when they are an increasing arithmetic
    progression (a view, no fancy indexing), else unchanged."""
    steps = np.diff(indices)
    if len(indices) and (steps > 0).all() and (steps == steps[:1]).all():
        step = int(steps[0]) if len(steps) else 1
        return slice(int(indices[0]), int(indices[-1]) + 1, step)
    return indices


class ServoAxes:
    """Compiled servo axes in a model: indices, encoders, commands and Jacobians.

    ``names`` are the joints (= actuators) in order, ``actuated`` the 0-based indices driven
    by velocity commands, ``hold`` the positions of all axes (held ones stay there).
    ``axis_names`` are the actuated ones, ``axis_unit`` the unit of their positions.
    """

    axis_unit = "rad"

    def __init__(
        self,
        model: mujoco.MjModel,
        names: Sequence[str],
        actuated: tuple[int, ...],
        hold: FloatArray,
        max_speed: FloatArray,
        limits: FloatArray,
    ) -> None:
        self.model = model
        self.actuated = tuple(actuated)
        self.hold = np.asarray(hold, dtype=float).copy()
        self.qpos_adr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
        self.dof_adr = np.array([model.jnt_dofadr[model.joint(n).id] for n in names])
        self.act_ids = np.array([model.actuator(n).id for n in names])
        self._cols = list(self.actuated)
        # the hot path's indices, as slices where they can be (fancy indexing costs ~1 us)
        self._qpos_actuated = _as_slice(self.qpos_adr[self._cols])
        self._ctrl_actuated = _as_slice(self.act_ids[self._cols])
        self.axis_names = tuple(names[i] for i in self.actuated)
        self.max_speed = np.asarray(max_speed, dtype=float)[self._cols]
        self.limits = np.asarray(limits, dtype=float)[self._cols]
        self._scratch = mujoco.MjData(model)

    @property
    def n_actuated(self) -> int:
        return len(self.actuated)

    def full_q(self, q_actuated: FloatArray) -> FloatArray:
        """All axis positions from the actuated ones and the held ones."""
        q = self.hold.copy()
        q[self._cols] = q_actuated
        return q

    def encoders(self, data: mujoco.MjData) -> FloatArray:
        """Actuated axis positions (a copy)."""
        return data.qpos[self._qpos_actuated].copy()

    def command(self, data: mujoco.MjData, qdot: Sequence[float] | FloatArray) -> None:
        """Send velocity commands to the actuated axes."""
        data.ctrl[self._ctrl_actuated] = qdot

    def reset(self, data: mujoco.MjData, q_actuated: FloatArray) -> None:
        """Put the axes at rest at ``q_actuated`` (held axes at theirs), servos settled."""
        q = self.full_q(q_actuated)
        data.qpos[self.qpos_adr] = q
        data.qvel[self.dof_adr] = 0.0
        data.act[:] = 0.0
        data.ctrl[self.act_ids] = q  # position servos hold q; velocity commands overwritten next
        data.ctrl[self.act_ids[self._cols]] = 0.0

    def point_jacobian(self, data: mujoco.MjData, point: FloatArray, body: int) -> FloatArray:
        """d(world point)/d(actuated q), (3, n), for a point fixed to ``body``."""
        jacp = np.zeros((3, self.model.nv))
        mujoco.mj_jac(self.model, data, jacp, None, point, body)
        return jacp[:, self.dof_adr[self._cols]]

    def screw_jacobian(self, q_actuated: FloatArray, body: int) -> FloatArray:
        """Robot Jacobian (eq. 3.3), (6, n): the screw (V, Omega) of ``body`` in the robot frame,
        V being the velocity of the body point at the robot-frame origin (as eq. 3.22 needs)."""
        d = self._scratch
        d.qpos[self.qpos_adr] = self.full_q(q_actuated)
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_comPos(self.model, d)
        jacp = np.zeros((3, self.model.nv))
        jacr = np.zeros((3, self.model.nv))
        mujoco.mj_jac(self.model, d, jacp, jacr, np.zeros(3), body)
        cols = self.dof_adr[self._cols]
        return np.vstack([jacp[:, cols], jacr[:, cols]])
