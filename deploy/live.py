"""The running loop, live in Foxglove or Lichtblick over the Foxglove WebSocket
protocol (foxglove-sdk): the same topics and schemas as a recording
(:mod:`deploy.recorder`), served on ``lab.live_host:lab.live_port`` --
loopback (127.0.0.1) unless the config says otherwise.

The view never slows the loop: on each step it keeps only the newest tick,
and a thread of its own encodes the image (JPEG, at most ``max_fps``) and
sends; a viewer that cannot keep up sees fewer frames, the loop does not wait.
"""
from __future__ import annotations

import logging
import threading

from mcap_protobuf.schema import build_file_descriptor_set

from arena.codec import encode

from . import foxglove_msgs as fm
from .frames import jpeg_of
from .loop import Observer, Tick

log = logging.getLogger("kbarena.live")


class LiveView(Observer):
    """Parameters
    ----------
    cfg : ArenaConfig
    camera : CameraModel, optional
        For the annotations over the image (default: the config's).
    host, port : str, int
        Where the WebSocket server listens; port 0 picks a free one.
    max_fps : float
        Images per second sent at most.
    """

    def __init__(self, cfg, *, camera=None, host: str = "127.0.0.1", port: int = 8765, max_fps: float = 10.0,
                 jpeg_quality: int = 80):
        import foxglove

        if camera is None:
            from vision.config import camera_model

            camera = camera_model(cfg)
        self.annotator = fm.Annotator(cfg, camera)
        self.camera = camera
        self.jpeg_quality = jpeg_quality
        self.min_dt = 1.0 / max_fps
        self._ctx = foxglove.Context()
        self.server = foxglove.start_server(name=f"kbarena {cfg.name}", host=host, port=port, context=self._ctx)
        self._channels = {}
        self._fox = foxglove
        self._latest: Tick | None = None
        self._cond = threading.Condition()
        self._closed = False
        self._last_image = None
        self.sent = 0
        self._thread = threading.Thread(target=self._run, name="live-view", daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return int(self.server.port)

    def _proto_channel(self, topic: str, cls):
        ch = self._channels.get(topic)
        if ch is None:
            schema = self._fox.Schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf",
                                      data=build_file_descriptor_set(cls).SerializeToString())
            ch = self._fox.Channel(topic, schema=schema, message_encoding="protobuf", context=self._ctx)
            self._channels[topic] = ch
        return ch

    def _json_channel(self, topic: str, name: str):
        ch = self._channels.get(topic)
        if ch is None:
            ch = self._fox.Channel(topic, schema={"title": name, "type": "object"}, context=self._ctx)
            self._channels[topic] = ch
        return ch

    def _proto(self, topic: str, t: float, msg) -> None:
        self._proto_channel(topic, type(msg)).log(msg.SerializeToString(), log_time=int(t * 1e9))

    def on_tick(self, tick: Tick) -> None:
        with self._cond:
            self._latest = tick
            self._cond.notify()

    def on_event(self, t: float, kind: str, text: str) -> None:
        try:
            self._proto("/events", t, fm.log(t, kind, text, "error" if kind == "error" else "info"))
        except Exception:
            log.exception("live view: event not sent")

    def _run(self) -> None:
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._latest is not None or self._closed)
                if self._closed:
                    return
                tick, self._latest = self._latest, None
            try:
                self._send(tick)
            except Exception:  # the view is never worth stopping the loop for
                log.exception("live view: tick not sent")

    def _send(self, tick: Tick) -> None:
        state = tick.state
        t = state.stamp if state is not None else tick.t
        if state is not None:
            self._json_channel("/arena/state", "ArenaState").log(encode(state), log_time=int(t * 1e9))
        if tick.command is not None:
            self._json_channel("/light/command", "LightCommand").log(encode(tick.command), log_time=int(t * 1e9))
        if tick.status is not None:
            self._json_channel("/light/status", "LightStatus").log(encode(tick.status), log_time=int(t * 1e9))
        self._proto("/arena/scene", t, self.annotator.scene(t, state, tick.command))
        frame = tick.frame
        if frame is not None and (self._last_image is None or t - self._last_image >= self.min_dt):
            self._last_image = t
            jpeg = jpeg_of(frame) or fm.encode_jpeg(frame.image, self.jpeg_quality)
            self._proto("/camera/image", t, fm.compressed_image(jpeg, t))
            self._proto("/camera/annotations", t, self.annotator.image(t, state, tick.command))
        self.sent += 1

    def close(self) -> None:
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=2.0)
        try:
            self.server.stop()
        except Exception:
            pass

    def on_end(self, result) -> None:
        pass
