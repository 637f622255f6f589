"""The Mitsubishi PA10-7C arm: one MjSpec builder and a thin robot wrapper.

Geometry (the PA10-7C's link lengths): shoulder height 0.317 m, upper arm 0.45 m, forearm
0.48 m, wrist to flange 0.07 m; joints S1 S2 S3 E1 E2 W1 W2 alternate vertical (roll) and pitch
axes, and in the upright zero pose every pitch axis is the robot y axis, so joints 2, 4, 6 move
the tool in the robot xz-plane (thesis 5.1.1). Each actuated joint has a joint-velocity servo
(first-order lag on the command, a stiff velocity loop, saturation at the joint speed and
torque limits); joints a task does not actuate are held at their configured angles by stiff
position servos (``uvs_gym.sim.axes``). Gravity is compensated, as on the real controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.sim.axes import ServoAxes, add_servo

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
        add_servo(spec, j.name, i in actuated, j.max_speed, j.max_torque, 2 * np.pi, lag_s)
        parent = body
    return parent.add_body(name="flange", pos=[0, 0, FLANGE_OFFSET], gravcomp=1.0)


class PA10(ServoAxes):
    """The compiled arm in a model: joint indices, encoders (fine enough to be exact),
    joint-velocity commands, Jacobians and the xz-plane kinematics of the thesis's tasks."""

    def __init__(self, model: mujoco.MjModel, actuated: tuple[int, ...], hold: FloatArray):
        super().__init__(
            model,
            [j.name for j in JOINTS],
            actuated,
            hold,
            max_speed=np.array([j.max_speed for j in JOINTS]),
            limits=np.deg2rad([j.limit_deg for j in JOINTS]),
        )
        self._zero_rotation: dict[int, FloatArray] = {}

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

    def pose(self, q_actuated: FloatArray, body: int) -> tuple[FloatArray, FloatArray]:
        """(position (3,), rotation (3, 3)) of ``body`` in the robot frame at actuated angles."""
        d = self._scratch
        d.qpos[self.qpos_adr] = self.full_q(q_actuated)
        mujoco.mj_kinematics(self.model, d)
        return d.xpos[body].copy(), d.xmat[body].reshape(3, 3).copy()

    def pose_ik(
        self,
        position: FloatArray,
        rotation: FloatArray,
        body: int,
        q_start: FloatArray,
        iterations: int = 50,
        tol: float = 1e-10,
    ) -> FloatArray | None:
        """Actuated angles of six joints that put ``body`` at ``position`` with ``rotation``
        (robot frame): Newton iterations on the true kinematics from ``q_start`` (the pose
        error as position and rotation vector). None if they do not converge (out of reach
        or singular)."""
        if self.n_actuated != 6:
            raise ValueError(f"pose_ik needs 6 actuated joints, this arm has {self.n_actuated}")
        model, d = self.model, self._scratch
        cols = self.dof_adr[list(self.actuated)]
        q = np.asarray(q_start, dtype=float).copy()
        jacp = np.zeros((3, model.nv))
        jacr = np.zeros((3, model.nv))
        for _ in range(iterations):
            p, r = self.pose(q, body)
            turn = np.zeros(3)
            quat = np.zeros(4)
            mujoco.mju_mat2Quat(quat, (rotation @ r.T).ravel())
            mujoco.mju_quat2Vel(turn, quat, 1.0)
            error = np.concatenate([position - p, turn])
            if np.abs(error).max() < tol:
                return q
            mujoco.mj_comPos(model, d)
            mujoco.mj_jacBody(model, d, jacp, jacr, body)
            jac = np.vstack([jacp[:, cols], jacr[:, cols]])
            if np.linalg.cond(jac) > 1e8:
                return None
            q += np.linalg.solve(jac, error)
        return None
