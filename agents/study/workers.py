"""Crash-isolated worker processes: a job whose worker dies (in native code: a segmentation
fault, an abort) costs that job alone, which is run again in a fresh worker.

``concurrent.futures.ProcessPoolExecutor`` breaks whole when one of its workers dies (every
pending future fails with ``BrokenProcessPool``) and says neither which job nor which signal
killed it; here each worker holds one job at a time, so a death names its job and its exit code.
"""

from __future__ import annotations

import signal
import traceback
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from multiprocessing.connection import Connection, wait
from multiprocessing.context import BaseContext
from multiprocessing.process import BaseProcess
from typing import Any, Generic, TypeVar, cast

T = TypeVar("T")
R = TypeVar("R")


@dataclass(frozen=True)
class Died:
    """What a job got when its worker process died before returning: the worker's exit code
    (``-N``: killed by signal N; None if unknown) and how many times the job was tried."""

    exitcode: int | None
    attempts: int

    def __str__(self) -> str:
        code = self.exitcode
        if code is not None and code < 0:
            try:
                cause = f"of {signal.Signals(-code).name} (signal {-code})"
            except ValueError:
                cause = f"of signal {-code}"
        else:
            cause = f"with exit code {code}"
        tries = "its only try" if self.attempts == 1 else f"each of its {self.attempts} tries"
        return f"worker process died {cause} on {tries}"


def _serve(
    conn: Connection,
    fn: Callable[[Any], Any],
    initializer: Callable[..., None] | None,
    initargs: tuple[Any, ...],
    max_tasks: int,
) -> None:
    """A worker: run up to ``max_tasks`` jobs received on ``conn``, sending back
    ``(True, result)`` or ``(False, traceback)`` for each; then exit."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it ends the workers
    if initializer is not None:
        initializer(*initargs)
    for _ in range(max_tasks):
        try:
            job = conn.recv()
        except EOFError:  # the parent is gone or done
            return
        try:
            out = (True, fn(job))
        except Exception:
            out = (False, traceback.format_exc())
        try:
            conn.send(out)
        except OSError:  # the parent is gone
            return
        except Exception:  # the result does not pickle (nothing was sent)
            conn.send((False, traceback.format_exc()))


@dataclass
class _Worker(Generic[T]):
    process: BaseProcess
    conn: Connection
    done: int = 0
    job: tuple[int, T] | None = None

    def close(self, kill: bool = False) -> None:
        self.conn.close()
        if kill and self.process.is_alive():
            self.process.kill()
        self.process.join()


def imap_unordered(
    fn: Callable[[T], R],
    items: Iterable[T],
    workers: int,
    context: BaseContext,
    *,
    initializer: Callable[..., None] | None = None,
    initargs: tuple[Any, ...] = (),
    max_tasks_per_child: int = 50,
    retries: int = 1,
) -> Iterator[tuple[T, R | Died]]:
    """``(item, fn(item))`` for each item, in completion order, on at most ``workers``
    processes of ``context``, each running one job at a time and replaced after
    ``max_tasks_per_child`` jobs. A job whose worker dies is run again in a new worker, up to
    ``retries`` times, then yields :class:`Died`. An exception ``fn`` raises is not caught:
    it is raised here (with the worker's traceback), and the workers are ended."""
    if workers < 1 or max_tasks_per_child < 1 or retries < 0:
        raise ValueError(
            f"workers and max_tasks_per_child must be >= 1 and retries >= 0, got {workers}, "
            f"{max_tasks_per_child} and {retries}"
        )
    queue: deque[tuple[int, T]] = deque(enumerate(items))
    attempts: dict[int, int] = {}
    spare: list[_Worker[T]] = []
    busy: dict[Connection, _Worker[T]] = {}

    def start() -> _Worker[T]:
        mine, theirs = context.Pipe()
        args = (theirs, fn, initializer, initargs, max_tasks_per_child)
        process = context.Process(target=_serve, args=args)  # type: ignore[attr-defined]
        process.start()
        theirs.close()  # so that the worker's death reads as end of file here
        return _Worker(process, mine)

    try:
        while queue or busy:
            while queue and len(busy) < workers:
                number, item = queue.popleft()
                if attempts.get(number) or not spare:  # a retry runs in a new process
                    if spare and len(spare) + len(busy) >= workers:
                        spare.pop().close()
                    worker = start()
                else:
                    worker = spare.pop()
                attempts[number] = attempts.get(number, 0) + 1
                worker.job = (number, item)
                try:
                    worker.conn.send(item)
                except OSError:  # a spare worker that died idle
                    worker.close()
                    worker = start()
                    worker.job = (number, item)
                    worker.conn.send(item)
                busy[worker.conn] = worker
            for conn in wait(list(busy)):
                worker = busy.pop(cast(Connection, conn))  # wait gives back what it got
                assert worker.job is not None
                number, item = worker.job
                try:
                    ok, value = worker.conn.recv()
                except (EOFError, OSError):  # it died: its pipe closed mid-job
                    worker.close()
                    if attempts[number] <= retries:
                        queue.appendleft((number, item))
                    else:
                        yield item, Died(worker.process.exitcode, attempts[number])
                    continue
                if not ok:
                    raise RuntimeError(f"a worker's job raised:\n{value}")
                worker.done += 1
                if worker.done >= max_tasks_per_child:
                    worker.close()  # it exits by itself after its last job
                else:
                    spare.append(worker)
                yield item, value
    finally:
        for worker in spare:
            worker.close()
        for worker in busy.values():
            worker.close(kill=True)
