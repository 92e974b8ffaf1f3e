"""Frame sources: one small interface, several backends selected by name.

Every source hands out :class:`Frame` objects carrying the capture time and a
sequence number. The base class checks each raw image (a corrupt frame is
counted and skipped, never raised into a running loop), flags frozen content
(a cheap hash of a subsample repeats) and gaps (lost sequence numbers or a
capture interval well beyond the nominal one), and judges every frame's
health (``frame_health``): frozen, black, saturated or structureless noise
(a dead sensor, a capped lens, a blinded camera) is not a view of the table,
and the tracker marks the state it makes from such a frame stale.
"""
from __future__ import annotations

import glob
import os
import re
import threading
import time
import zlib
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterator

import cv2
import numpy as np

from arena.errors import ArenaError


class SourceError(ArenaError):
    """A source that cannot be opened at all: missing device, unreadable file."""


@dataclass(frozen=True, eq=False)
class Frame:
    image: np.ndarray          # (H, W, 3) BGR uint8 or (H, W) grey uint8
    stamp: float               # capture time, seconds
    seq: int                   # sequence number assigned by the source, from 0
    source: str = ""
    frozen: bool = False       # same content as the previous frame
    dropped: int = 0           # frames known to be lost just before this one
    truth: object = None       # ground truth handed along by synthetic sources
    health: str | None = None  # "ok", "frozen", "black", "saturated", "noise"; None = not judged yet

    @property
    def shape(self) -> tuple[int, int]:
        return self.image.shape[:2]


@dataclass
class SourceStats:
    frames: int = 0
    corrupt: int = 0
    frozen: int = 0
    gaps: int = 0
    dropped: int = 0
    unhealthy: int = 0
    warnings: list = field(default_factory=list)

    def warn(self, text: str, keep: int = 20):
        if len(self.warnings) < keep:
            self.warnings.append(text)


