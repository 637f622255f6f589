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

The probe's moves also measure the loop delay (``agents.latency``: the shift that lines the
features up with the encoders, fitted over the whole probe after its last read). The told
latency is the prior: the still phase waits it out and the fit checks it. Confirmed, the
probe ends as it always has. Refuted, the probe holds still and fits again with the frames of
the hold (:meth:`Probe._finish`: a longer delay until the last move is seen as the schedule
meant, a shorter one CONFIRM_FRAMES, so that the features must be seen still while the robot
is), and then reads its data again with the measured d:

- J0 is the least-squares Jacobian of every probe frame, its features against the encoders d
  frames before (the fit's G: ``DelayMeter.jacobian``), not of the block ends alone, which a
  too short settle read before the moves were seen (2.5x less J0 error on the micro stage);
- the covariance is that of the blocks paired by d (each block's feature change with the
  encoder change d frames before the frames those features show, as the secants are);
- sigma is the noise the fit at d leaves over every probe frame (``DelayMeter.noise``), not
  that of the still phase, whose first frames were copies of the start (told 1 at a latency
  of 4, one pair of still frames is left, told nothing none: sigma 0, and the estimator's
  excitation threshold with it).

Two guards keep a latency longer than told from spoiling the probe: a block about to be
repeated faster waits while its features still move (by more than the noise floor and
``ARRIVING`` x its change in a frame: its move is still coming), and the noise is measured on
the still frames that differ from the one before (with a latency longer than told, the first
were copies of the start in the camera's latency line). Told the truth, neither changes
anything: the features have stopped moving by each read (the servo's tail is 3 % of a move a
frame on the arm, 15 % on the stage), and a still frame repeats only where all do (no noise,
or rendered features), which gave sigma = 0 before as well.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
from numpy.typing import NDArray

from agents.estimators import probe_covariance, probe_jacobian
from agents.latency import DelayMeter, LatencyWarning
from agents.pipeline import Frame, ServoState, Stage, check_count, difference_noise

FloatArray = NDArray[np.float64]

MOVE_FRAMES = 2  # frames each axis is driven for
SETTLE_FRAMES = 3  # frames it is then held still before its feature change is read
GROWTH = (2.0, 10.0)  # a repeated probe block is this many times faster, at least / at most
GROWTH_MARGIN = 1.2  # ... aiming this far beyond target_px
STILL_FRAMES = 5  # frames held still (after the latency) to measure the pixel noise
PROBE_SNR = 3.0  # a probe move is at least this many times the noise of a feature difference
ARRIVING = 0.3  # a block's features still moving by this share of its change in a frame
MAX_WAIT = 10  # ... wait at most this many frames for the rest (the fit's longest delay)
CONFIRM_FRAMES = 3  # a fit of a shorter delay than assumed holds this many frames to confirm


@dataclass
class Probe:
    """The probing phase of one episode: call :meth:`step` each frame until it returns None."""

    speed: FloatArray  # (n,) probe speed per axis, axis units / s (grown in place)
    move_frames: int = MOVE_FRAMES
    settle_frames: int = SETTLE_FRAMES
    target_px: float | None = None  # a block must move the features this far (None: any)
    max_speed: FloatArray | None = None  # (n,) the speed bound of the growth
    delay: int = 0  # the loop delay assumed, frames: the told latency (the still phase's wait)
    still_frames: int = STILL_FRAMES
    noise_px: float = 0.0  # the estimated pixel noise per coordinate (after the still phase)
    noise_floor_px: float = 0.0  # PROBE_SNR x the noise of a feature difference
    axis: int = 0
    still: list[FloatArray | None] = field(default_factory=list)
    phase: int = 0  # frame within the current block
    _start: tuple[FloatArray, FloatArray, int] | None = None  # (q, s, frame) at a block's start
    dq: list[FloatArray] = field(default_factory=list)
    ds: list[FloatArray] = field(default_factory=list)
    meter: DelayMeter | None = None  # the frames the delay is fitted on (None: told ``delay``)
    blocks: list[tuple[int, int]] = field(default_factory=list)  # kept: (start, read) frames
    last_move: int = -1  # the frame of the last probe command
    finish_at: int | None = None  # hold still until this frame, then fit again
    read_at: int = -1  # the frame of the last read (the holds count from it)
    waited: int = 0  # frames the current block's read has waited for its move to arrive
    jacobian: FloatArray | None = None  # J0 of every frame, when the delay was measured anew

    def __post_init__(self) -> None:
        if self.meter is None:
            self.meter = DelayMeter(told=self.delay)

    @property
    def block(self) -> int:
        return self.move_frames + self.settle_frames

    @property
    def done(self) -> bool:
        return len(self.dq) == len(self.speed)

    @property
    def measured(self) -> int | None:
        """The loop delay the probe measured (None: not yet, or inconclusive)."""
        assert self.meter is not None
        return None if self.meter.fit is None else self.meter.fit.delay

    def step(
        self, q: FloatArray, s: FloatArray, valid: bool = True, sd: FloatArray | None = None
    ) -> FloatArray | None:
        """Given encoders ``q``, features ``s``, whether they are valid this frame and the
        desired features ``sd`` (if known), the probe velocity to send, or None once every
        axis has been probed (then read :meth:`result`)."""
        meter = self.meter
        assert meter is not None
        meter.observe(q, s, valid, sd)
        u = np.zeros(len(self.speed))
        if self.finish_at is not None:  # holding still until the last move is seen
            if meter.frame < self.finish_at or not valid:
                return u
            return self._finish(u)
        if len(self.still) < self.delay + self.still_frames:
            self.still.append(s.copy() if valid else None)
            if len(self.still) == self.delay + self.still_frames:
                self._measure_noise()
            return u
        if self.phase == 0:
            if self._start is not None:  # the block is over: read its change
                if not valid or self._arriving(s):
                    return u  # wait still for a frame that shows the features (all of them)
                self._read(q - self._start[0], s - self._start[1])
                self.waited = 0
            if self.done:
                return self._finish(u)
            self._start = (q.copy(), s.copy(), meter.frame)
        if self.phase < self.move_frames:
            u[self.axis] = self.speed[self.axis]
            meter.moving(self.axis)
            self.last_move = meter.frame
        self.phase = (self.phase + 1) % self.block
        return u

    def _finish(self, u: FloatArray) -> FloatArray | None:
        """After the last read, the delay's fit: confirmed (or inconclusive), the probe is done
        (None); refuted, or with nothing told, it holds still and fits again with the frames
        of the hold: for a
        longer delay until its last move is seen as the schedule meant (as many frames after
        the last read as the delay is longer), for a shorter one CONFIRM_FRAMES (the features
        must stay still while the robot does: a longer delay whose responses the later axes'
        free gains absorbed would show there), at most MAX_WAIT frames after the last read.
        Once a fit repeats itself (or the hold is over), the blocks are read again with it."""
        assert self.meter is not None
        before = self.measured
        measured = self.meter.decide()
        if measured is None or (measured == self.delay and self.meter.told is not None):
            return None  # told nothing, even the delay assumed is held and fitted again
        if self.finish_at is None:
            self.read_at = self.meter.frame
        late = measured - self.delay  # the last read, as many frames later as the delay is
        seen = self.last_move + 1 + self.settle_frames + (late if late > 0 else CONFIRM_FRAMES)
        if measured != before and self.meter.frame < min(seen, self.read_at + MAX_WAIT):
            self.finish_at = min(seen, self.read_at + MAX_WAIT)
            return u
        self._read_again(self.meter.frame)
        return None

    def _read_again(self, end: int) -> None:
        """Every kept block's change paired by the measured delay, the last one read at
        ``end``."""
        assert self.meter is not None
        delay = self.measured
        assert delay is not None
        blocks = [*self.blocks[:-1], (self.blocks[-1][0], end)]
        pairs = [self.meter.pair(start, read, delay) for start, read in blocks]
        self.dq, self.ds = [dq for dq, _ in pairs], [ds for _, ds in pairs]
        self.jacobian = self.meter.jacobian(delay)
        noise = self.meter.noise(delay)  # every probe frame's residual, not a few still ones
        if noise > 0:
            self.noise_px = noise

    def _noise_pairs(self) -> list[tuple[FloatArray, FloatArray]]:
        """The consecutive valid still frames after the first ``delay`` that differ (a frame
        equal to the one before, a copy of the start in the camera's latency line when the
        latency is longer than told, is no noise sample)."""
        frames = self.still[self.delay :]
        return [
            (a, b)
            for a, b in pairwise(frames)
            if a is not None and b is not None and np.any(a != b)
        ]

    def _measure_noise(self) -> None:
        """sigma from the still frames' pairs (:meth:`_noise_pairs`, module docstring)."""
        pairs = self._noise_pairs()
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

    def _grows(self, moved: float) -> bool:
        """Whether a block that moved the features ``moved`` px is repeated faster."""
        needed = self.needed_px
        bound = np.inf if self.max_speed is None else abs(float(self.max_speed[self.axis]))
        return needed is not None and moved < needed and abs(float(self.speed[self.axis])) < bound

    def _arriving(self, s: FloatArray) -> bool:
        """A block about to be repeated faster whose features still move, by more than the
        noise floor and ARRIVING x the block's change in the last frame, waits a frame (at
        most MAX_WAIT): its move is still coming through a latency longer than assumed, and
        growing on part of it would overshoot."""
        assert self._start is not None and self.meter is not None
        moved = float(np.linalg.norm(s - self._start[1]))
        if self.waited >= MAX_WAIT or not self._grows(moved):
            return False
        step = float(np.linalg.norm(s - self.meter.s[-2]))
        arriving = step > max(self.noise_floor_px, ARRIVING * moved)
        self.waited += arriving
        return arriving

    def _read(self, dq: FloatArray, ds: FloatArray) -> None:
        """Keep the block's change as the axis's column, or repeat the axis faster."""
        moved = float(np.linalg.norm(ds))
        if self._grows(moved):
            needed = self.needed_px
            assert needed is not None
            v = abs(float(self.speed[self.axis]))
            bound = np.inf if self.max_speed is None else abs(float(self.max_speed[self.axis]))
            growth = np.clip(GROWTH_MARGIN * needed / max(moved, 1e-12), *GROWTH)
            self.speed[self.axis] = np.sign(self.speed[self.axis]) * min(v * growth, bound)
            return
        assert self._start is not None and self.meter is not None
        self.dq.append(dq)
        self.ds.append(ds)
        self.blocks.append((self._start[2], self.meter.frame))
        self.axis += 1

    def result(self) -> tuple[FloatArray, FloatArray]:
        """(J0, P0): the least-squares Jacobian of the probe moves (of every frame of the probe,
        when the delay was measured anew) and the RLS covariance of the moves."""
        dq, ds = np.array(self.dq), np.array(self.ds)
        J0 = probe_jacobian(dq, ds) if self.jacobian is None else self.jacobian
        return J0, probe_covariance(dq)


class Probing(Stage):
    """The probe as the pipeline's first stage: its moves until every axis is probed, then the
    estimate starts from its J0, covariance and measured noise (``ServoState.start``).

    Args:
        speed: initial speed per axis (scalar or (n,)), axis units / s; finite, non-zero.
        move_frames, settle_frames: the schedule of each block (module docstring).
        target_px: a block must move the features this far (None: any motion).
        max_speed: (n,) the speed bound of the growth (None: unbounded).
        latency: the camera latency the agent was told, frames: the still phase waits it out
            and the probe's measurement checks it (module docstring); None: told nothing
            (assumed 0 until measured).

    A measured delay other than the episode's (``ServoState.delay``) becomes the episode's
    (:meth:`ServoState.set_delay`); one other than a told ``latency`` also warns
    (:class:`agents.latency.LatencyWarning`, once an episode: Python's default filter shows
    each distinct message once).
    """

    name = "probe"

    def __init__(
        self,
        speed: FloatArray,
        move_frames: int = MOVE_FRAMES,
        settle_frames: int = SETTLE_FRAMES,
        target_px: float | None = None,
        max_speed: FloatArray | None = None,
        latency: int | None = 0,
    ) -> None:
        check_count("probe_frames", move_frames, 1)
        check_count("settle_frames", settle_frames, 0)
        check_count("latency", latency, 0, none=True)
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
        self.latency = None if latency is None else int(latency)

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> Probe:
        n = obs["observation"].size
        speed = np.broadcast_to(self.speed, (n,)).astype(float)
        return Probe(
            speed,
            self.move_frames,
            self.settle_frames,
            self.target_px,
            self.max_speed,
            delay=self.latency or 0,
            meter=DelayMeter(told=self.latency),
        )

    def before_update(self, f: Frame, ep: ServoState, mine: Probe) -> FloatArray | None:
        if ep.started:
            return None
        u = mine.step(f.q, f.s, f.valid, f.sd)
        if u is None:
            measured = mine.measured
            if measured is not None and measured != ep.delay:
                if self.latency is not None:
                    warnings.warn(
                        f"the probe measured a loop delay of {measured} frames; the agent was "
                        f"told {self.latency} (feature_delay, the profile's latency_frames): "
                        f"this episode uses {measured}",
                        LatencyWarning,
                        stacklevel=2,
                    )
                ep.set_delay(measured)
            ep.start(*mine.result(), mine.noise_px)
        return u
