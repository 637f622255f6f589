"""The study's episode file: every finished episode is appended at once, so a study that is
killed loses at most the episodes in flight and can be resumed (``compare_agents.py --resume``).

In the output folder, ``study.json`` says which study it holds: a digest of its expanded runs
and seeds (:func:`study_digest`), and the arguments that gave them; ``episodes.jsonl`` holds one
line of strict JSON per finished episode: its run's index and label, its seed and the whole
:class:`~agents.runner.Episode`, its arrays in a compressed ``.npz`` as base64 (exact, NaN and
infinity kept), each line flushed and fsync'd. A torn last line (a kill mid-write) is dropped
with a warning; a resumed study reads the episodes back equal to those it wrote, so its
summary, report and figures are those of a study that was never stopped.
"""

from __future__ import annotations

import base64
import dataclasses
import hashlib
import io
import json
import os
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

import numpy as np

from agents.jsonio import dumps, strict
from agents.runner import Episode
from agents.study.plan import Run

STUDY = "study.json"
EPISODES = "episodes.jsonl"
_ARRAYS = "npz_base64"  # the key of an episode's arrays

Done = dict[tuple[int, int], Episode]  # (run index, seed) -> episode


class StudyMismatch(ValueError):
    """The output folder holds another study than the one asked for, or none to resume."""


def study_digest(runs: Sequence[Run], seeds: Sequence[int]) -> str:
    """SHA-256 of what defines the study's episodes: every run's fields (but ``origin``, which
    only says where the plan wrote it) in order, and the seeds."""
    described = [
        {k: v for k, v in dataclasses.asdict(run).items() if k != "origin"} for run in runs
    ]
    text = json.dumps(strict({"runs": described, "seeds": list(seeds)}), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def encode(episode: Episode) -> dict[str, Any]:
    """The episode as strict-JSON-able data that :func:`decode` turns back into an equal one:
    its arrays in one compressed ``.npz`` (base64), its other fields as they are."""
    fields: dict[str, Any] = {}
    arrays: dict[str, np.ndarray] = {}
    for field in dataclasses.fields(Episode):
        value = getattr(episode, field.name)
        (arrays if isinstance(value, np.ndarray) else fields)[field.name] = value
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **arrays)  # type: ignore[arg-type]
    return {**fields, _ARRAYS: base64.b64encode(buffer.getvalue()).decode("ascii")}


def decode(data: Mapping[str, Any]) -> Episode:
    """The episode :func:`encode` gave ``data`` for."""
    fields = {k: v for k, v in data.items() if k != _ARRAYS}
    with np.load(io.BytesIO(base64.b64decode(data[_ARRAYS])), allow_pickle=False) as arrays:
        fields.update({name: arrays[name] for name in arrays.files})
    return Episode(**fields)


def _read(path: Path, runs: Sequence[Run], seeds: Sequence[int]) -> tuple[Done, int]:
    """The episodes of the file and the byte length of its whole lines; a torn last line is
    left out with a warning, a bad line before it is an error naming it."""
    done: Done = {}
    if not path.exists():
        return done, 0
    raw = path.read_bytes()
    lines = raw.split(b"\n")
    kept = 0
    for number, line in enumerate(lines, 1):
        last = number == len(lines)
        if last and not line:  # after the final newline
            break
        try:
            row = json.loads(line)
            index, seed = int(row["run"]), int(row["seed"])
            episode = decode(row["episode"])
            if not (0 <= index < len(runs) and seed in seeds and episode.seed == seed):
                raise ValueError(f"run {index}, seed {seed} is not an episode of this study")
        except (ValueError, KeyError, TypeError) as error:
            if last:  # written in part when the study was killed
                warnings.warn(
                    f"{path}:{number}: a torn last line ({len(line)} bytes) is ignored: "
                    "its episode runs again",
                    stacklevel=3,
                )
                break
            raise StudyMismatch(f"{path}:{number}: not an episode line ({error})") from None
        done.setdefault((index, seed), episode)
        kept += len(line) + 1
    return done, kept