def content_hash(image: np.ndarray, step: int = 7) -> int:
    """CRC of a sparse subsample: enough to tell a frozen camera from a live one
    (sensor noise changes every frame) at a cost independent of resolution."""
    h, w = image.shape[:2]
    sy, sx = max(1, h // 64), max(1, w // 64)
    return zlib.crc32(np.ascontiguousarray(image[step % sy::sy, step % sx::sx]).data)


HEALTH = ("ok", "frozen", "black", "saturated", "noise")
# A frame whose 99th-percentile level is below this is black (a capped lens, a dead sensor).
BLACK_P99 = 10
# A frame with more than this fraction of pixels at 250 or above is saturated (a blinded camera).
SATURATED_FRACTION = 0.9
# Neighbouring pixels of a view of a table correlate (> 0.85 on real and rendered
# footage); a frame below this is noise (a sensor with no picture, a broken link).
NOISE_CORRELATION = 0.5


def frame_health(image: np.ndarray, frozen: bool = False) -> str:
    """What a frame is: ``ok`` or why it is not a view of the table.

    Parameters
    ----------
    image : ndarray
        (H, W, 3) BGR or (H, W) grey, uint8.
    frozen : bool
        The source saw the same content as the frame before.

    Returns
    -------
    str
        One of ``HEALTH``. Costs a few thousand pixels whatever the resolution.
    """
    if frozen:
        return "frozen"
    g = image if image.ndim == 2 else image[:, :, 1]
    h, w = g.shape[:2]
    sub = g[:: max(1, h // 64), :: max(1, w // 64)]
    if np.percentile(sub, 99) < BLACK_P99:
        return "black"
    if np.count_nonzero(sub >= 250) > SATURATED_FRACTION * sub.size:
        return "saturated"
    # Neighbouring pixels along 16 rows: a view of anything is smooth at
    # the pixel scale, static is not (some 16,000 pairs: the correlation to
    # within 0.01).
    rows = g[:: max(1, h // 16), : min(w, 1024)].astype(np.float32)
    a, b = rows[:, :-1].ravel(), rows[:, 1:].ravel()
    a -= a.mean()
    b -= b.mean()
    sa, sb = float(np.sqrt(a @ a)), float(np.sqrt(b @ b))
    if sa > 0 and sb > 0:
        corr = float(a @ b) / (sa * sb)
        if corr < NOISE_CORRELATION:
            return "noise"
    return "ok"


class FrameSource(ABC):
    """Base of every source. Subclasses implement ``_next()`` returning
    ``(image, stamp, index)`` (index = the source's own frame counter, used for
    gap detection, or None), or None at the end of the stream."""

    kind = "abstract"

    def __init__(self, name: str, nominal_fps: float | None = None, check_frozen: bool = True):
        self.name = name
        self.nominal_fps = nominal_fps
        self.check_frozen = check_frozen
        self.stats = SourceStats()
        self._seq = 0
        self._last_hash: int | None = None
        self._last_stamp: float | None = None
        self._last_index: int | None = None
        self._shape: tuple | None = None
        self._closed = False
        # Files end when they run out; a live camera only times out.
        self._ends_on_none = True
        self.ended = False

    @abstractmethod
    def _next(self, timeout: float | None):
        ...

    def _close(self):
        pass

    def read(self, timeout: float | None = None) -> Frame | None:
        """The next good frame, or None at the end of the stream / on timeout."""
        while True:
            if self._closed or self.ended:
                return None
            try:
                raw = self._next(timeout)
            except SourceError:
                raise
            except Exception as e:  # a backend hiccup must not end the loop
                self.stats.corrupt += 1
                self.stats.warn(f"{self.name}: read failed ({type(e).__name__}: {e})")
                return None
            if raw is None:
                if self._ends_on_none:
                    self.ended = True
                return None
            image, stamp, index = raw[:3]
            image = self._validate(image)
            if image is None:
                continue
            return self._make_frame(image, stamp, index, raw)

    def _validate(self, image):
        if not isinstance(image, np.ndarray) or image.size == 0 or image.ndim not in (2, 3) or (
                image.ndim == 3 and image.shape[2] not in (1, 3, 4)):
            self.stats.corrupt += 1
            desc = getattr(image, "shape", type(image).__name__)
            self.stats.warn(f"{self.name}: corrupt frame skipped ({desc})")
            return None
        if image.dtype != np.uint8:
            if image.dtype == np.uint16:
                image = (image >> 8).astype(np.uint8)
            elif np.issubdtype(image.dtype, np.floating) and np.all(np.isfinite(image[::16, ::16])):
                image = np.clip(image * 255.0, 0, 255).astype(np.uint8)
            else:
                self.stats.corrupt += 1
                self.stats.warn(f"{self.name}: corrupt frame skipped (dtype {image.dtype})")
                return None
        if image.ndim == 3 and image.shape[2] == 1:
            image = image[:, :, 0]
        elif image.ndim == 3 and image.shape[2] == 4:
            image = cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
        if self._shape is not None and image.shape != self._shape:
            self.stats.corrupt += 1
            self.stats.warn(f"{self.name}: frame of shape {image.shape} skipped, stream is {self._shape}")
            return None
        self._shape = image.shape
        return image

    def _make_frame(self, image, stamp, index, raw) -> Frame:
        dropped = 0
        if index is not None and self._last_index is not None and index > self._last_index + 1:
            dropped = index - self._last_index - 1
        elif (self.nominal_fps and self._last_stamp is not None
              and stamp - self._last_stamp > 2.5 / self.nominal_fps):
            dropped = max(1, int(round((stamp - self._last_stamp) * self.nominal_fps)) - 1)
        if dropped:
            self.stats.gaps += 1
            self.stats.dropped += dropped
        frozen = False
        if self.check_frozen:
            h = content_hash(image)
            frozen = h == self._last_hash
            self._last_hash = h
            if frozen:
                self.stats.frozen += 1
        self._last_stamp = stamp
        if index is not None:
            self._last_index = index
        health = frame_health(image, frozen)
        if health != "ok":
            self.stats.unhealthy += 1
            if health != "frozen":
                self.stats.warn(f"{self.name}: frame {self._seq} is {health}")
        frame = Frame(image, float(stamp), self._seq, self.name, frozen, dropped,
                      raw[3] if len(raw) > 3 else None, health)
        self._seq += 1
        self.stats.frames += 1
        return frame

    def close(self):
        if not self._closed:
            self._closed = True
            self._close()

    def __iter__(self) -> Iterator[Frame]:
        """Frames until the stream ends (a failed read is skipped, not an end)."""
        while not (self.ended or self._closed):
            f = self.read()
            if f is not None:
                yield f

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class VideoFileSource(FrameSource):
    """A recorded video, every frame in order; time from the file's frame rate
    (or the container's timestamps when it has none)."""

    kind = "video"

    def __init__(self, path: str | os.PathLike, fps: float | None = None, start: float = 0.0, **kw):
        path = str(path)
        if not os.path.isfile(path):
            raise SourceError(f"video file {path}: no such file")
        cap = cv2.VideoCapture(path)
        if not cap.isOpened():
            raise SourceError(f"video file {path}: OpenCV cannot open it (unknown format or unreadable)")
        file_fps = cap.get(cv2.CAP_PROP_FPS)
        self.fps = fps or (file_fps if file_fps and file_fps > 0 and np.isfinite(file_fps) else 30.0)
        self.frame_count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        super().__init__(f"video:{Path(path).name}", self.fps, **kw)
        self._cap = cap
        self._index = 0
        self._start = start
        self._failures = 0

    def _next(self, timeout):
        while True:
            ok, image = self._cap.read()
            if ok:
                i = self._index
                self._index += 1
                self._failures = 0
                return image, self._start + i / self.fps, i
            # A damaged packet fails one read; a run of failures is the end.
            self._failures += 1
            if self.frame_count and self._index < self.frame_count and self._failures < 5:
                self._index += 1
                self.stats.corrupt += 1
                self.stats.warn(f"{self.name}: frame {self._index - 1} undecodable, skipped")
                continue
            return None

    def _close(self):
        self._cap.release()


_NUM = re.compile(r"(\d+)(?!.*\d)")
IMAGE_EXTS = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".pgm", ".ppm")


class ImageFolderSource(FrameSource):
    """A folder of images or a numbered pattern (``frames/%05d.png`` or a glob);
    frames in numeric order, gaps in the numbering reported as dropped frames."""

    kind = "images"

    def __init__(self, path: str | os.PathLike, fps: float = 15.0, start: float = 0.0, **kw):
        path = str(path)
        if os.path.isdir(path):
            files = [os.path.join(path, f) for f in os.listdir(path) if f.lower().endswith(IMAGE_EXTS)]
        elif "%" in path:
            files = glob.glob(re.sub(r"%0?\d*d", "*", path))
        else:
            files = glob.glob(path)
        files = [f for f in files if os.path.isfile(f)]
        if not files:
            raise SourceError(f"image source {path}: no image files found")

        def number(f):
            m = _NUM.search(Path(f).stem)
            return int(m.group(1)) if m else -1

        files.sort(key=lambda f: (number(f), f))
        self.files = files
        self.numbers = [number(f) for f in files]
        self.fps = fps
        super().__init__(f"images:{Path(path).name}", fps, **kw)
        self._i = 0
        self._start = start
        self._n0 = self.numbers[0] if self.numbers[0] >= 0 else 0

    def _next(self, timeout):
        while self._i < len(self.files):
            f, n = self.files[self._i], self.numbers[self._i]
            i = self._i
            self._i += 1
            image = cv2.imread(f, cv2.IMREAD_COLOR)
            if image is None:
                self.stats.corrupt += 1
                self.stats.warn(f"{self.name}: {f} unreadable, skipped")
                continue
            idx = n - self._n0 if n >= 0 else i
            return image, self._start + idx / self.fps, idx
        return None


class CallableSource(FrameSource):
    """Frames from any callable returning ``image``, ``(image, stamp)`` or
    ``(image, stamp, truth)``, or None at the end. Composition code feeds it
    the twin's renderer; vision never imports the twin."""

    kind = "callable"

    def __init__(self, fn: Callable, fps: float = 15.0, clock: Callable[[], float] | None = None,
                 name: str = "callable", **kw):
        if not callable(fn):
            raise SourceError(f"callable source: {fn!r} is not callable")
        super().__init__(name, fps, **kw)
        self._fn = fn
        self._clock = clock
        self._i = 0
        self.fps = fps

    def _next(self, timeout):
        out = self._fn()
        if out is None:
            return None
        truth = None
        if isinstance(out, tuple):
            if len(out) == 3:
                image, stamp, truth = out
            elif len(out) == 2:
                image, stamp = out
            else:
                raise ValueError(f"callable returned a tuple of {len(out)}")
        else:
            image = out
            stamp = self._clock() if self._clock else self._i / self.fps
        self._i += 1
        return image, float(stamp), None, truth


class CameraSource(FrameSource):
    """A live camera through OpenCV. A grab thread reads continuously so that
    :meth:`read` always hands out the newest frame; frames that were superseded
    before anyone read them are counted as dropped."""

    kind = "camera"

    def __init__(self, device: int | str = 0, width: int | None = None, height: int | None = None,
                 fps: float | None = None, fourcc: str | None = "MJPG", exposure: float | None = None,
                 backend: int = cv2.CAP_ANY, open_timeout: float = 5.0, **kw):
        if isinstance(device, str) and device.isdigit():
            device = int(device)
        self.device = device
        cap = cv2.VideoCapture(device, backend)
        if not cap.isOpened():
            raise SourceError(f"camera {device!r}: cannot open (not connected, busy, or no permission)")
        if fourcc:
            if len(fourcc) != 4:
                cap.release()
                raise SourceError(f"camera {device!r}: fourcc must have 4 characters, got {fourcc!r}")
            cap.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*fourcc))
        if width:
            cap.set(cv2.CAP_PROP_FRAME_WIDTH, width)
        if height:
            cap.set(cv2.CAP_PROP_FRAME_HEIGHT, height)
        if fps:
            cap.set(cv2.CAP_PROP_FPS, fps)
        if exposure is not None:
            cap.set(cv2.CAP_PROP_AUTO_EXPOSURE, 1)  # manual mode on V4L2
            cap.set(cv2.CAP_PROP_EXPOSURE, exposure)
        cap.set(cv2.CAP_PROP_BUFFERSIZE, 1)
        super().__init__(f"camera:{device}", fps or cap.get(cv2.CAP_PROP_FPS) or None, **kw)
        self._cap = cap
        self._cond = threading.Condition()
        self._latest = None  # (image, stamp, count)
        self._count = 0
        self._handed = -1
        self._stop = threading.Event()
        self._ended = False
        self._failures = 0
        self._thread = threading.Thread(target=self._grab_loop, name=f"grab-{device}", daemon=True)
        self._thread.start()
        with self._cond:
            if not self._cond.wait_for(lambda: self._latest is not None or self._ended, open_timeout):
                self.close()
                raise SourceError(f"camera {device!r}: opened but no frame within {open_timeout} s")
        if self._latest is None:
            self.close()
            raise SourceError(f"camera {device!r}: opened but delivers no frames")

    def _retrieve(self, grabbed: bool):
        """What the grab thread keeps of a grabbed frame; None for none."""
        return self._cap.retrieve()[1] if grabbed else None

    def _grab_loop(self):
        while not self._stop.is_set():
            ok = self._cap.grab()
            stamp = time.time()
            image = self._retrieve(ok)
            if image is None:
                self._failures += 1
                self.stats.corrupt += 1
                if self._failures >= 50:
                    break
                time.sleep(0.01)
                continue
            self._failures = 0
            with self._cond:
                self._latest = (image, stamp, self._count)
                self._count += 1
                self._cond.notify_all()
        with self._cond:
            self._ended = True
            self._cond.notify_all()

    def _next(self, timeout):
        self._ends_on_none = self._ended
        with self._cond:
            ok = self._cond.wait_for(lambda: (self._latest is not None and self._latest[2] > self._handed)
                                     or self._ended, timeout)
            if not ok or self._latest is None or self._latest[2] <= self._handed:
                if self._ended:
                    self.stats.warn(f"{self.name}: camera stopped delivering frames")
                return None
            image, stamp, count = self._latest
            self._handed = count
        return image, stamp, count

    def _close(self):
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._cap.release()


SOURCES: dict[str, type[FrameSource]] = {
    "camera": CameraSource,
    "video": VideoFileSource,
    "images": ImageFolderSource,
    "callable": CallableSource,
}


def open_source(kind: str, *args, **kwargs) -> FrameSource:
    """Open a source by name, as python-can's ``Bus(interface=...)`` does."""
    try:
        cls = SOURCES[kind]
    except KeyError:
        raise SourceError(f"unknown frame source {kind!r}; known: {', '.join(SOURCES)}") from None
    return cls(*args, **kwargs)


def source_from_config(cfg, path: str | None = None, **overrides) -> FrameSource:
    """The source named in ``[vision.source]``; ``path`` (a video, folder or
    pattern) overrides it, e.g. for ``kbarena track VIDEO``."""
    from .config import vision_config
    s = vision_config(cfg).source
    if path is not None:
        kind = "images" if os.path.isdir(path) or "%" in path or "*" in path else "video"
        if kind == "video":
            return open_source(kind, path, fps=overrides.get("fps"))
        return open_source(kind, path, fps=overrides.get("fps") or s.fps or 15.0)
    if s.kind == "camera":
        return open_source("camera", s.device, width=s.width, height=s.height, fps=s.fps, fourcc=s.fourcc,
                           exposure=s.exposure)
    if s.kind == "video":
        return open_source("video", s.path)
    if s.kind == "images":
        return open_source("images", s.path, fps=s.fps or 15.0)
    raise SourceError("source kind 'callable' is fed by code (the twin's renderer), not opened from a config")
