"""The training callbacks, the evaluation log and the learning curve (imports SB3).

Counters go on across ``--resume``: evaluations and checkpoints fall on multiples of their
period in env steps since the run began, and the evaluation log keeps its rows up to the
checkpoint, so a resumed run's curve is the whole run's.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, CheckpointCallback, EvalCallback

from agents.sb3.files import META_ATTR


class Clock:
    """Wall time of the run, continued across resumes."""

    def __init__(self, offset: float = 0.0) -> None:
        self.offset = offset
        self.start = time.perf_counter()

    def elapsed(self) -> float:
        return self.offset + time.perf_counter() - self.start


class EvalLog:
    """The evaluation rows, written to CSV as they come (a resumed run keeps the rows up to
    its checkpoint)."""

    FIELDS = ("timesteps", "wall_time_s", "success_rate", "mean_reward", "mean_ep_length")

    def __init__(self, path: Path, keep_until: int | None = None) -> None:
        self.path = path
        self.rows: list[dict[str, float]] = []
        if keep_until is not None and path.is_file():
            with path.open() as f:
                self.rows = [
                    {k: float(v) for k, v in row.items()}
                    for row in csv.DictReader(f)
                    if float(row["timesteps"]) <= keep_until
                ]
        self._write()

    @property
    def last_timesteps(self) -> int | None:
        return int(self.rows[-1]["timesteps"]) if self.rows else None

    def add(self, *values: float) -> None:
        self.rows.append(dict(zip(self.FIELDS, values, strict=True)))
        self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with self.path.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=self.FIELDS)
            writer.writeheader()
            writer.writerows(self.rows)


def _continue_counter(callback: BaseCallback, n_envs: int) -> None:
    """Count calls since the run began (SB3 counts from each ``learn``)."""
    callback.n_calls = int(callback.model.num_timesteps) // max(n_envs, 1)


class TimedCheckpoint(CheckpointCallback):
    """SB3's checkpoints (model, replay buffer, VecNormalize) with the elapsed wall time in
    the model's metadata, keeping only the newest replay buffer (it is large)."""

    def __init__(self, clock: Clock, n_envs: int, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.clock, self.n_envs = clock, n_envs

    def _init_callback(self) -> None:
        super()._init_callback()
        _continue_counter(self, self.n_envs)

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            getattr(self.model, META_ATTR)["wall_time_s"] = self.clock.elapsed()
            getattr(self.model, META_ATTR)["num_timesteps"] = self.num_timesteps
            for old in Path(self.save_path).glob(f"{self.name_prefix}_replay_buffer_*.pkl"):
                old.unlink()
        return super()._on_step()


class ContinuedEval(EvalCallback):
    """SB3's ``EvalCallback`` whose period counts from the start of the run."""

    def __init__(self, n_envs: int, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.n_envs = n_envs

    def _init_callback(self) -> None:
        super()._init_callback()
        _continue_counter(self, self.n_envs)


class LogEval(BaseCallback):
    """After each evaluation: one row of ``log`` (steps, wall time, success rate, mean
    reward, length), then ``on_result(model, success rate, mean reward)`` (keeping the best)."""

    def __init__(
        self, log: EvalLog, clock: Clock, on_result: Callable[[Any, float, float], None]
    ) -> None:
        super().__init__()
        self.log, self.clock, self.on_result = log, clock, on_result

    def _on_step(self) -> bool:
        parent = self.parent
        assert isinstance(parent, EvalCallback)
        successes = parent._is_success_buffer
        rate = float(np.mean(successes)) if successes else 0.0
        reward = float(parent.last_mean_reward)
        length = float(np.mean(parent.evaluations_length[-1]))
        self.log.add(self.num_timesteps, self.clock.elapsed(), rate, reward, length)
        self.on_result(self.model, rate, reward)
        return True


class ProgressLog(BaseCallback):
    """A progress line every ``every`` env steps (steps, rate, time left, last evaluation),
    flushed: the progress bar of a run whose output goes to a log file."""

    def __init__(self, total: int, log: EvalLog, every: int = 5000) -> None:
        super().__init__()
        self.total, self.log, self.every = total, log, every
        self._start = time.perf_counter()
        self._steps0 = 0

    def _on_training_start(self) -> None:
        self._start, self._steps0 = time.perf_counter(), int(self.model.num_timesteps)

    def _on_step(self) -> bool:
        if self.num_timesteps % self.every < self.training_env.num_envs:
            rate = (self.num_timesteps - self._steps0) / max(
                time.perf_counter() - self._start, 1e-9
            )
            left = (self.total - self.num_timesteps) / max(rate, 1e-9) / 60
            row = self.log.rows[-1] if self.log.rows else None
            last = f", last eval {row['success_rate']:.0%} at {row['timesteps']:.0f}" if row else ""
            print(
                f"{self.num_timesteps}/{self.total} steps, {rate:.0f} steps/s, {left:.1f} min left"
                f"{last}",
                flush=True,
            )
        return True


def plot_learning_curve(rows: Sequence[dict[str, float]], path: Path, title: str) -> Path:
    """Success rate and mean reward against env steps and wall time (a 2 x 2 figure)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    steps = np.array([r["timesteps"] for r in rows], dtype=float)
    wall = np.array([r["wall_time_s"] for r in rows], dtype=float) / 60.0
    fig, axes = plt.subplots(2, 2, figsize=(10, 6.5), sharey="row")
    for col, (x, label) in enumerate(((steps, "env steps"), (wall, "wall time (min)"))):
        for row, (key, ylabel) in enumerate(
            (("success_rate", "success rate"), ("mean_reward", "mean episode reward"))
        ):
            ax = axes[row, col]
            ax.plot(x, [r[key] for r in rows], marker="o", markersize=3)
            ax.set_xlabel(label)
            ax.set_ylabel(ylabel)
            ax.grid(alpha=0.3)
        axes[0, col].set_ylim(-0.05, 1.05)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