class EpisodeLog:
    """The episode file of a study's output folder, open for appending; ``done`` holds the
    episodes it had (a resumed study's), by (run index, seed)."""

    def __init__(self, out: Path, runs: Sequence[Run], done: Done, size: int) -> None:
        self.out, self.runs, self.done = out, runs, done
        self._file: IO[bytes] = (out / EPISODES).open("r+b")
        length = self._file.seek(0, os.SEEK_END)
        self._file.truncate(min(size, length))  # drop a torn last line before appending
        self._file.seek(0, os.SEEK_END)
        if size > length:  # the last line is whole but its newline was not written
            self._file.write(b"\n")

    @classmethod
    def open(
        cls,
        out: Path,
        runs: Sequence[Run],
        seeds: Sequence[int],
        arguments: Mapping[str, Any],
        resume: bool,
    ) -> EpisodeLog:
        """The folder's episode file for the study of ``runs`` over ``seeds`` (given by
        ``arguments``, recorded in ``study.json``): resumed (its episodes read) or started
        anew. StudyMismatch first, as :func:`check` says."""
        check(out, runs, seeds, arguments, resume)
        if resume:
            done, size = _read(out / EPISODES, runs, seeds)
            (out / EPISODES).touch()
            return cls(out, runs, done, size)
        out.mkdir(parents=True, exist_ok=True)
        (out / EPISODES).write_bytes(b"")  # before study.json names the new study
        _write_atomic(
            out / STUDY,
            {
                "digest": study_digest(runs, seeds),
                "arguments": dict(arguments),
                "runs": len(runs),
                "seeds": list(seeds),
                "episodes": len(runs) * len(seeds),
                "complete": False,
            },
        )
        return cls(out, runs, {}, 0)

    def append(self, index: int, episode: Episode) -> None:
        """Write one finished episode's line, flushed to the disk before this returns."""
        row = {
            "run": index,
            "label": self.runs[index].label,
            "seed": episode.seed,
            "episode": encode(episode),
        }
        self._file.write((dumps(row, indent=None) + "\n").encode())
        self._file.flush()
        os.fsync(self._file.fileno())

    def finish(self) -> None:
        """Close the file and mark the study complete (its outputs are written)."""
        self._file.close()
        study = read_study(self.out) or {}
        _write_atomic(self.out / STUDY, {**study, "complete": True})

    def close(self) -> None:
        self._file.close()


def check(
    out: Path,
    runs: Sequence[Run],
    seeds: Sequence[int],
    arguments: Mapping[str, Any],
    resume: bool,
) -> None:
    """StudyMismatch, writing nothing, when ``out`` cannot take the study of ``runs`` over
    ``seeds``: resuming a folder without a study or with another one (another digest), or
    starting anew over an unfinished study (which ``--resume`` would continue)."""
    before = read_study(out)
    study = out / STUDY
    if resume:
        if before is None:
            raise StudyMismatch(f"{out} holds no study to resume (no {study})")
        if before.get("digest") != study_digest(runs, seeds):
            raise StudyMismatch(
                f"{out} holds another study than these arguments give: it was started with "
                f"{_args(before.get('arguments', {}))} ({before.get('episodes')} episodes), "
                f"these are {_args(arguments)} ({len(runs) * len(seeds)} episodes); resume "
                f"with its arguments (--resume alone reads them from {study}), or write to "
                "another --out"
            )
    elif before is not None and not before.get("complete"):
        raise StudyMismatch(
            f"{out} holds an unfinished study ({before.get('episodes')} episodes, started "
            f"with {_args(before.get('arguments', {}))}); continue it with --resume {out}, "
            f"or remove {out / EPISODES} and {study} to start over"
        )


def recorded_arguments(out: Path) -> dict[str, Any]:
    """The arguments the study in ``out`` was started with; StudyMismatch without one."""
    study = read_study(out)
    if study is None:
        raise StudyMismatch(f"{out} holds no study to resume (no {out / STUDY})")
    return dict(study.get("arguments", {}))


def read_study(out: Path) -> dict[str, Any] | None:
    """What ``out/study.json`` says (None without one)."""
    path = out / STUDY
    return json.loads(path.read_text()) if path.exists() else None


def _write_atomic(path: Path, data: Any) -> None:
    """``data`` as JSON at ``path``, never half-written (written beside it, then renamed)."""
    part = path.with_suffix(".part")
    part.write_text(dumps(data, indent=1) + "\n")
    os.replace(part, path)


def _args(arguments: Mapping[str, Any]) -> str:
    given = {k: v for k, v in arguments.items() if v not in (None, False)}
    return ", ".join(f"{k}={v}" for k, v in given.items()) or "the default arguments"
