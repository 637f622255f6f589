"""Initial Jacobian by probing (thesis 5.2.1): move each actuated axis in turn, then servo.

"To estimate the initial system Jacobian, each linear stage is successively moved by a small
amount and the change of [the features] in image is used to build its components." Here each
axis i is driven at ``speed[i]`` for ``move_frames`` camera frames, then stopped for
``settle_frames`` frames (the camera latency and the servo lag must pass before the feature
change is fully seen); the encoder and feature changes over each block give one column of J0
(``agents.estimators.probe_jacobian``). With the defaults (2 + 3 frames per axis) a 3-axis
robot probes for 15 frames (0.5 s at 30 Hz).

How far to move is read from the image, not from a calibration: with ``target_px`` set, a
block whose features moved less than ``target_px`` is repeated for the same axis at a higher
speed (``target_px / moved`` x 1.2, at least 2x and at most 10x, up to ``max_speed``), so the
probe move is always well above pixel noise, at any zoom or scale. A reading is taken only on
a frame whose features are valid (a dropped frame extends the settling by one frame).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from agents.estimators import probe_covariance, probe_jacobian

FloatArray = NDArray[np.float64]

MOVE_FRAMES = 2  # frames each axis is driven for
SETTLE_FRAMES = 3  # frames it is then held still before its feature change is read
GROWTH = (2.0, 10.0)  # a repeated probe block is this many times faster, at least / at most
GROWTH_MARGIN = 1.2  # ... aiming this far beyond target_px


@dataclass
class Probe:
    """The probing phase of one episode: call :meth:`step` each frame until it returns None."""

    speed: FloatArray  # (n,) probe speed per axis, axis units / s (grown in place)
    move_frames: int = MOVE_FRAMES
    settle_frames: int = SETTLE_FRAMES
    target_px: float | None = None  # a block must move the features this far (None: any)
    max_speed: FloatArray | None = None  # (n,) the speed bound of the growth
    axis: int = 0
    phase: int = 0  # frame within the current block
    _start: tuple[FloatArray, FloatArray] | None = None
    dq: list[FloatArray] = field(default_factory=list)
    ds: list[FloatArray] = field(default_factory=list)

    @property
    def block(self) -> int:
        return self.move_frames + self.settle_frames

    @property
    def done(self) -> bool:
        return len(self.dq) == len(self.speed)

    def step(self, q: FloatArray, s: FloatArray, valid: bool = True) -> FloatArray | None:
        """Given encoders ``q``, features ``s`` and whether they are valid this frame, the probe
        velocity to send, or None once every axis has been probed (then read :meth:`result`)."""
        u = np.zeros(len(self.speed))
        if self.phase == 0:
            if self._start is not None:  # the block is over: read its change
                if not valid:
                    return u  # wait still for a frame that shows the features
                self._read(q - self._start[0], s - self._start[1])
            if self.done:
                return None
            self._start = (q.copy(), s.copy())
        if self.phase < self.move_frames:
            u[self.axis] = self.speed[self.axis]
        self.phase = (self.phase + 1) % self.block
        return u

    def _read(self, dq: FloatArray, ds: FloatArray) -> None:
        """Keep the block's change as the axis's column, or repeat the axis faster."""
        moved = float(np.linalg.norm(ds))
        if self.target_px is not None and moved < self.target_px:
            v = abs(float(self.speed[self.axis]))
            bound = np.inf if self.max_speed is None else abs(float(self.max_speed[self.axis]))
            if v < bound:
                growth = np.clip(GROWTH_MARGIN * self.target_px / max(moved, 1e-12), *GROWTH)
                self.speed[self.axis] = np.sign(self.speed[self.axis]) * min(v * growth, bound)
                return
        self.dq.append(dq)
        self.ds.append(ds)
        self.axis += 1

    def result(self) -> tuple[FloatArray, FloatArray]:
        """(J0, P0): the least-squares Jacobian of the probe moves and its RLS covariance."""
        dq, ds = np.array(self.dq), np.array(self.ds)
        return probe_jacobian(dq, ds), probe_covariance(dq)
