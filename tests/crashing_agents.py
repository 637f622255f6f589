"""Agents and jobs that kill their process in native code, as the renderer once did, for the
crash-isolation tests (named ``tests.crashing_agents:segfaults`` and so on in a study).

They crash only where ``CRASHES`` is set in the environment, and only from their third step:
the study's own process takes an agent's first step alone (``agents.check_agent``).
"""

from __future__ import annotations

import ctypes
import os
from typing import Any

import numpy as np

from agents.base import Agent

CRASHES = "UVS_TEST_CRASHES"  # set: crash; a file path: crash once, the first to create it


def segfault() -> None:
    ctypes.string_at(0)  # reads address 0: SIGSEGV


def _first(marker: str) -> bool:
    """Whether this is the first call, across processes, to claim the file ``marker``."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return False
    return True


class Crashing(Agent):
    """Holds still; at its third step segfaults (``how="segfault"``) or aborts the first time
    in the study (``how="abort-once"``: the process that creates the file ``CRASHES`` names)."""

    def __init__(self, how: str) -> None:
        super().__init__(None)
        self.how = how

    def new_state(self, obs: Any, info: Any) -> Any:
        return {"steps": 0}

    def compute_action(self, state: Any, obs: Any, info: Any) -> Any:
        state["steps"] += 1
        where = os.environ.get(CRASHES)
        if where and state["steps"] >= 3:
            if self.how == "segfault":
                segfault()
            elif _first(where):
                os.abort()
        return np.zeros(obs["observation"].size)


def segfaults(env: Any) -> Agent:
    return Crashing("segfault")


def aborts_once(env: Any) -> Agent:
    return Crashing("abort-once")


def pid(_: object) -> int:
    """A pool job: the worker's process ID."""
    return os.getpid()


def aborts_on_two(item: int) -> int:
    """A pool job that kills its worker for item 2."""
    if item == 2:
        os.abort()
    return item
