"""A position-based visual servo on the calibration: a user's agent for the comparison study.

Written as a user of ``uvs_gym`` would, outside the package (docs/extending.md). Each image
point is back-projected through the calibrated camera (``K``, ``R``, ``t``) at its calibrated
depth, and the servo drives the point's position in the robot frame, ``p``, to the goal's,
``p*``, along a straight line:

    p_dot = A(p) J_R(q) theta_dot,  A(p) = [I, -[p]x]   (the point's velocity from the screw)
    theta_dot = (A J_R)^+ (-gain (p - p*) + p*_dot)

with ``p*_dot`` the goal's motion over the last frame for a moving target. Unlike IBVS (which
drives the image error), it regulates the 3-D error, so it also holds the points at their
calibrated depth. It needs a perspective camera (not the microscope's orthographic one).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

import agents
import uvs_gym
from agents.base import Agent, FloatArray


class PBVSAgent(Agent):
    """Position-based servo of the image points' 3-D positions (see the module docstring)."""

    def __init__(
        self,
        calibration: uvs_gym.Calibration,
        gain: float,
        dt: float,
        feedforward: bool,
        action_space: spaces.Box | None = None,
    ) -> None:
        super().__init__(action_space)
        if calibration.pixel_size_m is not None:
            raise ValueError("PBVS needs a perspective camera, not an orthographic microscope")
        if not gain > 0 or not dt > 0:
            raise ValueError(f"gain and dt must be > 0, got gain={gain}, dt={dt}")
        self.calibration, self.gain, self.dt, self.feedforward = calibration, gain, dt, feedforward

    def points(self, q: FloatArray, pixels: FloatArray) -> FloatArray:
        """The image points (N, 2) back-projected at their calibrated depths: (N, 3), metres,
        in the robot frame."""
        c = self.calibration
        uv = pixels.reshape(-1, 2)
        rays = np.linalg.solve(c.K, np.column_stack([uv, np.ones(len(uv))]).T).T
        in_camera = rays * c.depths(q, uv)[:, None]
        return (in_camera - c.t) @ c.R  # p = R^T (p_cam - t), row by row

    def new_state(self, obs: dict[str, FloatArray], info: Mapping[str, Any] | None) -> Any:
        return {"goal": None}  # the goal's last 3-D points, for the feed-forward

    def compute_action(
        self, state: Any, obs: dict[str, FloatArray], info: Mapping[str, Any] | None
    ) -> FloatArray:
        q = obs["observation"]
        p = self.points(q, obs["achieved_goal"])
        goal = self.points(q, obs["desired_goal"])
        velocity = -self.gain * (p - goal)
        if self.feedforward and state["goal"] is not None:
            velocity += (goal - state["goal"]) / self.dt
        state["goal"] = goal
        screw_to_points = np.vstack(
            [np.hstack([np.eye(3), -np.cross(np.eye(3), point)]) for point in p]
        )  # A(p) stacked: the velocity of each point from (V, Omega)
        jacobian = screw_to_points @ self.calibration.jacobian(q)
        return np.linalg.pinv(jacobian, rcond=1e-6) @ velocity.ravel()


def make_pbvs_agent(env: Any, gain: float | None = None) -> PBVSAgent:
    """The study's factory: ``make_pbvs_agent(env, **params)``. The camera period and whether
    the target moves come from the env's servoing profile; ``gain`` (1/s) defaults to the rate
    IBVS takes there (0.3 for a static goal, 8 for a moving one)."""
    profile = uvs_gym.servoing_profile(env)
    ibvs = agents.make("ibvs", env)  # its gain: the profile's default rate for IBVS
    return PBVSAgent(
        env.unwrapped.calibration,
        gain=float(ibvs.gain) if gain is None else gain,
        dt=profile.camera_period_s,
        feedforward=profile.moving_target,
        action_space=env.action_space,
    )


agents.register("pbvs", make_pbvs_agent)  # importing this module makes the name known
