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
    """``--ray [ADDRESS]``: False when absent, True for a local instance, else the address."""
    parser.add_argument(
        "--ray",
        nargs="?",
        const=True,
        default=False,
        metavar="ADDRESS",
        help=f"{what} as Ray tasks: on a local Ray instance, or on the cluster at ADDRESS "
        "(e.g. auto, ray://head:10001)",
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
) -> Iterator[R]:
    """``fn(item)`` for each item as a Ray task, results in completion order.

    ``address`` None starts a local Ray instance (unless one is already initialised), otherwise
    joins that cluster ("auto", "ray://head:10001", ...). ``num_cpus`` is each task's CPU
    reservation. On Ctrl-C the pending tasks are cancelled (Ray raises KeyboardInterrupt in
    each, so a training run saves its checkpoint) and given ``CANCEL_WAIT_S`` to finish.
    """
    try:
        import ray
    except ImportError:
        raise RuntimeError(RAY_MISSING) from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, include_dashboard=False, log_to_driver=False)
    pending: list[Any] = []
    try:
        task = ray.remote(num_cpus=num_cpus)(fn)
        pending = [task.remote(item) for item in items]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            yield ray.get(done[0])
    except KeyboardInterrupt:
        for ref in pending:
            ray.cancel(ref)
        ray.wait(pending, num_returns=len(pending), timeout=CANCEL_WAIT_S)
        raise
    finally:
        if started:
            ray.shutdown()
