"""The microassembly workstation's stage: three PI M-111.1 linear axes carrying a microgripper.

Thesis 5.2: x, y, z translation stages (15 mm travel, 1.5 mm/s, 50 nm incremental motion) move
a Zyvex microgripper (two fingers, 100 um opening) under the microscope. Each actuated axis is a
velocity servo with lag and saturation (``uvs_gym.sim.axes``); encoder readings are quantised
to 50 nm. Lead-screw drives reflect a large inertia onto the carriage (``armature``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from numpy.typing import NDArray

from uvs_gym.sim.axes import ServoAxes, add_servo

FloatArray = NDArray[np.float64]

AXES = ("X", "Y", "Z")
TRAVEL_M = 7.5e-3  # +-7.5 mm: 15 mm travel
MAX_SPEED = 1.5e-3  # m/s
MAX_FORCE = 20.0  # N
ENCODER_STEP = 50e-9  # m
ARMATURE = 10.0  # kg, the motor's inertia seen through the lead screw
CARRIAGE_MASS = 0.25  # kg per axis

# Gripper geometry (m): two fingers along -x ending at the tip line x = 0, 40 um wide, with a
# 100 um opening; light etched marks on the fingers give the tracker texture at every zoom.
FINGER_LENGTH = 900e-6
FINGER_WIDTH = 40e-6
OPENING = 100e-6
THICKNESS = 20e-6
DARK = (0.16, 0.15, 0.15, 1.0)
ETCH = (0.75, 0.75, 0.72, 1.0)


@dataclass(frozen=True)
class GripperPoints:
    """Feature points of the gripper in its body frame."""

    tip: FloatArray  # the tracked point: the left finger's tip, on its top face


def _add_gripper(body: mujoco.MjsBody) -> GripperPoints:
    top = THICKNESS / 2.0
    for side in (-1.0, 1.0):
        y = side * (OPENING + FINGER_WIDTH) / 2.0
        body.add_geom(
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[FINGER_LENGTH / 2.0, y, 0.0],
            size=[FINGER_LENGTH / 2.0, FINGER_WIDTH / 2.0, THICKNESS / 2.0],
            rgba=list(DARK),
            mass=1e-6,
        )
        for k, x in enumerate(np.arange(40e-6, FINGER_LENGTH - 60e-6, 70e-6)):
            width = 10e-6 if k % 2 else 16e-6  # irregular marks: no two windows look alike
            body.add_geom(
                type=mujoco.mjtGeom.mjGEOM_BOX,
                pos=[x, y + side * 4e-6 * (k % 3 - 1), top + 0.5e-6],
                size=[width / 2.0, width / 2.0, 0.5e-6],
                rgba=list(ETCH),
                mass=1e-9,
            )
    body.add_geom(  # the gripper body the fingers come out of
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=[FINGER_LENGTH + 400e-6, 0.0, 0.0],
        size=[400e-6, 300e-6, THICKNESS / 2.0],
        rgba=list(DARK),
        mass=1e-4,
    )
    return GripperPoints(tip=np.array([0.0, (OPENING + FINGER_WIDTH) / 2.0, top]))


def add_stage(
    spec: mujoco.MjSpec, actuated: tuple[int, ...], lag_s: float = 0.02
) -> tuple[mujoco.MjsBody, GripperPoints]:
    """Add the x-y-z stage at the world origin with the gripper; return its body and points."""
    parent = spec.worldbody
    for i, name in enumerate(AXES):
        body = parent.add_body(name=f"stage_{name.lower()}", gravcomp=1.0)
        axis = np.eye(3)[i]
        body.add_joint(
            name=name,
            type=mujoco.mjtJoint.mjJNT_SLIDE,
            axis=axis.tolist(),
            range=[-TRAVEL_M, TRAVEL_M],
            limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            armature=ARMATURE,
            damping=1.0,
        )
        body.add_geom(  # the carriage, far below the focal plane and out of view
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[0, 0, -0.02 - 0.01 * i],
            size=[0.01, 0.01, 0.002],
            mass=CARRIAGE_MASS,
            rgba=[0.5, 0.5, 0.5, 1],
            group=3,
        )
        add_servo(spec, name, i in actuated, MAX_SPEED, MAX_FORCE, 2 * TRAVEL_M, lag_s)
        parent = body
    gripper = parent.add_body(name="gripper", gravcomp=1.0)
    return gripper, _add_gripper(gripper)


class Stage(ServoAxes):
    """The compiled stage: positions in m, velocity commands in m/s, 50 nm encoders."""

    axis_unit = "m"

    def __init__(self, model: mujoco.MjModel, actuated: tuple[int, ...], hold: FloatArray):
        super().__init__(
            model,
            AXES,
            actuated,
            hold,
            max_speed=np.full(3, MAX_SPEED),
            limits=np.full(3, TRAVEL_M),
        )

    def encoders(self, data: mujoco.MjData) -> FloatArray:
        """Actuated axis positions in m, quantised to the 50 nm encoder step."""
        # on Python floats, to the bit numpy's round-half-even gives (two values: cheaper)
        return np.array(
            [
                round(v / ENCODER_STEP, 0) * ENCODER_STEP  # a float: -0.0 stays -0.0
                for v in data.qpos[self._qpos_actuated].tolist()
            ]
        )
