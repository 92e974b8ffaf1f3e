"""Videos a browser plays: H.264 (yuv420p, even sizes) in MP4 through PyAV, and
the overlay video as a loop observer.

    with H264Writer("run.mp4", fps=15) as w:
        w.write(bgr_image)
"""
from __future__ import annotations

from fractions import Fraction
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from arena.errors import ArenaError

from .loop import Observer, Tick
from .overlay import draw_overlay


class VideoError(ArenaError):
    """A video that cannot be written."""


def _even(n: int) -> int:
    return max(2, int(n) - int(n) % 2)


class H264Writer:
    """BGR frames -> H.264 MP4 (yuv420p, ``+faststart`` so a browser starts
    playing before it has the whole file).

    Parameters
    ----------
    path : path
    fps : float
        Frames per second of the file.
    crf : int
        x264 constant rate factor (lower is better; 23 is x264's default).
    preset : str
        x264 speed preset.
    """

    def __init__(self, path, fps: float, *, crf: int = 23, preset: str = "veryfast"):
        import av

        self.path = Path(path)
        self.fps = Fraction(fps).limit_denominator(1000)
        self.crf, self.preset = crf, preset
        try:
            self._out = av.open(str(self.path), mode="w", options={"movflags": "+faststart"})
        except Exception as e:
            raise VideoError(f"{self.path}: cannot open for writing ({e})") from None
        self._stream = None
        self.frames = 0
        self.size: tuple[int, int] | None = None

    def _open_stream(self, w: int, h: int):
        s = self._out.add_stream("libx264", rate=self.fps)
        s.width, s.height = w, h
        s.pix_fmt = "yuv420p"
        s.options = {"crf": str(self.crf), "preset": self.preset}
        self._stream = s
        self.size = (w, h)

    def write(self, image: np.ndarray) -> None:
        """One BGR (or grey) uint8 frame; every frame must have the first one's size."""
        import av

        if image.ndim == 2:
            image = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
        h, w = image.shape[:2]
        if self._stream is None:
            self._open_stream(_even(w), _even(h))
        W, H = self.size
        if (w, h) != (W, H):
            image = image[:H, :W] if w >= W and h >= H else cv2.resize(image, (W, H))
        frame = av.VideoFrame.from_ndarray(np.ascontiguousarray(image), format="bgr24")
        frame.pts = self.frames
        for packet in self._stream.encode(frame):
            self._out.mux(packet)
        self.frames += 1

    def close(self) -> None:
        if self._out is None:
            return
        try:
            if self._stream is not None:
                for packet in self._stream.encode(None):
                    self._out.mux(packet)
        finally:
            self._out.close()
            self._out = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class OverlayVideo(Observer):
    """The camera view with what the loop saw drawn over it (robots, parts,
    goal, light and its target), one video frame per ``every`` seconds of loop
    time, downscaled to ``width`` pixels.

    ``render()`` gives a camera image when the step carried no frame (the
    twin's truth); ``text(tick)`` the overlay lines; ``hold`` seconds of the
    last picture with ``end_text()`` close the video. ``goal_pose`` may be a
    callable (the goal of the moment); ``decorate(image, scale)`` draws extra
    layers (a plan, a path) on the downscaled picture before the overlay."""

    def __init__(self, path, cfg, camera, goal_pose=None, *, width: int = 960, fps: float = 15.0,
                 every: float = 0.0, text: Callable[[Tick], list[str]] | None = None,
                 render: Callable[[], np.ndarray] | None = None, hold: float = 0.0,
                 end_text: Callable[[], str] | None = None,
                 decorate: Callable[[np.ndarray, float], None] | None = None):
        self.path = Path(path)
        self.cfg, self.camera, self.goal_pose = cfg, camera, goal_pose
        self.width = _even(min(width, camera.width))
        self.height = _even(round(camera.height * self.width / camera.width))
        self.fps, self.every, self.hold = fps, every, hold
        self.text, self.render, self.end_text = text, render, end_text
        self.decorate = decorate
        self._writer: H264Writer | None = None
        self._next = None
        self._last = None

    @property
    def frames(self) -> int:
        return self._writer.frames if self._writer is not None else 0

    def on_start(self, loop) -> None:
        self._writer = H264Writer(self.path, self.fps)

    def on_tick(self, tick: Tick) -> None:
        if self._next is not None and tick.t < self._next:
            return
        self._next = tick.t + self.every if self._next is None else self._next + self.every
        img = tick.frame.image if tick.frame is not None else (self.render() if self.render else None)
        if img is None:
            return
        small = cv2.resize(img, (self.width, self.height), interpolation=cv2.INTER_AREA)
        if small.ndim == 2:
            small = cv2.cvtColor(small, cv2.COLOR_GRAY2BGR)
        lines = self.text(tick) if self.text else []
        if self.decorate is not None:
            self.decorate(small, self.width / self.camera.width)
        self._last = (small, tick, lines)
        self._writer.write(draw_overlay(small, self.camera, self.cfg, tick.state, self._goal(), tick.command,
                                        lines))

    def _goal(self):
        return self.goal_pose() if callable(self.goal_pose) else self.goal_pose

    def on_end(self, result) -> None:
        if self._writer is None:
            return
        try:
            if self._last is not None and self.hold > 0:
                small, tick, lines = self._last
                last = draw_overlay(small, self.camera, self.cfg, tick.state, self._goal(), tick.command,
                                    lines + ([self.end_text()] if self.end_text else []))
                for _ in range(int(round(self.hold * self.fps))):
                    self._writer.write(last)
        finally:
            self._writer.close()
