"""The per-frame pipeline of the model-free agents: one frame's context and the stage protocol.

Each camera frame :class:`agents.controllers.ModelFreeAgent`

1. builds a :class:`Frame` (the error e_k = s_k - s*_k of eq. 3.27, the target's step and the
   dynamic term of eq. 3.56, and the secant of the frames the features came from);
2. runs every stage's :meth:`Stage.before_update`, in order;
3. updates the estimator with the secant (eq. 3.54-3.55, or the estimator's own rule);
4. runs every stage's :meth:`Stage.after_update`, in order;
5. hands the control law what the stages left in the frame (e, s*, de/dt).

A hook that returns a joint velocity ends the frame with it (the probe's moves, a hold, a
sweep); a hook may instead change what the law sees (``Frame.e``, ``Frame.sd``,
``Frame.de_dt``) or refuse the secant (``Frame.secant = None``). Everything a stage remembers
within an episode lives in its own memory, made by :meth:`Stage.new_state` and kept in
:attr:`ServoState.memory` under the stage's name, so one agent serves a batch of envs.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from agents.estimators import JacobianEstimator

FloatArray = NDArray[np.float64]

EXCITATION_SNR = 3.0  # an update's feature motion >= this x the noise of a difference


def difference_noise(sigma: float, m: int) -> float:
    """The expected norm of the noise of a difference of two frames, ``sigma sqrt(2 m)``."""
    return float(sigma) * float(np.sqrt(2 * m))


def check_count(name: str, v: object, low: int, none: bool = False) -> None:
    """ValueError naming ``name`` unless ``v`` is an integer >= ``low`` (or None, if ``none``)."""
    if v is None and none:
        return
    if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < low:
        raise ValueError(f"{name} must be an integer >= {low}{' or None' * none}, got {v!r}")


def check_points(stage: str, m: int) -> None:
    """ValueError naming ``stage`` unless ``m`` feature values are (x, y) pairs of points."""
    if m % 2 or m < 2:
        raise ValueError(f"{stage} needs point features, (x, y) pairs; this env has {m} values")


@dataclass
class Secant:
    """One estimator update's data: ``h_theta``, ``Delta e``, the dynamic term and h_t."""

    dq: FloatArray
    de: FloatArray
    de_dt: FloatArray | None
    h_t: float


@dataclass
class Frame:
    """What one camera frame gives the pipeline. Stages read it and may change the law's part
    (``e``, ``sd``, ``de_dt``), refuse the update (``secant``) or flag what happened."""

    q: FloatArray  # encoders theta_k (current)
    s: FloatArray  # features s_k as seen (``latency`` frames old)
    sd: FloatArray  # desired features s*_k; the law's goal
    e: FloatArray  # the error the law servoes on, s_k - s*_k (eq. 3.27) until a stage changes it
    valid: bool  # the features of this frame are valid (``info["features_valid"]``)
    dt: float  # camera period T
    t: float  # time of this frame since the episode start
    h_t: float  # time since the last valid frame used (eq. 3.56's h_t)
    step: FloatArray | None = None  # the target's step per frame, s*_k - s*_{k-1}
    de_dt: FloatArray | None = None  # the law's dynamic term (eq. 3.56); None: static target
    before: FloatArray | None = None  # the target's step before this one (to extrapolate)
    secant: Secant | None = None  # the update of this frame (None: none, or refused)
    jump: bool = False  # the target jumped this frame (no velocity to feed forward)
    goal_ended: bool = False  # a move to a joint goal ended this frame


