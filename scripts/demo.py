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
from uvs_gym.vision import bitangents, shape_contour

gym.register_envs(uvs_gym)


def annotate(
    image: NDArray[np.uint8], desired: NDArray[np.float64], title: str
) -> NDArray[np.uint8]:
    """The camera image, 2x enlarged, with bitangents, midpoints and targets drawn on it."""
    scale = 2
    out = cv2.resize(image[:, :, ::-1], None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    contour = shape_contour(image)
    if contour is not None:
        for a, b in bitangents(contour):
            cv2.line(out, tuple(np.int32(a * scale)), tuple(np.int32(b * scale)), (255, 120, 0), 1)
            mid = (a + b) / 2 * scale
            cv2.circle(out, tuple(np.int32(mid)), 4, (0, 200, 0), -1)
    for i, p in enumerate(desired.reshape(-1, 2) * scale):
        cv2.drawMarker(out, tuple(np.int32(p)), (0, 0, 255), cv2.MARKER_CROSS, 14, 2)
        cv2.putText(
            out, str(i + 1), tuple(np.int32(p + 8)), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 255), 1
        )
    cv2.putText(out, title, (8, 20), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1)
    return out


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
