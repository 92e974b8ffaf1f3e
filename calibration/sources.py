"""Where frames come from: an image folder, a live camera, or the twin."""
from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from arena.errors import ConfigError

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def image_folder(path: str | Path) -> Iterator[tuple[str, np.ndarray]]:
    """(file name, image) for every image in the folder, in name order."""
    p = Path(path)
    if not p.is_dir():
        raise ConfigError(str(p), None, "no such image folder")
    files = sorted(f for f in p.iterdir() if f.suffix.lower() in IMAGE_SUFFIXES)
    if not files:
        raise ConfigError(str(p), None, f"holds no images ({', '.join(IMAGE_SUFFIXES)})")
    for f in files:
        img = cv2.imread(str(f), cv2.IMREAD_GRAYSCALE)
        if img is None:
            raise ConfigError(str(f), None, "cannot be read as an image")
        yield f.name, img


def read_image(path: str | Path) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None:
        raise ConfigError(str(path), None, "no such image, or not an image")
    return img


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
