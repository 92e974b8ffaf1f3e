"""Where frames come from: an image folder, a live camera, or the twin.

Saved photos stand in for every live step: board photos for ``camera``,
marker photos for ``table``, photos of the projected pattern for
``projector``, and photos named by pan and tilt for ``lamp``.
"""
from __future__ import annotations

import contextlib
import os
import re
import sys
import time
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from arena.errors import ConfigError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


@contextlib.contextmanager
def _stderr_silenced(quiet: bool):
    """libjpeg prints its warnings ("Corrupt JPEG data ...") straight to file descriptor 2."""
    if not quiet:
        yield
        return
    sys.stderr.flush()
    saved = os.dup(2)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _imread(path: Path, quiet: bool) -> np.ndarray | None:
    with _stderr_silenced(quiet):
        return cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)


def image_files(path: str | Path) -> list[Path]:
    """The image files of a folder, in name order; ConfigError when there are none."""
    p = Path(path)
    if not p.is_dir():
        raise ConfigError(str(p), None, "no such image folder")
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ConfigError(str(p), None, f"holds no images ({', '.join(IMAGE_SUFFIXES)})")
    return files


def image_folder(path: str | Path, quiet: bool = False) -> Iterator[tuple[str, np.ndarray]]:
    """(file name, image) for every image in the folder, in name order (libjpeg quiet with ``quiet``)."""
    for f in image_files(path):
        img = _imread(f, quiet)
        if img is None:
            raise ConfigError(str(f), None, "cannot be read as an image")
        yield f.name, img


def read_image(path: str | Path, quiet: bool = False) -> np.ndarray:
    img = _imread(Path(path), quiet)
    if img is None:
        raise ConfigError(str(path), None, "no such image, or not an image")
    return img


_PAN_TILT = re.compile(r"pan[_=-]?(-?\d+(?:\.\d+)?).*?tilt[_=-]?(-?\d+(?:\.\d+)?)", re.IGNORECASE)


def sweep_file_name(pan: float, tilt: float, suffix: str = ".jpg") -> str:
    """The photo name ``lamp`` expects for one setting, e.g. ``pan120.0_tilt140.0.jpg``."""
    return f"pan{pan:.1f}_tilt{tilt:.1f}{suffix}"


def lamp_photos(path: str | Path) -> tuple[Path, list[tuple[float, float, Path]]]:
    """A folder of lamp photos: ``dark.*`` (lamp off) and one photo per setting named by pan and
    tilt in fixture degrees (``pan120_tilt140.jpg``, ``pan=120.5 tilt=139.jpg``, ...).

    Returns
    -------
    (dark photo, [(pan_deg, tilt_deg, photo), ...] in name order)
    """
    files = image_files(path)
    dark = [f for f in files if f.stem.lower() == "dark"]
    if not dark:
        raise ConfigError(str(path), None, "needs a photo with the lamp off named dark.jpg (or .png ...)")
    shots, odd = [], []
    for f in files:
        if f in dark:
            continue
        m = _PAN_TILT.search(f.stem)
        if m:
            shots.append((float(m.group(1)), float(m.group(2)), f))
        else:
            odd.append(f.name)
    if odd:
        raise ConfigError(str(path), None, f"{', '.join(odd[:3])}{' ...' if len(odd) > 3 else ''}: photo names must "
                                           "give the pan and tilt, e.g. pan120.0_tilt140.0.jpg (or be dark.jpg)")
    return dark[0], shots


class LiveCamera:
    """A camera device through OpenCV; ``grab()`` returns the newest grey frame."""

    def __init__(self, device: int | str, width: int | None = None, height: int | None = None):
        self.cap = cv2.VideoCapture(device)
        if not self.cap.isOpened():
            raise ConfigError(None, "--device", f"cannot open camera {device!r}")
        if width and height:
            self.cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
            self.cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        self.device = device

    def grab(self) -> np.ndarray:
        # Drop what the driver buffered while the light was moving.
        for _ in range(3):
            self.cap.grab()
        ok, frame = self.cap.read()
        if not ok:
            raise ConfigError(None, "--device", f"camera {self.device!r} gave no frame")
        return cv2.cvtColor(frame, cv2.COLOR_BGR2GRAY) if frame.ndim == 3 else frame

    def close(self):
        self.cap.release()


def live_board_views(cam: LiveCamera, detect: Callable[[np.ndarray], object], count: int, *,
                     interval_s: float = 1.0, timeout_s: float = 600.0,
                     progress: Callable[[str], None] = lambda s: None) -> list[tuple[str, np.ndarray]]:
    """Keep frames in which the board is found, one every ``interval_s``, until ``count``."""
    out, t_end, last = [], time.monotonic() + timeout_s, 0.0
    while len(out) < count and time.monotonic() < t_end:
        frame = cam.grab()
        if time.monotonic() - last < interval_s:
            continue
        if detect(frame) is not None:
            last = time.monotonic()
            out.append((f"live {len(out):03d}", frame))
            progress(f"view {len(out)}/{count}: board found, move it somewhere new")
    return out
