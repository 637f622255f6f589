"""Moving targets of the trajectory tasks: midway targets along a reference, frame by frame."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from uvs_gym.trajectories import MidwayTargets, ReferencePath

FloatArray = NDArray[np.float64]


class TrajectorySchedule:
    """The desired feature at each camera frame (thesis 5.1.2, eq. 5.1).

    For ``lead_in_frames`` frames the target waits at the path's start; then the linear
    interpolator (:class:`uvs_gym.trajectories.MidwayTargets`) moves it ``n_p`` px along the
    path per frame (v_mid = n_p * fps) for one lap of a closed path or to the end of an open
    one, after which the episode is over. The targets are computed once, so the schedule is a
    cheap, pure function of the frame index and the env stays deterministic.
    """

    def __init__(self, path: ReferencePath, n_p: float, fps: float, lead_in_frames: int) -> None:
        interpolator = MidwayTargets(path, n_p, fps)  # checks n_p and fps
        self.path = path
        self.n_p = interpolator.n_p
        self.frame_period = 1.0 / interpolator.fps
        self.lead_in_frames = int(lead_in_frames)
        self.lap_frames = interpolator.frames_per_lap
        start = interpolator.current[None]
        self._targets = np.vstack([start, interpolator.preview(self.lap_frames)])

    @property
    def episode_frames(self) -> int:
        return self.lead_in_frames + self.lap_frames

    def frame(self, time_s: float) -> int:
        return round(time_s / self.frame_period)

    def target(self, time_s: float) -> FloatArray:
        """The current midway target (2,) in px."""
        moving = min(max(self.frame(time_s) - self.lead_in_frames, 0), self.lap_frames)
        return self._targets[moving]

    def on_path(self, time_s: float) -> bool:
        """True on frames where the target moves along the path (the frames Table 5.1 uses)."""
        return self.lead_in_frames < self.frame(time_s) <= self.episode_frames

    def over(self, time_s: float) -> bool:
        return self.frame(time_s) >= self.episode_frames
