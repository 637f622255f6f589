"""Demo: run PA10ShapeAlign-v0 on rendered images and save the camera view with its features.

Writes ``results/demo.png``: the start view and the view after servoing, each with the detected
bitangents (blue), their midpoints s (green) and the taught midpoints s* (red). The servo here
is an oracle (the env's true Jacobian); the thesis's model-free agents come with ``agents``.

    python scripts/demo.py [--seed 0] [--steps 120] [--out results]
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first mujoco import

import argparse
from pathlib import Path

import cv2
import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

import uvs_gym
from uvs_gym.vision import bitangents, draw_features, midpoints, shape_contour

gym.register_envs(uvs_gym)


def annotate(
    image: NDArray[np.uint8], desired: NDArray[np.float64], title: str
) -> NDArray[np.uint8]:
    """The raw camera image, 2x enlarged, with the bitangents detected on it, their midpoints
    and the numbered targets drawn (``uvs_gym.vision.draw_features``), titled; BGR for OpenCV."""
    contour = shape_contour(image)
    segments = None if contour is None else bitangents(contour)
    features = None if segments is None else midpoints(segments)
    out = draw_features(image, features, desired, segments, scale=2, numbered=True)
    cv2.putText(out, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1)
    return out[:, :, ::-1]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=120)
    parser.add_argument("--out", type=Path, default=Path("results"))
    args = parser.parse_args()
    env = gym.make(
        "uvs_gym/PA10ShapeAlign-v0",
        features="pixels",
        render_mode="rgb_array",
        render_overlay=False,  # annotate draws what the vision pipeline finds on the raw image
        terminate_on_success=False,
    )
    obs, info = env.reset(seed=args.seed)
    start_error = info["true_error_px"]
    start = annotate(
        env.render(), obs["desired_goal"], f"start: error {info['true_error_px']:.1f} px"
    )
    for _ in range(args.steps):
        jac = env.unwrapped.true_jacobian()
        action = -3.0 * np.linalg.pinv(jac) @ (obs["achieved_goal"] - obs["desired_goal"])
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    end = annotate(
        env.render(),
        obs["desired_goal"],
        f"after {info['time_s']:.1f} s: error {info['true_error_px']:.2f} px",
    )
    env.close()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "demo.png"
    cv2.imwrite(str(path), np.hstack([start, end]))
    print(
        f"true error {start_error:.2f} px -> {info['true_error_px']:.2f} px "
        f"in {info['time_s']:.2f} s; wrote {path}"
    )


if __name__ == "__main__":
    main()
