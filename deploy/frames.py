"""Frames that arrive compressed keep their bytes.

A 1080p USB camera at 30 fps, an MJPEG video file and a recorded run all
deliver JPEG: the host decodes it and the tracker works on the decoded
pixels. When the frame keeps the JPEG it came in (:class:`JpegFrame`), the
recorder writes those very bytes and a replay decodes them to the pixels the
tracker saw -- an exact replay with nothing encoded in the loop's thread. Only
frames born raw (the twin's renderer, a raw-pixel camera) need encoding to be
recorded; see :mod:`deploy.recorder` for what that costs and what it keeps.

Both the live side and replay decode with :func:`decode_jpeg`, so the
pixels are the same bit for bit.

A live MJPEG camera (:class:`MjpegCameraSource`) hands its buffers over the
same way: OpenCV's V4L2 backend returns the driver's buffer untouched when
``CAP_PROP_CONVERT_RGB`` is off (its FFmpeg backend does so for a file with
``CAP_PROP_FORMAT = -1``), and the grab thread keeps the newest buffer as
bytes; only the frames the loop takes are decoded.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, fields

import cv2
import numpy as np
import simplejpeg

from vision.sources import CameraSource, Frame, SourceError, VideoFileSource

__all__ = ["JpegFrame", "jpeg_of", "with_jpeg", "decode_jpeg", "is_mjpeg", "MjpegFileSource", "MjpegCameraSource"]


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
    """JPEG bytes to the BGR (or grey) array, as replay decodes them; None if undecodable.

    libjpeg-turbo through ``simplejpeg`` (without the interpreter lock, about
    a fifth less CPU than ``cv2.imdecode`` on a 1080p frame: the decode is the
    loop's largest cost after the tracker with an MJPEG camera), with its
    accurate DCT and upsampling, so every machine decodes the same pixels;
    anything it does not take (CMYK, 12-bit, a truncated file) goes to OpenCV.
    """
    buf = np.frombuffer(data, np.uint8) if not isinstance(data, np.ndarray) else data.reshape(-1)
    try:
        _, _, colour, _ = simplejpeg.decode_jpeg_header(buf)
        if colour in ("YCbCr", "RGB"):
            return simplejpeg.decode_jpeg(buf, colorspace="BGR")
        if colour == "Gray":
            return simplejpeg.decode_jpeg(buf, colorspace="GRAY")[:, :, 0]
    except ValueError:
        pass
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


class MjpegCameraSource(CameraSource):
    """A live camera whose MJPEG buffers are kept as they came (:class:`JpegFrame`):
    recorded without encoding, replayed exactly. Newest frame wins, drops and
    timeouts as :class:`vision.sources.CameraSource`.

    Parameters
    ----------
    device : int or str
        Camera index or device path (V4L2), or -- with ``backend=cv2.CAP_FFMPEG``
        -- anything FFmpeg opens as MJPEG, e.g. a Motion-JPEG file read as fast
        as it decodes (how the tests drive this class without a camera).
    backend : int
        ``cv2.CAP_V4L2`` (default) or ``cv2.CAP_FFMPEG``.
    **kw
        As for ``CameraSource`` (``width``, ``height``, ``fps``, ``exposure``
        ...); ``fourcc`` is always ``MJPG``.

    Raises
    ------
    SourceError
        When the camera cannot be opened, or does not hand out its MJPEG
        buffers (then use ``CameraSource``, which decodes whatever it gets).
    """

    kind = "mjpeg_camera"

    def __init__(self, device=0, *, backend: int = cv2.CAP_V4L2, **kw):
        kw.pop("fourcc", None)
        self._raw_backend = backend
        self._raw_ok: bool | None = None
        self._raw_fourcc = ""
        self._packet: bytes | None = None
        try:
            super().__init__(device, fourcc="MJPG", backend=backend, **kw)
        except SourceError:
            if self._raw_ok is False:
                raise SourceError(f"camera {device!r}: does not hand out its MJPEG buffers through OpenCV "
                                  f"(it delivers {self._raw_fourcc!r})") from None
            raise

    def _grab_loop(self):
        # The capture's settings belong to the thread that grabs.
        cap = self._cap
        self._raw_fourcc = _fourcc(cap)
        if self._raw_backend == cv2.CAP_FFMPEG:
            self._raw_ok = bool(cap.set(cv2.CAP_PROP_FORMAT, -1))
        else:
            self._raw_ok = bool(cap.set(cv2.CAP_PROP_CONVERT_RGB, 0)) and self._raw_fourcc == "MJPG"
        if not self._raw_ok:
            with self._cond:
                self._ended = True
                self._cond.notify_all()
            return
        super()._grab_loop()

    def _retrieve(self, grabbed: bool):
        # The driver's buffer as it came: one JPEG, decoded only when taken.
        buf = self._cap.retrieve()[1] if grabbed else None
        return buf.tobytes() if buf is not None and buf.size else None

    def _next(self, timeout):
        raw = super()._next(timeout)
        if raw is None:
            return None
        data, stamp, count = raw
        image = decode_jpeg(data)  # only the frames the loop takes are decoded
        if image is None:
            self._packet = None
            return np.zeros(0, np.uint8), stamp, count  # read() counts it corrupt and skips it
        self._packet = data
        return image, stamp, count

    def read(self, timeout: float | None = None):
        frame = super().read(timeout)
        if frame is None or self._packet is None:
            return frame
        return with_jpeg(frame, self._packet)


def _fourcc(cap) -> str:
    code = int(cap.get(cv2.CAP_PROP_FOURCC))
    return "".join(chr((code >> (8 * k)) & 0xFF) for k in range(4)).upper()
