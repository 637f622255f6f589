"""The Mitsubishi PA10-7C arm: one MjSpec builder and a thin robot wrapper.

Geometry (DESIGN.md §4): shoulder height 0.317 m, upper arm 0.45 m, forearm 0.48 m, wrist to
flange 0.07 m; joints S1 S2 S3 E1 E2 W1 W2 alternate vertical (roll) and pitch axes, and in the
upright zero pose every pitch axis is the robot y axis, so joints 2, 4, 6 move the tool in the
robot xz-plane (thesis 5.1.1). Each actuated joint has a joint-velocity servo (first-order lag on
the command, a stiff velocity loop, saturation at the joint speed and torque limits); joints a
task does not actuate are held at their configured angles by stiff position servos. Gravity is
compensated, as on the real controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Joint:
    """One PA10 joint: axis in its body frame, limits, servo and link data."""

    name: str
    axis: tuple[float, float, float]
    limit_deg: float
    max_speed: float  # rad/s
    max_torque: float  # N m
    armature: float  # reflected rotor inertia, kg m^2
    offset: float  # position of this joint along the arm from the previous one, m
    link_length: float  # length of the link this joint drives (visual capsule), m
    link_radius: float
    link_mass: float  # kg


# Link lengths sum to 0.317 + 0.45 + 0.48 + 0.07 (S3 and E2 sit inside the upper arm / forearm).
JOINTS: tuple[Joint, ...] = (
    Joint("S1", (0, 0, 1), 177.0, 1.0, 232.0, 1.2, 0.0, 0.317, 0.09, 9.8),
    Joint("S2", (0, 1, 0), 94.0, 1.0, 232.0, 1.2, 0.317, 0.20, 0.075, 7.5),
    Joint("S3", (0, 0, 1), 174.0, 2.0, 100.0, 0.5, 0.20, 0.25, 0.065, 4.5),
    Joint("E1", (0, 1, 0), 137.0, 2.0, 100.0, 0.5, 0.25, 0.20, 0.06, 3.5),
    Joint("E2", (0, 0, 1), 255.0, 2 * np.pi, 14.7, 0.05, 0.20, 0.28, 0.05, 2.5),
    Joint("W1", (0, 1, 0), 165.0, 2 * np.pi, 14.7, 0.05, 0.28, 0.0, 0.045, 1.5),
    Joint("W2", (0, 0, 1), 255.0, 2 * np.pi, 14.7, 0.05, 0.0, 0.07, 0.04, 0.6),
)
FLANGE_OFFSET = 0.07  # W2 axis point to tool flange, m
# The thesis's xz-plane configuration (5.1.1): joints 2, 4, 6 actuated, the others locked at 0,
# starting with the tool upright at 1 m height in front of the camera axis.
XZ_JOINTS = (1, 3, 5)
XZ_START_Q = np.deg2rad([0.0, -50.9, 0.0, 97.6, 0.0, -46.7, 0.0])
LIGHT_GREY = (0.86, 0.86, 0.82, 1.0)  # the real PA10 is light-coloured


def add_pa10(
    spec: mujoco.MjSpec,
    actuated: tuple[int, ...],
    hold: FloatArray,
    lag_s: float = 0.01,
) -> mujoco.MjsBody:
    """Add the arm to ``spec`` at the world origin; return the flange body (attach tools there).

    ``actuated`` are 0-based joint indices with velocity servos (ctrl in rad/s), the others are
    position-held at ``hold`` (7 angles, rad). ``lag_s`` is the time constant of the command
    filter. Servo gains are placeholders until :func:`tune_servos` runs on the compiled model.
    """
    if len(hold) != len(JOINTS):
        raise ValueError(f"hold must give {len(JOINTS)} joint angles, got {len(hold)}")
    parent = spec.worldbody
    for i, j in enumerate(JOINTS):
        body = parent.add_body(name=f"link{i + 1}", pos=[0, 0, j.offset], gravcomp=1.0)
        body.add_joint(
            name=j.name,
            type=mujoco.mjtJoint.mjJNT_HINGE,
            axis=list(j.axis),
            range=[-np.deg2rad(j.limit_deg), np.deg2rad(j.limit_deg)],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=j.armature,
            damping=0.1 * j.armature,
        )
        if j.link_length > 0:
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0.5 * j.link_radius, 0, 0, j.link_length],
                size=[j.link_radius, 0, 0],
                mass=j.link_mass,
                rgba=list(LIGHT_GREY),
            )
        else:
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_SPHERE,
                size=[j.link_radius, 0, 0],
                mass=j.link_mass,
                rgba=list(LIGHT_GREY),
            )
        act = spec.add_actuator(name=j.name, target=j.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.forcerange = [-j.max_torque, j.max_torque]
        act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        if i in actuated:
            act.set_to_velocity(kv=1.0)
            act.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            act.dynprm[0] = lag_s
            act.ctrlrange = [-j.max_speed, j.max_speed]
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        else:
            act.set_to_position(kp=1.0, kv=1.0)
            act.ctrlrange = [-np.pi * 2, np.pi * 2]
        parent = body
    return parent.add_body(name="flange", pos=[0, 0, FLANGE_OFFSET], gravcomp=1.0)


def tune_servos(
    model: mujoco.MjModel, q: FloatArray, actuated: tuple[int, ...], bandwidth: float = 100.0
) -> None:
    """Set servo gains from the joint-space inertia at pose ``q``: velocity loops get
    kv = bandwidth x M_ii (a 1/bandwidth time constant), position holds a critically damped
    loop at a quarter of that bandwidth."""
    data = mujoco.MjData(model)
    data.qpos[: len(q)] = q
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inertia = np.diag(full)[: len(JOINTS)]
    for i, m_ii in enumerate(inertia):
        if i in actuated:
            kv = bandwidth * m_ii
            model.actuator_gainprm[i, 0] = kv
            model.actuator_biasprm[i, :3] = [0.0, 0.0, -kv]
        else:
            kp = (bandwidth / 4.0) ** 2 * m_ii
            kv = 2.0 * np.sqrt(kp * m_ii)
            model.actuator_gainprm[i, 0] = kp
            model.actuator_biasprm[i, :3] = [0.0, -kp, -kv]


class PA10:
    """The compiled arm in a model: joint indices, encoders, commands and Jacobians."""

    def __init__(self, model: mujoco.MjModel, actuated: tuple[int, ...], hold: FloatArray):
        self.model = model
        self.actuated = tuple(actuated)
        self.hold = np.asarray(hold, dtype=float).copy()
        names = [j.name for j in JOINTS]
        self.qpos_adr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names])
        self.dof_adr = np.array([model.jnt_dofadr[model.joint(n).id] for n in names])
        self.act_ids = np.array([model.actuator(n).id for n in names])
        self.max_speed = np.array([JOINTS[i].max_speed for i in self.actuated])
        self.limits = np.deg2rad([JOINTS[i].limit_deg for i in self.actuated])
        self._scratch = mujoco.MjData(model)
        self._zero_rotation: dict[int, FloatArray] = {}

    @property
    def n_actuated(self) -> int:
        return len(self.actuated)

    def full_q(self, q_actuated: FloatArray) -> FloatArray:
        """All 7 joint angles from the actuated ones and the held ones."""
        q = self.hold.copy()
        q[list(self.actuated)] = q_actuated
        return q

    def encoders(self, data: mujoco.MjData) -> FloatArray:
        """Actuated joint angles in rad (the PA10's encoders are fine enough to be exact)."""
        return data.qpos[self.qpos_adr[list(self.actuated)]].copy()

    def command(self, data: mujoco.MjData, qdot: FloatArray) -> None:
        """Send joint-velocity commands (rad/s) to the actuated joints."""
        data.ctrl[self.act_ids[list(self.actuated)]] = qdot

    def reset(self, data: mujoco.MjData, q_actuated: FloatArray) -> None:
        """Put the arm at rest at ``q_actuated`` (held joints at their angles), servos settled."""
        q = self.full_q(q_actuated)
        data.qpos[self.qpos_adr] = q
        data.qvel[self.dof_adr] = 0.0
        data.act[:] = 0.0
        data.ctrl[self.act_ids] = q  # position servos hold q; velocity commands overwritten next
        data.ctrl[self.act_ids[list(self.actuated)]] = 0.0

    def point_jacobian(self, data: mujoco.MjData, point: FloatArray, body: int) -> FloatArray:
        """d(world point)/d(actuated q), (3, n), for a point fixed to ``body``."""
        jacp = np.zeros((3, self.model.nv))
        mujoco.mj_jac(self.model, data, jacp, None, point, body)
        return jacp[:, self.dof_adr[list(self.actuated)]]

    def _planar(self, q_actuated: FloatArray, body: int) -> FloatArray:
        """(x, z, pitch) of ``body`` in the scratch data, pitch = its rotation about the robot
        y axis from its orientation with the actuated joints at zero."""
        d = self._scratch
        if body not in self._zero_rotation:
            d.qpos[self.qpos_adr] = self.full_q(np.zeros(self.n_actuated))
            mujoco.mj_kinematics(self.model, d)
            self._zero_rotation[body] = d.xmat[body].reshape(3, 3).copy()
        d.qpos[self.qpos_adr] = self.full_q(q_actuated)
        mujoco.mj_kinematics(self.model, d)
        m = d.xmat[body].reshape(3, 3) @ self._zero_rotation[body].T
        return np.array([d.xpos[body][0], d.xpos[body][2], np.arctan2(m[0, 2], m[2, 2])])

    def planar_pose(self, q_actuated: FloatArray, body: int) -> FloatArray:
        """(x, z, pitch) of ``body`` in the robot xz-plane at actuated joint angles."""
        return self._planar(q_actuated, body)

    def planar_ik(
        self, target: FloatArray, body: int, q_start: FloatArray, iterations: int = 30
    ) -> FloatArray:
        """Actuated angles of three pitch joints (2, 4, 6) that put ``body`` at ``target`` =
        (x, z, pitch), Newton iterations on the true kinematics from ``q_start``."""
        model, d = self.model, self._scratch
        cols = self.dof_adr[list(self.actuated)]
        q = np.asarray(q_start, dtype=float).copy()
        for _ in range(iterations):
            error = self._planar(q, body) - target
            if np.abs(error).max() < 1e-12:
                break
            mujoco.mj_comPos(model, d)
            jacp = np.zeros((3, model.nv))
            jacr = np.zeros((3, model.nv))
            mujoco.mj_jacBody(model, d, jacp, jacr, body)
            q -= np.linalg.solve(np.vstack([jacp[0, cols], jacp[2, cols], jacr[1, cols]]), error)
        return q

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
        cols = self.dof_adr[list(self.actuated)]
        return np.vstack([jacp[:, cols], jacr[:, cols]])
