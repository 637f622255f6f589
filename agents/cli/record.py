"""Record one episode of an agent: the sensor view (s, s* and bitangents drawn) and the scene
view side by side, over a strip plotting the true error against time.

Writes an H.264 MP4 that browsers play (yuv420p, through the ffmpeg bundled with imageio-ffmpeg)
or, for a ``.gif`` name, a GIF (Pillow); both are in the ``video`` extra. ``--stride`` keeps
every n-th frame (small GIFs).

    uvs-record --env uvs_gym/PA10ShapeAlign-v0 --agent rls-gauss-newton \\
        --out results/shape.mp4 [--seed 0] [--max-steps N] [--stride 1] [--height 360]

(``uvs-record`` once the package is installed; ``python scripts/record.py`` in a clone.)
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

import agents
import uvs_gym
from agents.runner import run_episode

gym.register_envs(uvs_gym)

STRIP_PX = 90  # height of the error plot under the views
ERROR_RANGE_PX = (0.01, 100.0)  # the plot's log scale
INK = (40, 40, 40)
LINE = (200, 30, 30)
Frame = NDArray[np.uint8]


def _fit(image: Frame, height: int) -> Frame:
    width = round(image.shape[1] * height / image.shape[0])
    return np.asarray(cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA), np.uint8)


def _text(image: Frame, text: str, at: tuple[int, int], scale: float = 0.45) -> None:
    cv2.putText(image, text, at, cv2.FONT_HERSHEY_SIMPLEX, scale, INK, 1, cv2.LINE_AA)


def error_strip(times: list[float], errors: list[float], t_end: float, width: int) -> Frame:
    """The true error (px, log scale) against time so far, as a width x STRIP_PX RGB image."""
    strip = np.full((STRIP_PX, width, 3), 250, np.uint8)
    left, right, top, bottom = 64, width - 12, 8, STRIP_PX - 22
    low, high = (math.log10(v) for v in ERROR_RANGE_PX)

    def y_of(error: float) -> int:
        level = math.log10(min(max(error, ERROR_RANGE_PX[0]), ERROR_RANGE_PX[1]))
        return round(bottom - (level - low) / (high - low) * (bottom - top))

    for decade in range(round(low), round(high) + 1):
        y = y_of(10.0**decade)
        cv2.line(strip, (left, y), (right, y), (225, 225, 225), 1)
        if decade % 2 == 0:
            _text(strip, f"{10.0**decade:g}", (left - 40, y + 4), 0.35)
    cv2.rectangle(strip, (left, top), (right, bottom), INK, 1)
    _text(strip, "error px", (4, STRIP_PX - 6), 0.35)
    _text(strip, f"t (s), 0 to {t_end:.1f}", (left, STRIP_PX - 6), 0.4)
    span = max(t_end, 1e-9)
    points = [
        (round(left + t / span * (right - left)), y_of(e))
        for t, e in zip(times, errors, strict=True)
        if math.isfinite(e)
    ]
    if len(points) > 1:
        cv2.polylines(strip, [np.array(points, np.int32)], False, LINE, 1, cv2.LINE_AA)
    if points:
        cv2.circle(strip, points[-1], 3, LINE, -1)
        _text(strip, f"{errors[-1]:.2f} px", (right - 70, top + 14), 0.4)
    return strip


class FrameRecorder(gym.Wrapper):
    """Composes a frame after every reset and step: both views and the error strip."""

    def __init__(self, env: gym.Env, height: int, t_end: float) -> None:
        super().__init__(env)
        self.height, self.t_end = height, t_end
        self.frames: list[Frame] = []
        self._times: list[float] = []
        self._errors: list[float] = []

    def _record(self, info: dict[str, Any]) -> None:
        self._times.append(float(info["time_s"]))
        self._errors.append(float(info["true_error_px"]))
        base = self.env.unwrapped
        views = [_fit(base.view(camera), self.height) for camera in ("sensor", "scene")]  # type: ignore[attr-defined]
        top = np.hstack(views)
        _text(top, "sensor: s (dots), s* (crosses)", (6, 16))
        _text(top, "scene", (views[0].shape[1] + 6, 16))
        t_end = max(self.t_end, self._times[-1])
        self.frames.append(
            np.vstack([top, error_strip(self._times, self._errors, t_end, top.shape[1])])
        )

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.frames.clear()
        self._times.clear()
        self._errors.clear()
        self._record(info)
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self._record(info)
        return obs, float(reward), terminated, truncated, info


def even(frame: Frame) -> Frame:
    """``frame`` with its last row and column repeated where its height or width is odd
    (H.264 in 4:2:0 colour needs an even size)."""
    rows, cols = frame.shape[0] % 2, frame.shape[1] % 2
    if not (rows or cols):
        return frame
    return np.pad(frame, ((0, rows), (0, cols), (0, 0)), mode="edge")


def write_mp4(frames: list[Frame], path: Path, fps: float) -> None:
    """RGB frames to an H.264 MP4 (yuv420p, even size, index at the front) that browsers
    play, through the ffmpeg that imageio-ffmpeg bundles (the ``video`` extra)."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise RuntimeError(
            f"writing {path} needs imageio-ffmpeg: pip install -e '.[video]' (or a .gif name)"
        ) from None
    first = even(frames[0])
    height, width = first.shape[:2]
    writer = imageio_ffmpeg.write_frames(
        str(path),
        (width, height),
        fps=fps,
        codec="libx264",
        pix_fmt_out="yuv420p",
        quality=None,  # the -crf below instead
        macro_block_size=1,  # the size is made even here: no rescaling
        output_params=["-crf", "18", "-movflags", "+faststart"],
    )
    writer.send(None)  # start ffmpeg
    try:
        for frame in frames:
            writer.send(np.ascontiguousarray(even(frame)))
    finally:
        writer.close()


