"""The study's figures (PNG), after the thesis's Figs. 5.4-5.23, from each run's first seed.

Every panel labels its axes with units and has a legend for what it overlays; every caption
names the agents and seeds drawn.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import cv2
import gymnasium as gym
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Ellipse

import uvs_gym  # registers the ids
from agents.factory import AGENT_NAMES, make
from agents.runner import Episode, run_episode
from agents.study.plan import Run
from uvs_gym.vision import shape_contours

gym.register_envs(uvs_gym)

Results = list[tuple[Run, list[Episode]]]
Figure = tuple[str, str]  # (caption, file name)


def _first(results: Results, **match: object) -> list[tuple[Run, Episode]]:
    """(run, first-seed episode) of the default-condition runs matching ``match``."""
    out = []
    for run, episodes in results:
        values = {
            "task": run.task,
            "agent": run.agent,
            "condition": run.condition,
            "reference": run.reference,
            **run.env_kwargs,
        }
        if (
            all(values.get(k) == v for k, v in match.items())
            and episodes
            and not episodes[0].failed
        ):
            out.append((run, episodes[0]))
    return out


def _references(results: Results, task: str) -> list[str]:
    """The references the default-condition runs of ``task`` followed, in plan order (the
    thesis's square, circle, sine, or those given with ``--reference``)."""
    names = [r.reference for r, _ in results if r.task == task and r.condition == "default"]
    return list(dict.fromkeys(n for n in names if n is not None))


def _kwargs(run: Run) -> dict[str, Any]:
    """The run's env arguments, with its episode length."""
    kwargs = dict(run.env_kwargs)
    if run.max_episode_steps is not None:
        kwargs["max_episode_steps"] = run.max_episode_steps
    return kwargs


def _replayed(run: Run, ep: Episode) -> tuple[np.ndarray, Episode, np.ndarray]:
    """The episode run again from its seed (episodes are deterministic) with the sensor image
    rendered: (the image at the start, the episode, the image at the end)."""
    env = gym.make(run.env_id, render_mode="rgb_array", render_overlay=False, **_kwargs(run))
    env.reset(seed=ep.seed)
    start = env.render()
    again = run_episode(env, make(run.builds, env, **run.agent_params), ep.seed)
    end = env.render()
    env.close()
    return np.asarray(start), again, np.asarray(end)


def _legend(ax: plt.Axes) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def _save(
    fig: plt.Figure,
    out: Path,
    name: str,
    caption: str,
    figures: list[Figure],
    shown: Iterable[tuple[str, int]],
) -> None:
    """Write ``fig``; its caption ends with the agents and seeds of the (agent, seed) pairs
    ``shown``."""
    pairs = list(shown)
    agents = list(dict.fromkeys(agent for agent, _ in pairs))
    seeds = sorted({seed for _, seed in pairs})
    plural = "s" if len(agents) > 1 else ""
    caption += f"; agent{plural} {', '.join(agents)}; seed{'s' if len(seeds) > 1 else ''} "
    fig.tight_layout()
    fig.savefig(out / name, dpi=90)
    plt.close(fig)
    figures.append((caption + ", ".join(map(str, seeds)), name))


def _image_plane(ax: plt.Axes, ep: Episode, width: int, height: int, title: str) -> None:
    """Each feature's path s (solid, o at the start) and its goal's s* (dotted, x at the end);
    the legend names the features, and the styles once."""
    n = ep.s.shape[1] // 2
    for k in range(n):
        x, y = ep.s[:, 2 * k], ep.s[:, 2 * k + 1]
        color = ax.plot(x, y, lw=1, label=f"feature {k + 1}: s")[0].get_color()
        ax.plot(
            ep.s_star[:, 2 * k],
            ep.s_star[:, 2 * k + 1],
            ":",
            color=color,
            lw=1,
            label=None if k else "s*",
        )
        ax.plot(x[0], y[0], "o", color=color, ms=4, label=None if k else "start")
        ax.plot(
            *ep.s_star[-1, 2 * k : 2 * k + 2], "x", color="k", ms=6, label=None if k else "final s*"
        )
    ax.legend(fontsize=6, ncol=2 if n > 2 else 1)
    ax.set_xlim(0, width)
    ax.set_ylim(height, 0)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (px)")
    ax.set_ylabel("y (px)")


def added_agents(results: Results, task: str) -> list[str]:
    """The agents from outside the project (not in ``AGENT_NAMES``) that ran ``task``, in
    plan order: the figures draw them beside the thesis's agents."""
    ran = (run.agent for run, _ in results if run.task == task)
    return list(dict.fromkeys(a for a in ran if a not in AGENT_NAMES))


def _align_runs(results: Results, task: str = "shape-align") -> list[tuple[Run, Episode]]:
    """The first-seed alignment episodes of IBVS (thesis 5.1.1 A), RLS (B) and of the agents
    from outside the project."""
    names = ("ibvs", "rls-gauss-newton", *added_agents(results, task))
    found = [_first(results, task=task, agent=a) for a in names]
    return [f[0] for f in found if f]


def _alignment(
    results: Results, out: Path, figures: list[Figure], task: str, name: str, caption: str
) -> None:
    """An alignment task's feature paths in the image, errors per feature and error norm."""
    runs = _align_runs(results, task)
    if not runs:
        return
    fig, axes = plt.subplots(3, len(runs), figsize=(5 * len(runs), 10), squeeze=False)
    for col, (run, ep) in enumerate(runs):
        who = f"{run.agent}, seed {ep.seed}"
        what = "tangent points" if ep.s.shape[1] > 6 else "bitangent midpoints"
        _image_plane(axes[0, col], ep, 320, 240, f"{who}: {what} s to s*")
        error = ep.s - ep.s_star
        for k in range(error.shape[1] // 2):
            for axis, style in ((0, "-"), (1, "--")):
                label = f"feature {k + 1} {'xy'[axis]}"
                axes[1, col].plot(ep.time_s, error[:, 2 * k + axis], style, lw=1, label=label)
        axes[1, col].set_xlabel("t (s)")
        axes[1, col].set_ylabel("s - s* (px)")
        axes[1, col].set_title(f"{who}: alignment errors per feature", fontsize=9)
        axes[1, col].legend(fontsize=6, ncol=3)
        _error_norm(axes[2, col], ep, f"{who}: error norm")
    _save(fig, out, name, caption, figures, [(run.agent, ep.seed) for run, ep in runs])


def _error_norm(ax: plt.Axes, ep: Episode, title: str, label: str = "true ||s - s*||") -> None:
    """The true error norm on a log scale, with the 1 px success line."""
    ax.semilogy(ep.time_s, np.maximum(ep.true_error_px, 1e-3), lw=1, label=label)
    ax.axhline(1.0, color="k", ls=":", lw=0.8, label=None if ax.lines[1:] else "1 px (success)")
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("true error norm (px)")
    ax.legend(fontsize=7)


def shape_align(results: Results, out: Path, figures: list[Figure]) -> None:
    """Figs. 5.4-5.5 and 5.8-5.9: feature trajectories, per-feature errors, error norms."""
    _alignment(
        results,
        out,
        figures,
        "shape-align",
        "shape_align.png",
        "Shape alignment: features, errors per feature and error norm (Figs. 5.4-5.5, 5.8-5.9)",
    )


def shape_align_6d(results: Results, out: Path, figures: list[Figure]) -> None:
    """Beyond the thesis: the six tangent points' paths in the image as the plate is aligned in
    six degrees of freedom (perspective bends them), errors per feature and error norm."""
    _alignment(
        results,
        out,
        figures,
        "shape-align-6d",
        "shape_align_6d.png",
        "Six-DOF shape alignment: tangent points in the image, errors per point and error norm",
    )


def camera_bump(results: Results, out: Path, figures: list[Figure]) -> None:
    """Beyond the thesis: each agent's true error around the camera bump (calibration stale)."""
    runs = [
        (r, eps[0]) for r, eps in results if r.task == "camera-bump" and eps and not eps[0].failed
    ]
    if not runs:
        return
    time_s = float(runs[0][0].env_kwargs["camera_bump"][0])
    fig, ax = plt.subplots(figsize=(7, 4))
    for run, ep in runs:
        _error_norm(ax, ep, "PA10 camera bumped mid-alignment", label=run.agent)
    ax.axvline(time_s, color="tab:red", lw=0.8, label=f"bump at {time_s:g} s")
    ax.legend(fontsize=7)
    _save(
        fig,
        out,
        "camera_bump.png",
        "Camera bump: true error against time; the calibration handed to agents is not updated",
        figures,
        [(run.agent, ep.seed) for run, ep in runs],
    )


def recognition(results: Results, out: Path, figures: list[Figure]) -> None:
    """Beyond the thesis: the sensor image with the most look-alikes at the start and at the
    end, every dark blob's outline, and the one whose tangent points the vision reported (the
    recognised plate). The episode is run again from its seed to render it."""
    found = [(r, e) for r, e in _first(results, task="recognition") if r.env_kwargs["distractors"]]
    if not found:
        return
    run, ep = max(found, key=lambda pair: pair[0].env_kwargs["distractors"])
    start, again, end = _replayed(run, ep)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    for ax, image, k, label in ((axes[0], start, 0, "initial"), (axes[1], end, -1, "final")):
        ax.imshow(image)
        seen = again.s[k].reshape(-1, 2)
        for contour in shape_contours(np.asarray(image)):
            closed = np.vstack([contour, contour[:1]])
            inside = cv2.pointPolygonTest(contour.astype(np.float32), seen.mean(0), False) > 0
            style = (
                ("-", "tab:red", "recognised plate")
                if inside
                else ("--", "tab:orange", "look-alike")
            )
            ax.plot(*closed.T, style[0], color=style[1], lw=1.2, label=style[2])
        ax.plot(*seen.T, "o", mfc="none", mec="tab:red", label="s")
        ax.plot(again.s_star[k, 0::2], again.s_star[k, 1::2], "x", color="tab:cyan", label="s*")
        handles, labels = ax.get_legend_handles_labels()
        unique = dict(zip(labels, handles, strict=True))
        ax.legend(unique.values(), unique.keys(), fontsize=7, loc="lower right")
        who = f"{run.agent}, seed {ep.seed}"
        ax.set_title(f"{who}: {label} image, {run.condition}", fontsize=9)
        ax.set_xlabel("x (px)")
        ax.set_ylabel("y (px)")
    _save(
        fig,
        out,
        "recognition.png",
        "Recognition among look-alikes: the sensor image, the dark blobs and the plate the vision "
        "recognised by its canonical curve",
        figures,
        [(run.agent, ep.seed)],
    )


def shape_align_controls(results: Results, out: Path, figures: list[Figure]) -> None:
    """Figs. 5.6 and 5.10: the commands as the robot-frame screw V_R of eq. 3.22 (V_x, V_z of
    the tool's point at the robot-frame origin and Omega_y, from the joint velocities through
    the robot Jacobian of the env's calibration, eq. 3.3) and per joint."""
    runs = _align_runs(results)
    if not runs:
        return
    fig, axes = plt.subplots(2, len(runs), figsize=(5 * len(runs), 6), squeeze=False)
    for col, (run, ep) in enumerate(runs):
        env = gym.make(run.env_id, **run.env_kwargs)
        calibration = env.unwrapped.calibration  # type: ignore[attr-defined]
        env.close()
        screw = np.array(
            [calibration.jacobian(q) @ u for q, u in zip(ep.q[:-1], ep.actions, strict=True)]
        )
        ax = axes[0, col]
        ax.plot(ep.time_s[1:], screw[:, 0], lw=1, label="V_x (m/s)")
        ax.plot(ep.time_s[1:], screw[:, 2], lw=1, label="V_z (m/s)")
        ax.plot(ep.time_s[1:], screw[:, 4], lw=1, label="Omega_y (rad/s)")
        who = f"{run.agent}, seed {ep.seed}"
        ax.set_title(f"{who}: screw V_R of eq. 3.22 (V at the robot origin)", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("V (m/s), Omega (rad/s)")
        ax.legend(fontsize=7)
        for j, name in enumerate(("joint 2", "joint 4", "joint 6")):
            axes[1, col].plot(ep.time_s[1:], ep.actions[:, j], label=name, lw=1)
        axes[1, col].set_title(f"{who}: joint velocity commands", fontsize=9)
        axes[1, col].set_xlabel("t (s)")
        axes[1, col].set_ylabel("joint velocity (rad/s)")
        axes[1, col].legend(fontsize=7)
    _save(
        fig,
        out,
        "shape_align_controls.png",
        "Shape alignment: control signals V_x, V_z, Omega_y and per joint (Figs. 5.6, 5.10)",
        figures,
        [(run.agent, ep.seed) for run, ep in runs],
    )


def camera_images(results: Results, out: Path, figures: list[Figure]) -> None:
    """Figs. 5.3 and 5.7: the camera image at the start and at the end of the alignment (at
    the taught pose, to within the final error), with the features s (o) and s* (x). The
    episode is run again from its seed (episodes are deterministic) to render it."""
    runs = _align_runs(results)
    if not runs:
        return
    fig, axes = plt.subplots(len(runs), 2, figsize=(9, 3.6 * len(runs)), squeeze=False)
    for row, (run, ep) in enumerate(runs):
        start, again, end = _replayed(run, ep)
        for col, (image, k, label) in enumerate(((start, 0, "initial"), (end, -1, "final"))):
            ax = axes[row, col]
            ax.imshow(image)
            ax.plot(again.s[k, 0::2], again.s[k, 1::2], "o", mfc="none", mec="tab:red", label="s")
            ax.plot(again.s_star[k, 0::2], again.s_star[k, 1::2], "x", color="tab:cyan", label="s*")
            error = again.true_error_px[k]
            ax.set_title(f"{run.agent}, seed {ep.seed}: {label} image ({error:.2f} px)", fontsize=9)
            ax.set_xlabel("x (px)")
            ax.set_ylabel("y (px)")
            ax.legend(fontsize=7, loc="lower right")
    _save(
        fig,
        out,
        "camera_images.png",
        "Shape alignment: initial and final camera images, features s and goal s* (Figs. 5.3, 5.7)",
        figures,
        [(run.agent, ep.seed) for run, ep in runs],
    )


def _trajectories(
    results: Results,
    out: Path,
    figures: list[Figure],
    task: str,
    agent: str,
    size: tuple[int, int],
    name: str,
    caption: str,
    **match: object,
) -> None:
    picked = [
        p
        for name in _references(results, task)
        for p in _first(results, task=task, agent=agent, reference=name, **match)[:1]
    ]
    if not picked:
        return
    fig, axes = plt.subplots(2, len(picked), figsize=(4.2 * len(picked), 6.5), squeeze=False)
    for col, (run, ep) in enumerate(picked):
        who = f"{run.agent}, seed {ep.seed}, {run.reference}"
        _image_plane(axes[0, col], ep, *size, f"{who}: feature s, midway targets s*")
        frames = ep.on_trajectory if ep.on_trajectory is not None else slice(None)
        axes[1, col].plot(
            ep.time_s[frames], ep.true_error_px[frames], lw=1, label="true ||s - s*||"
        )
        axes[1, col].set_title(f"{who}: on the path", fontsize=9)
        axes[1, col].set_xlabel("t (s)")
        axes[1, col].set_ylabel("tracking error (px)")
        axes[1, col].legend(fontsize=7)
    _save(fig, out, name, caption, figures, [(run.agent, ep.seed) for run, ep in picked])


def micro_steps(results: Results, out: Path, figures: list[Figure]) -> None:
    """Figs. 5.17-5.18: step responses and control signals at 1X and 4X (the thesis's agents
    and those from outside the project)."""
    added = added_agents(results, "micro-position")
    panels = [
        (z, p)
        for z in (1.0, 4.0)
        for p in _first(results, task="micro-position", zoom=z)
        if p[0].agent in ("rls-gauss-newton", "rls-optimal", "ibvs", *added)
    ]
    if not panels:
        return
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5))
    for col, zoom in enumerate((1.0, 4.0)):
        for z, (run, ep) in panels:
            if z != zoom:
                continue
            who = f"{run.agent}, seed {ep.seed}"
            axes[0, col].plot(ep.time_s, ep.true_error_px, label=who, lw=1)
            axes[1, col].plot(ep.time_s[1:], ep.actions[:, 0] * 1e3, label=f"{who}: v_x", lw=1)
        axes[0, col].set_title(f"{zoom:.0f}X: the tip's distance to the goal", fontsize=9)
        axes[0, col].set_ylabel("true error ||s - s*|| (px)")
        axes[1, col].set_title(f"{zoom:.0f}X: x stage command", fontsize=9)
        axes[1, col].set_ylabel("x stage command (mm/s)")
        for ax in axes[:, col]:
            ax.set_xlabel("t (s)")
            _legend(ax)
    _save(
        fig,
        out,
        "micro_steps.png",
        "Micropositioning step responses and control signals (Figs. 5.17-5.18)",
        figures,
        [(run.agent, ep.seed) for _, (run, ep) in panels],
    )


def ellipses(results: Results, out: Path, figures: list[Figure]) -> None:
    """Figs. 5.22-5.23: accuracy (centre) and precision (half height) per task and controller,
    over every seed's episode."""
    tasks = (
        ("position", "micro-position", None),
        *((name, "micro-trajectory", name) for name in _references(results, "micro-trajectory")),
    )
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    shown: list[tuple[str, int]] = []
    for col, zoom in enumerate((1.0, 4.0)):
        ax = axes[col]
        for agent, style in (("rls-gauss-newton", ":"), ("rls-optimal", "-")):
            for x, (_label, task, path) in enumerate(tasks):
                match = {"task": task, "agent": agent, "zoom": zoom}
                if path:
                    match["reference"] = path
                picked = [
                    (r, eps)
                    for r, eps in results
                    if r.condition == "default"
                    and all(
                        {
                            "task": r.task,
                            "agent": r.agent,
                            "reference": r.reference,
                            **r.env_kwargs,
                        }.get(k)
                        == v
                        for k, v in match.items()
                    )
                ]
                episodes = [ep for _, eps in picked for ep in eps if not ep.failed]
                errors = [
                    ep.error_m[ep.on_trajectory]
                    if ep.on_trajectory is not None
                    else ep.error_m[-33:]
                    for ep in episodes
                ]
                if not errors:
                    continue
                shown += [(agent, ep.seed) for ep in episodes]
                e = np.concatenate(errors) * 1e6
                ax.add_patch(
                    Ellipse(
                        (x, e.mean()),
                        0.5,
                        2 * e.std(),
                        fill=False,
                        ls=style,
                        label=f"{agent}: height 2 x precision (std)" if x == 0 else None,
                    )
                )
                centre = "centre: accuracy (mean)" if x == 0 and agent == "rls-optimal" else None
                ax.plot(x, e.mean(), "k.", ms=3, label=centre)
        ax.set_xticks(range(len(tasks)), [t[0] for t in tasks])
        ax.set_xlim(-0.6, len(tasks) - 0.4)
        ax.autoscale(axis="y")
        ax.set_ylim(bottom=0)
        ax.set_xlabel("task (positioning: last second; trajectories: the lap)")
        ax.set_ylabel("true error on the object (um)")
        ax.set_title(f"{zoom:.0f}X", fontsize=9)
        _legend(ax)
    if shown:
        _save(
            fig,
            out,
            "ellipses.png",
            "Accuracy and precision ellipses, Gauss-Newton (dotted) and optimal (solid) "
            "(Figs. 5.22-5.23): centre at the accuracy (mean true error), height twice the "
            "precision (its standard deviation, one either side), width arbitrary; "
            "all seeds pooled",
            figures,
            shown,
        )
    else:
        plt.close(fig)


def jacobian_error(results: Results, out: Path, figures: list[Figure]) -> None:
    """How fast the online estimates approach the true composite Jacobian."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.5))
    shown: list[tuple[str, int]] = []
    for ax, (task, match) in zip(
        axes, (("shape-align", {}), ("micro-position", {"zoom": 1.0})), strict=True
    ):
        for run, ep in _first(results, task=task, **match):
            if ep.jacobian_error is not None and np.isfinite(ep.jacobian_error).any():
                ax.semilogy(
                    ep.time_s, ep.jacobian_error, label=f"{run.agent}, seed {ep.seed}", lw=1
                )
                shown.append((run.agent, ep.seed))
        ax.set_title(f"{task}: ||J_est - J|| / ||J|| (Frobenius)", fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_ylabel("relative Jacobian error (unitless)")
        _legend(ax)
    if shown:
        _save(
            fig,
            out,
            "jacobian_error.png",
            "Jacobian estimate error against time (relative to the true composite Jacobian)",
            figures,
            shown,
        )
    else:
        plt.close(fig)


def speed(results: Results, out: Path, figures: list[Figure]) -> None:
    speed_runs = [
        (run, [ep for ep in eps if not ep.failed and ep.on_trajectory is not None])
        for run, eps in results
        if run.task == "speed"
    ]
    points = sorted(
        (
            run.agent,
            30 * run.env_kwargs["n_p"],
            float(np.mean([ep.true_error_px[ep.on_trajectory].mean() for ep in eps])),
        )
        for run, eps in speed_runs
        if eps
    )
    if not points:
        return
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for agent in dict.fromkeys(p[0] for p in points):
        mine = [p[1:] for p in points if p[0] == agent]
        ax.plot(*zip(*mine, strict=True), "o-", label=f"{agent} (mean over seeds)")
    ax.axhline(7.65, color="k", ls=":", lw=0.8, label="thesis circle, 7.65 px (Table 5.1)")
    ax.set_title("PA10 circle", fontsize=9)
    ax.set_xlabel("target speed v_mid (px/s)")
    ax.set_ylabel("accuracy: mean true error on the lap (px)")
    ax.legend(fontsize=7)
    shown = [(run.agent, ep.seed) for run, eps in speed_runs for ep in eps]
    _save(fig, out, "speed.png", "PA10 circle: accuracy against target speed", figures, shown)


def all_figures(results: Results, out: Path) -> list[Figure]:
    """Every figure the results allow, written to ``out``; (caption, file name) each."""
    out.mkdir(parents=True, exist_ok=True)
    figures: list[Figure] = []
    makers: list[Callable[[Results, Path, list[Figure]], None]] = [
        camera_images,
        shape_align,
        shape_align_controls,
        shape_align_6d,
        camera_bump,
        recognition,
        lambda r, o, f: _trajectories(
            r,
            o,
            f,
            "pa10-trajectory",
            "rls-gauss-newton",
            (320, 240),
            "pa10_trajectories.png",
            "PA10 trajectories and tracking error, RLS-Gauss-Newton (Figs. 5.11-5.13)",
        ),
        micro_steps,
        lambda r, o, f: _trajectories(
            r,
            o,
            f,
            "micro-trajectory",
            "rls-optimal",
            (640, 480),
            "micro_trajectories.png",
            "Micro trajectories and tracking error at 1X, optimal control (Figs. 5.19-5.21)",
            zoom=1.0,
        ),
        ellipses,
        jacobian_error,
        speed,
    ]
    for draw in makers:
        draw(results, out, figures)
    for task, size, match in (
        ("pa10-trajectory", (320, 240), {}),
        ("micro-trajectory", (640, 480), {"zoom": 1.0}),
    ):
        for agent in added_agents(results, task):
            slug = re.sub(r"[^A-Za-z0-9]+", "_", agent).strip("_")
            name = f"{task.replace('-', '_')}_{slug}.png"
            caption = f"{task}: trajectories and tracking error, {agent}"
            _trajectories(results, out, figures, task, agent, size, name, caption, **match)
    return figures
