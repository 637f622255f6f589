"""Renderers that survive ``fork``: the start method of later worker processes, and a clear
error where rendering cannot work.

Mesa's software renderer (the headless EGL and OSMesa back-ends) keeps one display per process
with a pool of rasteriser threads. A process forked after it rendered inherits that display
but not its threads, and its first render waits for them forever (an ``AsyncVectorEnv``
created after any env rendered hung in ``reset``). So, the first time this process renders:

- if no multiprocessing start method has been chosen yet, ``"forkserver"`` becomes the default
  (a fresh server process forks the workers, so they never inherit a display; ``gym.make_vec(...,
  vectorization_mode="async")`` then works as is);
- a process forked from it anyway (an explicit ``"fork"`` context) raises a RuntimeError that
  names the fix when it tries to render, instead of hanging.
"""

from __future__ import annotations

import multiprocessing
import os

import mujoco

FORK_SAFE_START = "forkserver"
_state = {"rendered": False, "forked_after_render": False}


def _after_fork_in_child() -> None:
    if _state["rendered"]:
        _state["forked_after_render"] = True


os.register_at_fork(after_in_child=_after_fork_in_child)


def new_renderer(model: mujoco.MjModel, height: int, width: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer``, with this process made fork-safe first (module docstring)."""
    if _state["forked_after_render"]:
        raise RuntimeError(
            "this process was forked from one that had already rendered, and the software "
            "renderer cannot render after fork (it would hang); start worker processes with "
            "the 'forkserver' or 'spawn' method, e.g. gym.make_vec(..., "
            "vector_kwargs={'context': 'forkserver'}) or AsyncVectorEnv(..., context='spawn')"
        )
    if not _state["rendered"]:
        if multiprocessing.get_start_method(allow_none=True) is None:
            multiprocessing.set_start_method(FORK_SAFE_START)
        _state["rendered"] = True
    return mujoco.Renderer(model, height, width)
