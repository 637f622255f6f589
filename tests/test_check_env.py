"""Gymnasium's ``check_env`` as the README and docs/api.md say to run it, on every ID.

On a machine without a display: ``check_env(gym.make(id), skip_render_check=True)``. The
checker's render check makes the env again in every mode of ``metadata["render_modes"]``,
``"human"`` included, and that window needs a display (Gymnasium's own MuJoCo envs abort the
process there; ours raise a RuntimeError saying why). The modes the skip leaves out that need
no display are checked here by the checker's own render check.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env
from gymnasium.utils.passive_env_checker import env_render_passive_checker

import uvs_gym


@pytest.fixture
def no_display(monkeypatch: pytest.MonkeyPatch) -> None:
    """A machine without a display, whatever this one has."""
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_check_env_passes_without_a_display_as_the_docs_say(no_display: None, env_id: str) -> None:
    env = gym.make(env_id)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the checker's advice on wrappers and [-1, 1] actions
        check_env(env, skip_render_check=True)
    env.close()
    for mode in env.metadata["render_modes"]:
        if mode == "human":
            continue
        shown = gym.make(env_id, render_mode=mode)
        shown.reset(seed=0)
        assert env_render_passive_checker(shown) is not None  # an image in rgb / depth modes
        shown.close()


@pytest.mark.parametrize("env_id", uvs_gym.ENV_IDS)
def test_the_full_render_check_needs_a_display(no_display: None, env_id: str) -> None:
    """Why the docs say ``skip_render_check=True`` there: the "human" mode's window."""
    env = gym.make(env_id)
    with warnings.catch_warnings(), pytest.raises(RuntimeError, match="render_mode='human'"):
        warnings.simplefilter("ignore")
        check_env(env)
    env.close()
