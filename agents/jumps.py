"""The jump guard: discontinuities that are not motion (a zoom change of the microscope).

A zoom change scales the image about its centre: the desired features jump at once (the goal
is a physical point) and the measured ones ``latency`` frames later. Neither is a motion of
the target, so:

- *target jump*: when the target's step per frame ``s*_k - s*_{k-1}`` (divided by the frames
  elapsed, after dropped frames) differs from its last smooth step by more than ``jump_px``
  plus ``JUMP_RATIO`` times that step's length (a turn of the motion, a polyline's corner
  included, stays within it), the step is a candidate jump (:func:`target_step_kind`): no
  dynamic term in the law on that frame, and, for the ``latency`` frames in which the error
  mixes old-zoom features with the new-zoom target, the agent holds the stage still instead
  of servoing on an error that is not there. The next step decides: nearer the candidate than
  the motion before it, the target has taken a new velocity (the hold ends and the detector
  re-anchors on it); nearer the motion before, the candidate stays a jump. The estimator still
  gets the exact dynamic term (it removes the target's step from ``Delta e``, whatever its
  size);
- *feature jump*: an innovation ``||Delta e - (de/dt) h_t - J h_theta||`` above
  ``jump_px + jump_ratio ||J h_theta||`` (``jump_px`` raised to ``JUMP_SNR`` times the noise
  of a feature difference) is a jump of the sensor, not information about J: the update is
  refused and the estimator restarted (``JacobianEstimator.restart``), so RLS re-adapts to the
  new optics within a few moves. A jump lasts one frame: the next large innovation is data, so
  a J that is merely far off (3x after a 4x zoom) is corrected at once.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from agents.pipeline import Frame, ServoState, Stage, check_count, difference_noise

FloatArray = NDArray[np.float64]

JUMP_PX = 5.0  # a target step or innovation this far (px) off the expected one is a jump
JUMP_RATIO = 2.0  # ... plus this many times the predicted motion ||J h|| (the last target step)
JUMP_SNR = 4.0  # a feature jump's innovation >= this x the noise of a difference


class _StepMemory(Protocol):
    prev_step: FloatArray | None
    pending_step: FloatArray | None


StepKind = Literal["smooth", "jump", "retracted"]


def target_step_kind(step: FloatArray, memory: _StepMemory, jump_px: float | None) -> StepKind:
    """Classify the target's per-frame step ``s*_k - s*_{k-1}`` (the dynamic term of eq. 3.56
    times -h_t) against its recent motion, kept in ``memory``:

    - ``"jump"``: the step differs from the last smooth one (``memory.prev_step``, zero at
      first) by more than ``jump_px + JUMP_RATIO ||prev_step||`` (a turn of the motion, even
      a reversal, stays within it). It is kept as a candidate (``memory.pending_step``) until
      the next step decides it;
    - ``"retracted"``: the step after a candidate lies nearer the candidate than the motion
      before it: the target keeps its new motion (it started, sped up or turned), so the
      candidate was a velocity, not a jump; the detector re-anchors on the new motion;
    - ``"smooth"``: otherwise; a smooth step becomes the reference. A candidate followed by a
      step nearer the motion before it was an isolated discontinuity (a zoom change; a
      reference that jumps to a new segment) and stays a jump.

    ``jump_px`` None: every step is smooth.
    """
    pending, memory.pending_step = memory.pending_step, None
    if jump_px is None:
        memory.prev_step = step
        return "smooth"
    prev = np.zeros_like(step) if memory.prev_step is None else memory.prev_step
    if pending is not None and np.linalg.norm(step - pending) < np.linalg.norm(step - prev):
        memory.prev_step = step
        return "retracted"
    if float(np.linalg.norm(step - prev)) > jump_px + JUMP_RATIO * float(np.linalg.norm(prev)):
        memory.pending_step = step
        return "jump"
    memory.prev_step = step
    return "smooth"


def target_jump(step: FloatArray, memory: _StepMemory, jump_px: float | None) -> bool:
    """True when the target's step is a jump candidate (:func:`target_step_kind`), which is
    then no velocity to feed forward."""
    return target_step_kind(step, memory, jump_px) == "jump"


@dataclass
class JumpMemory:
    """The jump guard's memory of one episode."""

    prev_step: FloatArray | None = None  # the target's last smooth step per frame
    pending_step: FloatArray | None = None  # ... a candidate jump the next step decides
    hold: int = 0  # frames left to hold still after a target jump
    jumped: bool = False  # the last update was refused as a feature jump
    n_target_jumps: int = 0  # target jumps seen this episode
    n_feature_jumps: int = 0  # feature jumps (estimator restarts) this episode


class JumpGuard(Stage):
    """Target and feature jumps (module docstring), with the hold over ``latency`` frames
    (None: the episode's delay, ``ServoState.delay``, which the probe may have measured)."""

    name = "jump guard"

    def __init__(
        self, jump_px: float = JUMP_PX, jump_ratio: float = JUMP_RATIO, latency: int | None = None
    ) -> None:
        for label, w in (("jump_px", jump_px), ("jump_ratio", jump_ratio)):
            if isinstance(w, bool) or not np.isfinite(w) or w < 0:
                raise ValueError(f"{label} must be a finite number >= 0, got {w!r}")
        check_count("latency", latency, 0, none=True)
        self.jump_px, self.jump_ratio, self.latency = float(jump_px), float(jump_ratio), latency

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> JumpMemory:
        return JumpMemory()

    def limit_px(self, ep: ServoState, m: int) -> float:
        """The innovation's jump threshold: ``jump_px``, at least ``JUMP_SNR`` times the noise
        of a difference of ``m`` features at the probe's measured noise."""
        return max(self.jump_px, JUMP_SNR * difference_noise(ep.noise_px, m))

    def before_update(self, f: Frame, ep: ServoState, mine: JumpMemory) -> None:
        if f.step is None:
            return None
        before, candidate = mine.prev_step, mine.pending_step
        kind = target_step_kind(f.step, mine, self.jump_px)
        f.before = before
        if kind == "retracted":  # the candidate was the target's new velocity
            f.before = candidate
            mine.n_target_jumps -= 1
            mine.hold = 0
        if f.secant is not None:
            sec, J = f.secant, ep.estimator.J
            target = 0.0 if sec.de_dt is None else sec.de_dt * sec.h_t
            innovation = float(np.linalg.norm(sec.de - target - J @ sec.dq))
            limit = self.limit_px(ep, f.e.size) + self.jump_ratio * float(
                np.linalg.norm(J @ sec.dq)
            )
            if innovation > limit and not mine.jumped:
                mine.n_feature_jumps += 1
                mine.jumped = True
                ep.estimator.restart()
                f.secant = None
            else:
                mine.jumped = False  # a jump lasts one frame: a second large innovation is data
        if kind == "jump":
            mine.n_target_jumps += 1
            mine.hold = ep.delay if self.latency is None else self.latency
            f.jump, f.de_dt = True, None  # a jump of s* is not a target velocity
        return None

    def after_update(self, f: Frame, ep: ServoState, mine: JumpMemory) -> FloatArray | None:
        if mine.hold > 0:
            mine.hold -= 1  # the features still show the old optics: wait for the camera
            return np.zeros(f.q.size)
        return None
