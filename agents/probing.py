"""Initial Jacobian by probing (thesis 5.2.1): move each actuated axis in turn, then servo.

"To estimate the initial system Jacobian, each linear stage is successively moved by a small
amount and the change of [the features] in image is used to build its components." Here each
axis i is driven at ``speed[i]`` for ``move_frames`` camera frames, then stopped for
``settle_frames`` frames (the camera latency and the servo lag must pass before the feature
change is fully seen); the encoder and feature changes over each block give one column of J0
(``agents.estimators.probe_jacobian``). With the defaults (2 + 3 frames per axis) a 3-axis
robot probes for 15 frames (0.5 s at 30 Hz).

Pixel noise is measured first: the robot is held still for ``delay`` frames (the features of
the start pass through the camera's latency line) and then ``still_frames`` more, and the noise
per coordinate is estimated from the differences of consecutive valid frames,

    sigma^2 = mean_k ||s_{k+1} - s_k||^2 / (2 m)       (m features, still robot).

How far to move is read from the image, not from a calibration: a block whose features moved
less than ``max(target_px, PROBE_SNR x sigma sqrt(2 m))`` (the noise of a feature difference,
PROBE_SNR times over) is repeated for the same axis at a higher speed (the shortfall x 1.2,
at least 2x and at most 10x, up to ``max_speed``), so every column of J0 stands well above the
noise, at any zoom, scale or noise level. A reading is taken only on a frame whose features
are valid (a dropped frame extends the settling by one frame).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from agents.estimators import probe_covariance, probe_jacobian
from agents.pipeline import Frame, ServoState, Stage, difference_noise

FloatArray = NDArray[np.float64]

MOVE_FRAMES = 2  # frames each axis is driven for
SETTLE_FRAMES = 3  # frames it is then held still before its feature change is read
GROWTH = (2.0, 10.0)  # a repeated probe block is this many times faster, at least / at most
GROWTH_MARGIN = 1.2  # ... aiming this far beyond target_px
STILL_FRAMES = 5  # frames held still (after the latency) to measure the pixel noise
PROBE_SNR = 3.0  # a probe move is at least this many times the noise of a feature difference


@dataclass
class Probe:
    """The probing phase of one episode: call :meth:`step` each frame until it returns None."""

    speed: FloatArray  # (n,) probe speed per axis, axis units / s (grown in place)
    move_frames: int = MOVE_FRAMES
    settle_frames: int = SETTLE_FRAMES
    target_px: float | None = None  # a block must move the features this far (None: any)
    max_speed: FloatArray | None = None  # (n,) the speed bound of the growth
    delay: int = 0  # camera latency in frames
    still_frames: int = STILL_FRAMES
    noise_px: float = 0.0  # the estimated pixel noise per coordinate (after the still phase)
    noise_floor_px: float = 0.0  # PROBE_SNR x the noise of a feature difference
    axis: int = 0
    still: list[FloatArray | None] = field(default_factory=list)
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
        if len(self.still) < self.delay + self.still_frames:
            self.still.append(s.copy() if valid else None)
            if len(self.still) == self.delay + self.still_frames:
                self._measure_noise()
            return u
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

    def _measure_noise(self) -> None:
        """sigma from consecutive valid still frames after the latency (module docstring)."""
        frames = self.still[self.delay :]
        pairs = [(a, b) for a, b in pairwise(frames) if a is not None and b is not None]
        if pairs:
            m = len(pairs[0][0])
            self.noise_px = float(
                np.sqrt(np.mean([np.sum((b - a) ** 2) for a, b in pairs]) / (2 * m))
            )
            self.noise_floor_px = PROBE_SNR * difference_noise(self.noise_px, m)

    @property
    def needed_px(self) -> float | None:
        """How far a probe move must shift the features (None: any move)."""
        if self.target_px is None and self.noise_floor_px == 0.0:
            return None
        return max(self.target_px or 0.0, self.noise_floor_px)

    def _read(self, dq: FloatArray, ds: FloatArray) -> None:
        """Keep the block's change as the axis's column, or repeat the axis faster."""
        moved = float(np.linalg.norm(ds))
        needed = self.needed_px
        if needed is not None and moved < needed:
            v = abs(float(self.speed[self.axis]))
            bound = np.inf if self.max_speed is None else abs(float(self.max_speed[self.axis]))
            if v < bound:
                growth = np.clip(GROWTH_MARGIN * needed / max(moved, 1e-12), *GROWTH)
                self.speed[self.axis] = np.sign(self.speed[self.axis]) * min(v * growth, bound)
                return
        self.dq.append(dq)
        self.ds.append(ds)
        self.axis += 1

    def result(self) -> tuple[FloatArray, FloatArray]:
        """(J0, P0): the least-squares Jacobian of the probe moves and its RLS covariance."""
        dq, ds = np.array(self.dq), np.array(self.ds)
        return probe_jacobian(dq, ds), probe_covariance(dq)


class Probing(Stage):
    """The probe as the pipeline's first stage: its moves until every axis is probed, then the
    estimate starts from its J0, covariance and measured noise (``ServoState.start``).

    Args:
        speed: initial speed per axis (scalar or (n,)), axis units / s; finite, non-zero.
        move_frames, settle_frames: the schedule of each block (module docstring).
        target_px: a block must move the features this far (None: any motion).
        max_speed: (n,) the speed bound of the growth (None: unbounded).
        latency: camera latency in frames (the still phase waits it out).
    """

    name = "probe"

    def __init__(
        self,
        speed: FloatArray,
        move_frames: int = MOVE_FRAMES,
        settle_frames: int = SETTLE_FRAMES,
        target_px: float | None = None,
        max_speed: FloatArray | None = None,
        latency: int = 0,
    ) -> None:
        for label, v, low in (
            ("probe_frames", move_frames, 1),
            ("settle_frames", settle_frames, 0),
            ("latency", latency, 0),
        ):
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
                raise ValueError(f"{label} must be an integer >= {low}, got {v!r}")
        self.speed = np.asarray(speed, float)
        if not np.all(np.isfinite(self.speed)) or np.any(self.speed == 0):
            raise ValueError(f"probe_speed must be finite and non-zero, got {speed!r}")
        if target_px is not None and (
            isinstance(target_px, bool) or not np.isfinite(target_px) or target_px < 0
        ):
            raise ValueError(f"probe_px must be a finite number >= 0, got {target_px!r}")
        self.move_frames, self.settle_frames = int(move_frames), int(settle_frames)
        self.target_px = None if target_px is None else float(target_px)
        self.max_speed = max_speed
        self.latency = int(latency)

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> Probe:
        n = obs["observation"].size
        speed = np.broadcast_to(self.speed, (n,)).astype(float)
        return Probe(
            speed,
            self.move_frames,
            self.settle_frames,
            self.target_px,
            self.max_speed,
            delay=self.latency,
        )

    def before_update(self, f: Frame, ep: ServoState, mine: Probe) -> FloatArray | None:
        if ep.started:
            return None
        u = mine.step(f.q, f.s, f.valid)
        if u is None:
            ep.start(*mine.result(), mine.noise_px)
        return u
