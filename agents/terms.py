"""What the law servoes on, beyond the error as seen: the features predicted over the
latency (a Smith predictor) and the integral of the error.

Prediction over the delay. The encoders are current, the features are d frames old, so the
law is fed the features predicted for now,

    s_hat_k = s_k + J_k (theta_k - theta_{k-d}),    e_hat_k = s_hat_k - s*_k,

in place of e_k in eq. 3.39 and 3.42, and a moving target's next step extrapolated from its
last two, ``-(2 step_k - step_{k-1}) / T``. Without it a model-free tracker lags its target by
the d frames of latency (1 px at n_p = 1 px per frame); the thesis's cameras had no latency to
compensate, so its law runs without.

Integral action: eq. 3.39 on ``e + ki int e dt`` (a PI law; on the arm it absorbs the
feed-forward's error from a J that changes along the path).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from agents.pipeline import Frame, ServoState, Stage

FloatArray = NDArray[np.float64]


class Predictor(Stage):
    """The features predicted over the latency and the target's next step (module
    docstring)."""

    name = "predictor"

    def after_update(self, f: Frame, ep: ServoState, mine: None) -> None:
        f.e = f.e + ep.estimator.J @ (f.q - ep.q_seen())  # the features now, not d frames ago
        if f.de_dt is not None and f.before is not None:  # the target's next step, extrapolated
            f.de_dt = f.de_dt + (f.de_dt + f.before / f.dt)  # -(2 step_k - step_{k-1}) / T
        return None


@dataclass
class IntegralMemory:
    """The integral of the (predicted) error so far, px s."""

    value: Any = 0.0


class Integral(Stage):
    """Integral action at gain ``ki`` (1/s): the law sees ``e + ki int e dt``."""

    name = "integral"

    def __init__(self, ki: float) -> None:
        if isinstance(ki, bool) or not (np.isfinite(ki) and ki != 0):
            raise ValueError(f"ki must be a finite non-zero gain, got {ki!r}")
        self.ki = float(ki)

    def new_state(self, obs: Mapping[str, FloatArray], ep: ServoState) -> IntegralMemory:
        return IntegralMemory()

    def after_update(self, f: Frame, ep: ServoState, mine: IntegralMemory) -> None:
        mine.value = mine.value + f.e * f.dt
        f.e = f.e + self.ki * mine.value
        return None
