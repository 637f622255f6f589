"""The installed environment is the one the lock describes: one OpenCV, the locked versions."""

from __future__ import annotations

import re
from importlib import metadata
from pathlib import Path

import pytest

LOCK = Path(__file__).resolve().parents[1] / "requirements.lock"


def _name(dist: metadata.Distribution) -> str:
    return re.sub(r"[-_.]+", "-", dist.metadata["Name"]).lower()


def _provides_cv2(dist: metadata.Distribution) -> bool:
    """Whether ``dist`` installs files of the top-level package ``cv2``."""
    return any(f.parts[0] == "cv2" for f in dist.files or ())


def test_only_opencv_python_headless_provides_cv2() -> None:
    # Two OpenCV wheels share cv2/ and pip check sees nothing wrong: the Qt build (opencv-python,
    # pulled by stable-baselines3[extra]) overwrites the headless one and aborts "human" renders
    providers = {_name(d) for d in metadata.distributions() if _provides_cv2(d)}
    assert providers == {"opencv-python-headless"}


def _pins(text: str) -> dict[str, str]:
    """``name -> version`` of the ``name==version`` lines of a pip-compile lock."""
    pins = {}
    for line in text.splitlines():
        match = re.match(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==(\S+)", line)
        if match:
            pins[re.sub(r"[-_.]+", "-", match[1]).lower()] = match[2]
    return pins


def test_pins_are_read_from_a_lock() -> None:
    text = "absl-py==2.5.1\n    # via tensorboard\nopencv_python.Headless==5.1.0.95\n# x==1\n"
    assert _pins(text) == {"absl-py": "2.5.1", "opencv-python-headless": "5.1.0.95"}


@pytest.mark.skipif(not LOCK.exists(), reason="runs in a clone, beside requirements.lock")
def test_every_locked_package_is_installed_at_its_locked_version() -> None:
    pins = _pins(LOCK.read_text())
    assert "numpy" in pins and "torch" in pins
    installed = {_name(d): d.version for d in metadata.distributions()}
    wrong = {n: (v, installed.get(n)) for n, v in pins.items() if installed.get(n) != v}
    assert not wrong, f"(locked, installed) differ; run make clean test: {wrong}"
