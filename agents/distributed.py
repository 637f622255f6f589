"""Work as Ray tasks: the study's episodes and the baseline training runs (optional extra)."""

from __future__ import annotations

import argparse
import importlib.util
from collections.abc import Callable, Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")
R = TypeVar("R")

RAY_MISSING = "--ray needs Ray, an optional extra: pip install -e '.[distributed]'"
CANCEL_WAIT_S = 120.0  # after Ctrl-C: how long cancelled tasks get to save their state


def add_ray_option(parser: argparse.ArgumentParser, what: str) -> None:
    """``--ray [ADDRESS]``: False when absent, True for a private local instance, else the
    address."""
    parser.add_argument(
        "--ray",
        nargs="?",
        const=True,
        default=False,
        metavar="ADDRESS",
        help=f"{what} as Ray tasks: on a private local Ray instance (started and stopped "
        "here; a running cluster is never joined unless named), or on the cluster at ADDRESS "
        "(e.g. auto: the one RAY_ADDRESS or the last 'ray start' names; ray://head:10001)",
    )


def check_ray_option(parser: argparse.ArgumentParser, value: str | bool) -> None:
    """A clear command-line error naming the extra when ``--ray`` is asked for without Ray."""
    if value is not False and importlib.util.find_spec("ray") is None:
        parser.error(RAY_MISSING)


def ray_map(
    fn: Callable[[T], R],
    items: Iterable[T],
    address: str | None = None,
    num_cpus: float = 1,
    *,
    max_retries: int | None = None,
    max_calls: int | None = None,
    crashed: Callable[[T, Exception], R] | None = None,
) -> Iterator[R]:
    """``fn(item)`` for each item as a Ray task, results in completion order.

    ``address`` None starts a private local Ray instance (unless this process already
    initialised Ray), never joining a running cluster it was not given (``ray.init`` alone
    would join one it finds through ``RAY_ADDRESS`` or the last ``ray start``); otherwise it
    joins that cluster ("auto", "ray://head:10001", ...). ``num_cpus`` is each task's CPU
    reservation; ``max_retries`` how often Ray runs a task again whose worker process died
    (None: Ray's default); ``max_calls`` after how many tasks a worker process is replaced
    (None: never). ``crashed(item, error)``, if given, stands for the result of a task whose
    worker died on its last try (otherwise the error is raised). On Ctrl-C the pending tasks
    are cancelled (Ray raises KeyboardInterrupt in each, so a training run saves its
    checkpoint) and given ``CANCEL_WAIT_S`` to finish.
    """
    try:
        import ray
    except ImportError:
        raise RuntimeError(RAY_MISSING) from None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address="local" if address is None else address,
            include_dashboard=False,
            log_to_driver=False,
        )
    options: dict[str, Any] = {"num_cpus": num_cpus}
    if max_retries is not None:
        options["max_retries"] = max_retries
    if max_calls is not None:
        options["max_calls"] = max_calls
    pending: list[Any] = []
    try:
        task = ray.remote(**options)(fn)
        submitted = {}
        for item in items:
            ref = task.remote(item)
            submitted[ref] = item
        pending = list(submitted)
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(done[0])
            except ray.exceptions.WorkerCrashedError as error:
                if crashed is None:
                    raise
                yield crashed(submitted[done[0]], error)
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)
        ray.wait(pending, num_returns=len(pending), timeout=CANCEL_WAIT_S)
        raise
    finally:
        if started:
            ray.shutdown()
