"""The env's views: which camera ``render`` shows, its size, and the window of
``render_mode="human"``. Views never change the features (they are drawn on copies)."""

from __future__ import annotations

import os
import sys
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

RENDER_CAMERAS = ("sensor", "scene")
SCENE_VIEW_SIZE = (480, 360)  # (W, H) of the scene view unless ``render_size`` says
MAX_VIEW_PX = 4096


def check_render_size(value: Any) -> tuple[int, int]:
    """``render_size=(W, H)``: two integers (numpy ones too) in 1..4096; a TypeError or
    ValueError naming the argument otherwise."""
    pair = not isinstance(value, (str, bytes)) and hasattr(value, "__len__") and len(value) == 2
    if not pair or not all(
        isinstance(v, (int, np.integer)) and not isinstance(v, (bool, np.bool_)) for v in value
    ):
        raise TypeError(f"render_size={value!r} must be a (width, height) pair of integers")
    width, height = int(value[0]), int(value[1])
    if not (1 <= width <= MAX_VIEW_PX and 1 <= height <= MAX_VIEW_PX):
        raise ValueError(f"render_size={value!r}: each side must be in 1..{MAX_VIEW_PX} px")
    return width, height


def _display() -> str | None:
    """Why no window can open here, or None when one can."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return "there is no display (neither DISPLAY nor WAYLAND_DISPLAY is set)"
    info = cv2.getBuildInformation()
    gui = info[info.find("GUI:") :].split("\n", 1)[0]
    if "NONE" in gui.upper():
        return "this OpenCV build has no GUI (opencv-python-headless); install opencv-python"
    return None


class Window:
    """An OpenCV window showing RGB frames (``render_mode="human"``).

    It checks at construction that a window can open (a GUI toolkit started without a display
    aborts the process), and raises a RuntimeError saying why not otherwise.
    """

    def __init__(self, title: str) -> None:
        reason = _display()
        if reason is not None:
            raise RuntimeError(
                f"render_mode='human' opens a window, but {reason}; use render_mode='rgb_array' "
                "and show or record the frames yourself (scripts/record.py writes a video)"
            )
        self.title = title
        self._open = False

    def show(self, frame: NDArray[np.uint8]) -> None:
        cv2.imshow(self.title, frame[:, :, ::-1])  # OpenCV windows take BGR
        cv2.waitKey(1)
        self._open = True

    def close(self) -> None:
        if self._open:
            cv2.destroyWindow(self.title)
            self._open = False
