"""Frames that arrive compressed keep their bytes.

A 1080p USB camera at 30 fps, an MJPEG video file and a recorded run all
deliver JPEG: the host decodes it and the tracker works on the decoded
pixels. When the frame keeps the JPEG it came in (:class:`JpegFrame`), the
recorder writes those very bytes and a replay decodes them to the pixels the
tracker saw -- an exact replay with nothing encoded in the loop's thread. Only
frames born raw (the twin's renderer, a raw-pixel camera) need encoding to be
recorded; see :mod:`deploy.recorder` for what that costs and what it keeps.

Both the live side and replay decode with ``cv2.imdecode``
(:func:`decode_jpeg`), so the pixels are the same bit for bit.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

import cv2
import numpy as np

from vision.sources import Frame, SourceError, VideoFileSource

__all__ = ["JpegFrame", "jpeg_of", "with_jpeg", "decode_jpeg", "is_mjpeg", "MjpegFileSource"]


@dataclass(frozen=True, eq=False)
class JpegFrame(Frame):
    """A :class:`vision.sources.Frame` whose ``image`` is the decoded ``jpeg``."""
    jpeg: bytes = b""


def jpeg_of(frame) -> bytes | None:
    """The JPEG a frame was decoded from, or None for a frame born raw."""
    data = getattr(frame, "jpeg", None)
    return data or None


def with_jpeg(frame: Frame, data: bytes) -> JpegFrame:
    """``frame`` (whose image is ``decode_jpeg(data)``) carrying ``data``."""
    return JpegFrame(**{f.name: getattr(frame, f.name) for f in fields(Frame)}, jpeg=bytes(data))


def decode_jpeg(data) -> np.ndarray | None:
    """JPEG bytes to the BGR (or grey) array, as replay decodes them; None if undecodable."""
    buf = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1)
    return cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)


def is_mjpeg(path) -> bool:
    """Whether OpenCV reads ``path`` as a Motion-JPEG video (each frame one JPEG)."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened():
            return False
        code = int(cap.get(cv2.CAP_PROP_FOURCC))
        return "".join(chr((code >> (8 * k)) & 0xFF) for k in range(4)).upper() == "MJPG"
    finally:
        cap.release()


class MjpegFileSource(VideoFileSource):
    """A Motion-JPEG video file read packet by packet: each frame is the JPEG
    as stored in the file, decoded here and kept on the frame
    (:class:`JpegFrame`), so recording it costs no encoding and replays exactly.
    Time, gaps and frame checks as :class:`vision.sources.VideoFileSource`."""

    kind = "mjpeg"

    def __init__(self, path, fps: float | None = None, start: float = 0.0, **kw):
        super().__init__(path, fps, start, **kw)
        # -1: hand out the demuxed packets instead of decoded images
        if not self._cap.set(cv2.CAP_PROP_FORMAT, -1):
            raise SourceError(f"video file {path}: OpenCV cannot hand out its JPEG packets")
        self._packet: bytes | None = None

    def _next(self, timeout):
        while True:
            ok, buf = self._cap.read()
            if not ok:
                return None
            i = self._index
            self._index += 1
            image = decode_jpeg(buf) if buf is not None and buf.size else None
            if image is None:
                self.stats.corrupt += 1
                self.stats.warn(f"{self.name}: frame {i} undecodable, skipped")
                continue
            self._packet = buf.tobytes()
            return image, self._start + i / self.fps, i

    def read(self, timeout: float | None = None):
        frame = super().read(timeout)
        if frame is None or self._packet is None:
            return frame
        return with_jpeg(frame, self._packet)