@dataclass
class ServoState:
    """Per-episode memory of a model-free agent. Frames count camera frames from the episode
    start (the first ``act``); the features seen at frame k show the robot at frame k - d
    (``delay``: the agent's ``feature_delay``, until the probe measures another)."""

    estimator: JacobianEstimator
    q_hist: deque[FloatArray]  # encoders of the last frames, newest last (every frame)
    rate: FloatArray  # the law's joint-space rate (n x n): Kp, or 1/s for the optimal law
    dt: float  # camera period T
    min_step_px: float | None = None  # the excitation threshold (``ModelFreeAgent``)
    started: bool = False  # the estimator has its J0 (given, or the probe's)
    noise_px: float = 0.0  # the pixel noise measured by the probe (0 with J0 given)
    frame: int = -1  # the current frame
    seen: int = 0  # the frame whose robot state the current features show
    prev_seen: int | None = None  # ... the same for the last valid features used, e_{k-1}
    prev_e: FloatArray | None = None  # e_{k-1} of the last valid frame
    prev_sd: FloatArray | None = None  # s*_{k-1}
    prev_t: float = 0.0
    t: float = 0.0  # time since the episode start (frames x T)
    last_step: FloatArray | None = None  # the target's last step per frame
    memory: dict[str, Any] = field(default_factory=dict)  # each stage's, by its name
    delay: int = 0  # d, frames by which the features lag the encoders this episode

    def set_delay(self, delay: int) -> None:
        """The episode's delay becomes ``delay`` (measured by the probe): the encoder history
        keeps as many frames beyond it as before, and the frame the current features show
        moves with it."""
        maxlen = self.q_hist.maxlen
        extra = len(self.q_hist) if maxlen is None else maxlen - self.delay
        self.q_hist = deque(self.q_hist, maxlen=delay + extra)
        self.seen = max(self.seen + self.delay - delay, 0)
        self.delay = int(delay)

    def q_at(self, frame: int | None) -> FloatArray | None:
        """The encoders at ``frame``, None when it is older than the history (or None)."""
        if frame is None:
            return None
        back = self.frame - frame
        return self.q_hist[-1 - back] if 0 <= back < len(self.q_hist) else None

    def q_seen(self) -> FloatArray:
        """The encoders at the frame the features show (the oldest kept if beyond history)."""
        q = self.q_at(self.seen)
        return self.q_hist[0] if q is None else q

    def start(self, J0: FloatArray, P0: FloatArray, noise_px: float) -> None:
        """Start the estimate from a probe: its J0, the covariance of its moves P0 =
        (DQ^T DQ)^-1 (in the axes' units, so the gain is right on any scale; not finite when
        the probe did not move) and its measured pixel noise; then the excitation threshold
        (:meth:`excitation`)."""
        self.estimator.match_noise(noise_px)
        self.estimator.start(J0, P0 if bool(np.isfinite(P0).all()) else None)
        self.noise_px = float(noise_px)
        self.started = True
        self.excitation(J0)

    def excitation(self, J0: FloatArray) -> None:
        """The estimator's ``min_step``: the joint step moving the features
        ``max(min_step_px, EXCITATION_SNR x sigma sqrt(2 m))`` along J0's most sensitive axis
        (its largest column norm), so an update's secant stands above the noise of a feature
        difference (None ``min_step_px``: the estimator's own)."""
        if self.min_step_px is None:
            return
        gain = float(np.max(np.linalg.norm(J0, axis=0)))
        if gain > 0 and np.isfinite(gain):
            noise = difference_noise(self.noise_px, J0.shape[0])
            self.estimator.min_step = max(self.min_step_px, EXCITATION_SNR * noise) / gain


class Stage:
    """One step of the per-frame pipeline (module docstring); its hooks do nothing by default.

    A stage keeps nothing on ``self`` that changes within an episode: :meth:`new_state` makes
    its memory for an episode, handed back to each hook as ``mine``.
    """

    name: ClassVar[str]  # the key of its memory in ``ServoState.memory``; one stage per name

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> Any:
        """The stage's memory for an episode starting at ``obs`` (ValueError where the stage
        cannot serve these features)."""
        return None

    def before_update(self, f: Frame, ep: ServoState, mine: Any) -> FloatArray | None:
        """Before the estimator's update: an action that ends the frame, or None."""
        return None

    def after_update(self, f: Frame, ep: ServoState, mine: Any) -> FloatArray | None:
        """After the estimator's update, before the law: an action that ends the frame, or
        None."""
        return None
