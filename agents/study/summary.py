"""From episodes to the study's table rows (the ``rows`` of ``summary.json``).

Per episode, by task kind (thesis 5.1-5.2 definitions, ``uvs_gym.metrics``):

- align: accuracy and precision of the true error over the last second; success = final
  true error below 1 px;
- position: the response is the feature's distance to the goal; settling time = when it
  stays within 3 % of the step (``settling_time``), measured from the start of the step
  (probing included; the probing time, the leading frames without a Jacobian estimate, is
  reported apart); accuracy and precision of the true error after settling (over the last
  second if it never settles); success = settled and final error below 1 px;
- where the episode recorded the true features (pixel-mode recognition among look-alikes):
  the fraction of valid frames whose observed features are within ``RIGHT_PX`` rms of the
  true ones, i.e. the vision picked the tool plate and ordered its points right;
- trajectory: accuracy and precision of the tracking error over the lap's frames; success =
  ``uvs_gym.metrics.tracking_success``: the lap completed with the feature in view and its
  accuracy below ``TRACKING_SUCCESS_PX`` (an agent that holds still completes its lap too);
  ``lap_completed`` apart.

A row averages the per-episode accuracy and precision over its seeds, takes the median
settling time and the median and 95th percentile of the final true error, and keeps the
per-seed values (``per_seed``) for intervals (``agents.study.stats``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.runner import Episode
from agents.study.plan import Run
from agents.study.thesis import thesis_entry
from uvs_gym.metrics import accuracy_precision, settling_time, tracking_success

SUCCESS_PX = 1.0
RIGHT_PX = 3.0  # a frame's features are the right ones within this rms of the true ones
# per-seed values kept in each row (besides success and the final error), for intervals
PER_SEED = (
    "accuracy_px",
    "precision_px",
    "accuracy_m",
    "precision_m",
    "settling_time_s",
    "probing_time_s",
    "right_features_rate",
)


def _metres_per_px(ep: Episode) -> float:
    good = np.isfinite(ep.error_m) & (ep.true_error_px > 0)
    return float(np.median(ep.error_m[good] / ep.true_error_px[good])) if good.any() else np.nan


def episode_metrics(run: Run, ep: Episode) -> dict[str, Any]:
    """Accuracy/precision (px and m), settling time and success of one episode (and on a
    trajectory whether the lap was completed)."""
    lap: dict[str, bool] = {"lap_completed": False} if run.kind == "trajectory" else {}
    if ep.failed or len(ep.true_error_px) < 2:
        return {"success": False, "failed": ep.failed or "no steps", **lap}
    e = ep.true_error_px
    fps = 1.0 / float(np.median(np.diff(ep.time_s)))
    last = slice(-max(1, round(fps)), None)  # the last second
    settle = None
    if run.kind == "trajectory":
        frames = ep.on_trajectory if ep.on_trajectory is not None else np.ones(len(e), bool)
        window = e[frames & np.isfinite(e)]
        lap = {"lap_completed": bool(ep.truncated and not ep.features_lost)}
        success = tracking_success(e, frames, lap["lap_completed"])
    else:
        window = e[last]
        success = bool(e[-1] < SUCCESS_PX and not ep.features_lost)  # inf, nan: no success
        if (run.kind == "position" or _change_time(run) is not None) and np.isfinite(e).all():
            start = _change_index(run, ep)
            settle = _settled_at(run, ep.time_s[start:], e[start:])
            if settle is not None:
                window = e[ep.time_s >= settle]
                settle -= ep.time_s[start]
            success = success and settle is not None
    if len(window) == 0 or not np.isfinite(window).all():
        return {"success": False, "failed": None, "final_true_error_px": float(e[-1]), **lap}
    accuracy, precision = accuracy_precision(window)
    scale = _metres_per_px(ep)
    return {
        "probing_time_s": _probing_time(ep),
        "success": bool(success),
        "failed": None,
        "accuracy_px": accuracy,
        "precision_px": precision,
        "accuracy_m": accuracy * scale,
        "precision_m": precision * scale,
        "settling_time_s": settle,
        "final_true_error_px": float(e[-1]),
        "final_true_error_m": float(ep.error_m[-1]),
        "right_features_rate": _right_features_rate(ep),
        **lap,
    }


def _right_features_rate(ep: Episode) -> float | None:
    """The fraction of valid frames whose features are within RIGHT_PX rms of the true ones
    (None unless the episode recorded them)."""
    if ep.s_true is None:
        return None
    frames = ep.valid & np.isfinite(ep.s_true).all(axis=1)
    if not frames.any():
        return 0.0
    rms = np.sqrt(np.mean((ep.s[frames] - ep.s_true[frames]) ** 2, axis=1))
    return float(np.mean(rms < RIGHT_PX))


def _probing_time(ep: Episode) -> float | None:
    """How long the agent probed before it had a Jacobian estimate (its leading frames
    without one), None for an agent that does not estimate one."""
    if ep.jacobian_error is None or len(ep.jacobian_error) == 0:
        return None
    has = np.flatnonzero(np.isfinite(ep.jacobian_error))
    first = int(has[0]) if len(has) else len(ep.time_s) - 1
    return float(ep.time_s[first] - ep.time_s[0])


def _settled_at(run: Run, t: np.ndarray, e: np.ndarray) -> float | None:
    """When the error settles: within 3 % of the step (thesis 5.2.2); after a zoom change or
    a camera bump, whose jump is small, once it stays below 1 px."""
    if _change_time(run) is not None:
        if len(e) == 0:  # the episode ended before the change
            return None
        outside = np.flatnonzero(e >= SUCCESS_PX)
        if len(outside) == 0:
            return float(t[0])
        return None if outside[-1] == len(e) - 1 else float(t[outside[-1] + 1])
    try:
        return settling_time(t, e, band=0.03, final=0.0)
    except ValueError:  # no step to settle from
        return None


def _change_time(run: Run) -> float | None:
    """When the set-up changes during the episode: the last zoom change, or the camera bump;
    None when it does not."""
    schedule, bump = run.env_kwargs.get("zoom_schedule"), run.env_kwargs.get("camera_bump")
    if schedule:
        return float(schedule[-1][0])
    return float(bump[0]) if bump else None


def _change_index(run: Run, ep: Episode) -> int:
    """Where the measured response starts: the reset, or the change if there is one."""
    change = _change_time(run)
    return 0 if change is None else int(np.searchsorted(ep.time_s, change - 1e-9))


def _mean(values: list[Any]) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.mean(v)) if v else None


def _median(values: list[Any]) -> float | None:
    v = [x for x in values if x is not None and np.isfinite(x)]
    return float(np.median(v)) if v else None


def summarize(run: Run, episodes: list[Episode]) -> dict[str, Any]:
    """One ``summary.json`` row for ``run`` over its episodes (one per seed)."""
    per = [episode_metrics(run, ep) for ep in episodes]
    finals = [p.get("final_true_error_px") for p in per]
    finite_finals = [f for f in finals if f is not None and np.isfinite(f)]
    return {
        "task": run.task,
        "env_id": run.env_id,
        "env_kwargs": {
            k: (
                list(map(list, v)) if k == "zoom_schedule" else list(v) if k == "camera_bump" else v
            )
            for k, v in run.env_kwargs.items()
        },
        "agent": run.agent,
        "kind": run.kind,
        "plan": run.plan,  # the SHA-256 of the plan file the run came from
        "condition": run.condition,
        "reference": run.reference,  # the trajectory tables' reference, by name
        "seeds": [ep.seed for ep in episodes],
        "success_rate": float(np.mean([p["success"] for p in per])) if per else 0.0,
        "accuracy_px": _mean([p.get("accuracy_px") for p in per]),
        "precision_px": _mean([p.get("precision_px") for p in per]),
        "accuracy_m": _mean([p.get("accuracy_m") for p in per]),
        "precision_m": _mean([p.get("precision_m") for p in per]),
        "settling_time_s": _median([p.get("settling_time_s") for p in per]),  # None: no step
        "final_true_error_px": _median(finals),
        "final_true_error_p95_px": float(np.percentile(finite_finals, 95))
        if finite_finals
        else None,
        "final_true_error_m": _median([p.get("final_true_error_m") for p in per]),
        "failures": [p["failed"] for p in per if p.get("failed")],
        "probing_time_s": _median([p.get("probing_time_s") for p in per]),
        "right_features_rate": _mean([p.get("right_features_rate") for p in per]),
        "per_seed": {  # in the order of "seeds", for intervals and paired comparisons
            "success": [bool(p["success"]) for p in per],
            "final_true_error_px": finals,
            **{k: [p.get(k) for p in per] for k in PER_SEED},
            **(
                {"lap_completed": [bool(p["lap_completed"]) for p in per]}
                if run.kind == "trajectory"
                else {}
            ),
        },
        "thesis": thesis_entry(run.task, run.agent, run.key)
        if run.condition == "default"
        else None,
    }
