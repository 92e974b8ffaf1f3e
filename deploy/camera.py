"""The camera of a loop: the one in the config, or anything that stands in for
it -- a plain video file, an image folder or numbered pattern, a recorded run
(``.mcap``), a device number -- wherever a camera goes (``kbarena run``,
``kbarena node camera``, ``kbarena replay``)."""
from __future__ import annotations

import os

from arena.errors import ConfigError


def open_camera(cfg, camera: str | None = None, *, fps: float | None = None):
    """A :class:`vision.sources.FrameSource`.

    Parameters
    ----------
    cfg : ArenaConfig
        ``[vision.source]`` is used when ``camera`` is None.
    camera : str, optional
        A video file, an image folder or pattern, a ``.mcap`` recording, or a
        camera device number.
    fps : float, optional
        Frame rate to assume for a video or images that carry none (frames/s).
    """
    from vision.sources import SourceError, open_source, source_from_config

    try:
        if camera is None:
            from vision.config import vision_config

            s = vision_config(cfg).source
            if s.kind == "camera" and (s.fourcc or "").upper() == "MJPG":
                return _mjpeg_camera(s.device, lambda: source_from_config(cfg), width=s.width, height=s.height,
                                     fps=s.fps, exposure=s.exposure)
            mjpeg = _mjpeg_source(s.path, None) if s.kind == "video" and s.path else None
            return mjpeg if mjpeg is not None else source_from_config(cfg)
        if str(camera).endswith(".mcap"):
            from .runfile import McapFrameSource

            return McapFrameSource(camera)
        if str(camera).isdigit() and not os.path.exists(str(camera)):
            return _mjpeg_camera(int(camera), lambda: open_source("camera", int(camera), fps=fps), fps=fps)
        mjpeg = _mjpeg_source(str(camera), fps)
        return mjpeg if mjpeg is not None else source_from_config(cfg, str(camera), fps=fps)
    except SourceError as e:
        raise ConfigError(str(camera) if camera else cfg.file, None if camera else "vision.source", str(e)) from None


def _mjpeg_camera(device, fallback, **kw):
    """A live camera that hands out its MJPEG buffers as they came
    (:class:`deploy.frames.MjpegCameraSource`: recorded without encoding,
    replayed exactly), else ``fallback()`` -- a camera OpenCV decodes for us."""
    import logging

    from vision.sources import SourceError

    from .frames import MjpegCameraSource

    try:
        return MjpegCameraSource(device, **kw)
    except SourceError as e:
        logging.getLogger("kbarena.camera").info("%s; decoding its frames instead", e)
        return fallback()


def _mjpeg_source(path: str, fps: float | None):
    """A Motion-JPEG file read as its JPEGs (:class:`deploy.frames.MjpegFileSource`:
    recorded without encoding, replayed exactly), or None for any other path."""
    from .frames import MjpegFileSource, is_mjpeg

    if os.path.isfile(path) and not path.endswith(".mcap") and is_mjpeg(path):
        return MjpegFileSource(path, fps=fps)
    return None


class PacedSource:
    """A stand-in that behaves like a camera: frames handed out at the
    source's frame rate, each stamped with the wall clock (``time.time()``)
    when handed out; with ``repeat`` a file starts again when it ends.

    Parameters
    ----------
    open_source : callable
        ``open_source() -> FrameSource``; called again to repeat.
    fps : float, optional
        Frames per second (default: the source's own rate, else 15).
    """

    def __init__(self, open_source, *, fps: float | None = None, repeat: bool = False):
        import time

        self._open = open_source
        self.source = open_source()
        self.fps = float(fps or getattr(self.source, "fps", None) or 15.0)
        self.repeat = repeat
        self.name = getattr(self.source, "name", "stand-in")
        self._time = time
        self._due = time.monotonic()
        self._seq = 0

    @property
    def ended(self) -> bool:
        return self.source.ended and not self.repeat

    @property
    def stats(self):
        return self.source.stats

    def read(self, timeout=None):
        from dataclasses import replace

        frame = self.source.read(timeout)
        if frame is None and self.source.ended and self.repeat:
            self.source.close()
            self.source = self._open()
            frame = self.source.read(timeout)
        if frame is None:
            return None
        t = self._time
        wait = self._due - t.monotonic()
        if wait > 0:
            t.sleep(wait)
        self._due = max(self._due + 1.0 / self.fps, t.monotonic() - 1.0 / self.fps)
        self._seq += 1
        return replace(frame, stamp=t.time(), seq=self._seq - 1)

    def close(self) -> None:
        self.source.close()


def is_live(camera: str | None, cfg) -> bool:
    """Whether frames come from a live camera (else a stand-in to pace)."""
    if camera is None:
        from vision.config import vision_config

        return vision_config(cfg).source.kind == "camera"
    return str(camera).isdigit() and not os.path.exists(str(camera))
