"""A stage of one's own in the model-free agents' pipeline: hold still inside a dead band.

``agents.make`` builds the pipeline from the env's defaults; a new stage is inserted into a
copy of it, here before the law: once every feature is within ``band_px`` of its goal the
agent sends zero velocity, so it stops chasing the pixel noise. Run it with
``python docs/examples/deadband_stage.py``.
"""

from __future__ import annotations

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import agents
import uvs_gym  # noqa: F401  (registers the IDs)
from agents.pipeline import Frame, ServoState, Stage


@dataclass
class Held:
    """The stage's per-episode memory: frames held so far."""

    frames: int = 0


class DeadBand(Stage):
    """Zero velocity while ``max |e| <= band_px`` (after the estimator's update, so the
    estimate still learns from every frame)."""

    name = "dead band"

    def __init__(self, band_px: float) -> None:
        if not band_px > 0:
            raise ValueError(f"band_px must be > 0, got {band_px!r}")
        self.band_px = float(band_px)

    def new_state(self, obs: dict[str, np.ndarray], ep: ServoState) -> Held:
        return Held()

    def after_update(self, f: Frame, ep: ServoState, mine: Held) -> np.ndarray | None:
        if np.max(np.abs(f.e)) > self.band_px:
            return None
        mine.frames += 1
        return np.zeros(f.q.size)


def main() -> None:
    env = gym.make("uvs_gym/MicroPosition-v0", terminate_on_success=False, max_episode_steps=150)
    made = agents.make("rls-gauss-newton", env)
    agent = made.with_stages((*made.stages, DeadBand(band_px=0.5)))  # last before the law
    obs, info = env.reset(seed=0)
    agent.reset(obs, info)
    done = False
    while not done:
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        done = terminated or truncated
    held = agent.copy_state().memory["dead band"].frames
    print(f"final error {info['error_px']:.2f} px, {held} of 150 frames held in the band")
    env.close()


if __name__ == "__main__":
    main()
