"""Initial Jacobian by probing (thesis 5.2.1): move each actuated axis in turn, then servo.

"To estimate the initial system Jacobian, each linear stage is successively moved by a small
amount and the change of [the features] in image is used to build its components." Here each
axis i is driven at ``speed[i]`` for ``move_frames`` camera frames, then stopped for
``settle_frames`` frames (the camera latency, one frame by default, and the servo lag must pass
before the feature change is fully seen); the encoder and feature changes over each block give
one column of J0 (``agents.estimators.probe_jacobian``). With the defaults (2 + 3 frames per
axis) a 3-axis robot probes for 15 frames (0.5 s at 30 Hz), and with the factory's PA10 speed
(10 % of each joint's speed limit) each probe turns a joint by 0.007-0.04 rad, about 4-7 px of
feature motion: well above 0.2 px noise, small enough to keep the shape in view.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.estimators import probe_covariance, probe_jacobian

FloatArray = NDArray[np.float64]

MOVE_FRAMES = 2  # frames each axis is driven for
SETTLE_FRAMES = 3  # frames it is then held still before its feature change is read


@dataclass
class Probe:
    """The probing phase of one episode: call :meth:`step` each frame until it returns None."""

    speed: FloatArray  # (n,) probe speed per axis, axis units / s
    move_frames: int = MOVE_FRAMES
    settle_frames: int = SETTLE_FRAMES
    frame: int = 0
    _start: tuple[FloatArray, FloatArray] | None = None
    dq: list[FloatArray] = field(default_factory=list)
    ds: list[FloatArray] = field(default_factory=list)

    @property
    def block(self) -> int:
        return self.move_frames + self.settle_frames

    @property
    def done(self) -> bool:
        return len(self.dq) == len(self.speed)

    def step(self, q: FloatArray, s: FloatArray) -> FloatArray | None:
        """Given encoders ``q`` and features ``s`` of this frame, the probe velocity to send,
        or None once every axis has been probed (then read :meth:`result`)."""
        n = len(self.speed)
        if self.frame % self.block == 0:
            if self._start is not None:  # the previous axis's block is over: read its change
                self.dq.append(q - self._start[0])
                self.ds.append(s - self._start[1])
            self._start = (q.copy(), s.copy())
        if self.done:
            return None
        axis, phase = divmod(self.frame, self.block)
        self.frame += 1
        u = np.zeros(n)
        if phase < self.move_frames:
            u[axis] = self.speed[axis]
        return u

    def result(self) -> tuple[FloatArray, FloatArray]:
        """(J0, P0): the least-squares Jacobian of the probe moves and its RLS covariance."""
        dq, ds = np.array(self.dq), np.array(self.ds)
        return probe_jacobian(dq, ds), probe_covariance(dq)
