"""Moving targets of the trajectory tasks: midway targets along a reference, frame by frame."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from uvs_gym.envs.checks import check_number
from uvs_gym.envs.point import WINDOW_PX
from uvs_gym.trajectories import (
    REFERENCES,
    MidwayTargets,
    ReferencePath,
    check_fits,
    polyline,
    reference_path,
)

FloatArray = NDArray[np.float64]
# a trajectory env's ``trajectory``: a reference's name, (N, 2) waypoints in px, or a path (or
# its to_dict form)
Trajectory = str | ArrayLike | ReferencePath | Mapping[str, Any]
# the common arguments whose default differs on a trajectory ID: the lap is the episode, so a
# success (being on the target) does not end it
TRAJECTORY_DEFAULTS: dict[str, Any] = {"terminate_on_success": False}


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


LEAD_IN_S = 1.0  # the target waits at the start point this long before it moves
START_OFFSET_PX = 3.0  # the tracked point starts within this many px (per axis) of the start


def reference_of(
    trajectory: Trajectory, reference_size: float | None, width: int, height: int
) -> ReferencePath:
    """The reference a trajectory env's ``trajectory`` argument names, checked: a known name
    (sized by ``reference_size``), an (N, 2) array-like of waypoints in px
    (:func:`uvs_gym.trajectories.polyline`), a :class:`ReferencePath` or its
    :meth:`~uvs_gym.trajectories.ReferencePath.to_dict` mapping, staying half a
    tracking window (25 px) inside the ``width`` x ``height`` image."""
    if isinstance(trajectory, str):
        if trajectory not in REFERENCES:
            raise ValueError(
                f"trajectory={trajectory!r} is not valid; choose one of {REFERENCES} or give "
                "(N, 2) waypoints in px"
            )
        if reference_size is not None:
            check_number("reference_size", reference_size, 0.0, strict=True)
        path = reference_path(trajectory, width=width, height=height, size=reference_size)
    else:
        if reference_size is not None:
            raise ValueError(
                "reference_size sizes the named references only; scale the waypoints of "
                "trajectory= instead"
            )
        try:
            if isinstance(trajectory, ReferencePath):
                path = trajectory
            elif isinstance(trajectory, Mapping):  # ReferencePath.to_dict: an env spec's form
                path = ReferencePath.from_dict(trajectory)
            else:
                path = polyline(trajectory)
        except ValueError as error:
            raise ValueError(f"trajectory: {error}") from None
    try:  # half the tracking window: the tracker's window must stay in the image
        check_fits(path, width, height, margin=WINDOW_PX / 2)
    except ValueError as error:
        raise ValueError(f"trajectory: {error}") from None
    return path


def trajectory_schedule(
    trajectory: Trajectory,
    n_p: float,
    reference_size: float | None,
    width: int,
    height: int,
    fps: float,
) -> TrajectorySchedule:
    """The schedule of a trajectory env's arguments, checked: a valid reference
    (:func:`reference_of`) and ``n_p`` > 0."""
    check_number("n_p", n_p, 0.0, strict=True)
    path = reference_of(trajectory, reference_size, width, height)
    return TrajectorySchedule(path, float(n_p), fps, round(LEAD_IN_S * fps))


class FollowsSchedule:
    """Task side of a trajectory task: midway targets as the goal, the lap as the episode."""

    schedule: TrajectorySchedule

    def desired(self, time_s: float) -> tuple[FloatArray, FloatArray]:
        target = self.schedule.target(time_s)
        return target, target

    def truncated(self, time_s: float) -> bool:
        return self.schedule.over(time_s)

    def info(self, time_s: float) -> dict[str, Any]:
        return {"on_trajectory": self.schedule.on_path(time_s)}