def write_video(frames: list[Frame], path: Path, fps: float) -> None:
    """RGB frames to ``path``: a GIF for a ``.gif`` name (Pillow), an H.264 MP4 otherwise."""
    if not frames:
        raise ValueError("no frames to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix.lower() == ".gif":
        from PIL import Image  # the video extra brings Pillow (so does matplotlib's study extra)

        images = [
            Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames
        ]
        images[0].save(
            path,
            save_all=True,
            append_images=images[1:],
            duration=round(1000 / fps),
            loop=0,
            optimize=True,
        )
        return
    write_mp4(frames, path, fps)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--env", required=True, help=f"one of {list(uvs_gym.ENV_IDS)}")
    parser.add_argument("--agent", required=True, help=f"one of {list(agents.AGENT_NAMES)}")
    parser.add_argument("--out", required=True, type=Path, help="FILE.mp4 or FILE.gif")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-steps", type=int, default=None, help="stop the episode early")
    parser.add_argument("--stride", type=int, default=1, help="keep every n-th frame")
    parser.add_argument("--height", type=int, default=360, help="height of the views, px")
    args = parser.parse_args(argv)
    if args.env not in uvs_gym.ENV_IDS:
        parser.error(f"--env {args.env!r} is not one of {list(uvs_gym.ENV_IDS)}")
    if args.out.suffix.lower() not in (".mp4", ".gif"):
        parser.error(f"--out {args.out} must end in .mp4 or .gif")
    for name in ("max_steps", "stride", "height"):
        value = getattr(args, name)
        if value is not None and value < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1, got {value}")
    if args.seed < 0:
        parser.error(f"--seed must be non-negative, got {args.seed}")
    env = gym.make(args.env, render_size=(round(args.height * 4 / 3), args.height))
    dt = float(env.unwrapped.dt)  # type: ignore[attr-defined]
    steps = args.max_steps or (env.spec.max_episode_steps if env.spec else None) or 300
    recorder = FrameRecorder(env, args.height, steps * dt)
    try:
        agent = agents.make(args.agent, recorder)
    except ValueError as exc:
        parser.error(str(exc))
    episode = run_episode(recorder, agent, args.seed, max_steps=args.max_steps)
    recorder.close()
    if episode.failed:
        print(f"the episode failed: {episode.failed}", file=sys.stderr)
        return 1
    frames = recorder.frames[:: args.stride]
    write_video(frames, args.out, fps=1.0 / (dt * args.stride))
    print(
        f"{args.agent} on {args.env}, seed {args.seed}: {episode.steps} steps, true error "
        f"{episode.true_error_px[0]:.2f} -> {episode.final_true_error_px:.2f} px; "
        f"wrote {len(frames)} frames to {args.out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
