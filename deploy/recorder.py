"""Recording a run in MCAP, with Foxglove's well-known schemas.

One file, ``runs/<timestamp>/run.mcap``, holds everything needed to look at a
run in Foxglove or Lichtblick and to replay it (``kbarena replay``):

==========================  =============================  ============================================
topic                       schema                         what
==========================  =============================  ============================================
``/camera/image``           foxglove.CompressedImage       every frame the tracker saw (``frames="jpeg"``)
                            or foxglove.RawImage           ... or the raw pixels (``frames="raw"``)
``/camera/reference``       (as ``/camera/image``)         lamp-off board frames the tracker learnt from
``/camera/calibration``     foxglove.CameraCalibration     intrinsics of the camera model the tracker used
``/camera/annotations``     foxglove.ImageAnnotations      robots, parts, goal, light over the image
``/arena/scene``            foxglove.SceneUpdate           the same in 3-D, frame ``table`` (metres)
``/arena/state``            ArenaState (JSON, arena.codec) the state the controller acted on
``/light/command``          LightCommand (JSON)            what the controller commanded
``/light/status``           LightStatus (JSON)             what the light did
``/estop``                  EStop (JSON)                   e-stops and resets
``/events``                 foxglove.Log                   start, end, errors, e-stops, node events
==========================  =============================  ============================================

Attachments: the arena config (``config.toml``), every calibration file it
names (at its path relative to the config), and ``camera_model.json`` (the
exact camera model the tracker mapped pixels with). Metadata ``run``: the
controller, the state source, the frame encoding, the clock's epoch.

**Frames and exact replay.** A replay is exact when the file holds the very
pixels the tracker saw. Frames that arrive as JPEG -- an MJPEG camera or video
file, a recorded run (:class:`deploy.frames.JpegFrame`) -- are recorded as the
bytes they came in, in every JPEG mode: the tracker saw their decoding, replay
decodes the same bytes, nothing is encoded. For frames born raw (the twin's
renderer, a raw-pixel camera) the mode decides:

- ``frames="jpeg_async"`` (the default, the table's): ``encoders`` threads
  of the recorder's own encode the JPEGs side by side (OpenCV releases the
  GIL; a 1080p frame is about 13 ms of CPU, more than one thread can give 30
  of a second on a busy machine), the writer thread writes them in order, the
  loop's thread does nothing -- but the tracker saw the raw pixels, so a
  replay of those frames comes close (within the JPEG's error) rather than
  bit for bit. The run's ``frames``
  metadata counts the frames recorded as seen and those encoded after, and
  :func:`deploy.replay.replay` reports it.
- ``frames="jpeg"``: each frame is JPEG-encoded in the loop's thread and the
  tracker is handed the *decoded* JPEG -- what an MJPEG camera delivers -- so
  replay is exact at the price of an encode and a decode per frame (tens of
  ms at 1080p; the twin's runs use it: their clock does not wait).
- ``frames="raw"``: the pixels themselves (exact, about 6 MB a 1080p frame).

Chunks are not compressed further: JPEG does not shrink and camera noise
defeats lz4/zstd on raw pixels.

**Surviving a kill.** The file is written by one thread that finishes the
current chunk and flushes it to the OS at least every ``flush_every`` seconds
(and whenever a chunk passes ``chunk_size``). A writer killed with SIGKILL
leaves a file without its summary; :mod:`deploy.runfile` reads it back up to
the last complete chunk -- at most ``flush_every`` seconds are lost.
"""
from __future__ import annotations

import concurrent.futures
import json
import logging
import queue
import threading
import time
from dataclasses import replace
from pathlib import Path

from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from arena.codec import encode

from . import foxglove_msgs as fm
from .frames import jpeg_of
from .loop import Observer, Tick

log = logging.getLogger("kbarena.recorder")

FRAME_MODES = ("jpeg", "raw", "jpeg_async")
JSON_TOPICS = {"/arena/state": "ArenaState", "/light/command": "LightCommand", "/light/status": "LightStatus",
               "/estop": "EStop", "/heartbeat": "Heartbeat"}
PROFILE = "kbarena"


def _json_schema(name: str) -> bytes:
    return json.dumps({"title": name, "type": "object",
                       "description": f"kbarena {name}, arena/codec.py (schema version in field 'v')"}).encode()


class RecordedSource:
    """A frame source whose every frame is recorded as it is read (see the
    module docstring for why the tracker gets the decoded JPEG)."""

    def __init__(self, source, recorder: "RunRecorder"):
        self.source = source
        self.recorder = recorder

    @property
    def ended(self):
        return self.source.ended

    @property
    def stats(self):
        return self.source.stats

    @property
    def fps(self):
        return getattr(self.source, "fps", None)

    def read(self, timeout=None):
        frame = self.source.read(timeout)
        if frame is None:
            return None
        # The stamp travels as integer nanoseconds; the tracker gets it as
        # replay will read it back, so states match to the last bit.
        ns = int(round(frame.stamp * 1e9))
        image = self.recorder.frame(frame.image, ns, "/camera/image", jpeg=jpeg_of(frame))
        return replace(frame, image=image, stamp=ns / 1e9)

    def close(self):
        self.source.close()


class RunRecorder(Observer):
    """The MCAP recorder, as a loop observer.

    Parameters
    ----------
    path : path
        The ``.mcap`` file to write (its folder is created).
    cfg : ArenaConfig
        Attached with the calibration files it names; gives the part shapes and
        goal for the annotations.
    camera : CameraModel, optional
        The tracker's camera model: attached exactly, and used to draw the
        annotations over the image.
    frames : {"jpeg", "raw", "jpeg_async"}
    meta : dict
        Extra ``run`` metadata (controller name, state source ...).
    flush_every : float
        Longest time, seconds of wall clock, between two flushes to the OS.
    max_queue : int
        Items the writer thread may fall behind by before frames are dropped
        (counted in ``dropped``); the loop never waits on the disk.
    max_held_bytes : int
        Raw pixels (``jpeg_async`` and ``raw`` frames waiting for the writer)
        the queue may hold, bytes; beyond it frames are dropped and counted.
    encoders : int
        Threads encoding ``jpeg_async`` frames side by side.
    """

    def __init__(self, path, cfg, *, camera=None, frames: str = "jpeg_async", jpeg_quality: int = 90,
                 meta: dict | None = None, flush_every: float = 1.0, chunk_size: int = 4 << 20,
                 max_queue: int = 512, max_held_bytes: int = 512 << 20, encoders: int = 2):
        if frames not in FRAME_MODES:
            raise ValueError(f"frames must be one of {', '.join(FRAME_MODES)}, got {frames!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.cfg = cfg
        self.camera = camera
        self.frames_mode = frames
        self.jpeg_quality = jpeg_quality
        self.meta = dict(meta or {})
        self.flush_every = float(flush_every)
        self.annotator = fm.Annotator(cfg, camera)
        self.epoch: float | None = None
        self.dropped = 0
        self.frames_as_seen = 0       # recorded as the tracker saw them (exact replay)
        self.frames_encoded_after = 0  # raw frames JPEG-encoded by the writer (replay comes close)
        self.written = 0
        self.flushes = 0
        self.flushed_messages = 0
        self.max_backlog = 0
        self._q: queue.Queue = queue.Queue()
        self._max_queue = max_queue
        self.max_held_bytes = int(max_held_bytes)
        self._held_bytes = 0
        self._held_lock = threading.Lock()
        self._fh = open(self.path, "wb")
        self._w = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.NONE)
        self._w.start(profile=PROFILE, library="kbarena")
        self._channels: dict[str, int] = {}
        self._error: BaseException | None = None
        self._closed = False
        self._encoders = (concurrent.futures.ThreadPoolExecutor(max(1, int(encoders)), thread_name_prefix="mcap-jpeg")
                          if frames == "jpeg_async" else None)
        self._thread = threading.Thread(target=self._run, name="mcap-writer", daemon=True)
        self._thread.start()
        self._put(self._write_header)

    # -- the writer thread ------------------------------------------------------
    def _put(self, fn, *args, frame: bool = False) -> bool:
        backlog = self._q.qsize()
        self.max_backlog = max(self.max_backlog, backlog)
        if frame and backlog >= self._max_queue:
            self.dropped += 1
            if fn == self._pixels:
                self._release(args[0])
            return False
        self._q.put((fn, args))
        return True

    def _run(self) -> None:
        last_flush = time.monotonic()
        while True:
            try:
                item = self._q.get(timeout=max(0.01, self.flush_every / 4))
            except queue.Empty:
                item = ()
            if item is None:
                break
            if item:
                fn, args = item
                try:
                    fn(*args)
                except Exception as e:  # one bad message never stops the recording
                    self._error = e
                    log.exception("recording a message failed")
            if time.monotonic() - last_flush >= self.flush_every:
                self._flush()
                last_flush = time.monotonic()
        self._flush()
        self._w.finish()
        self._fh.close()

    def _flush(self) -> None:
        self._w.flush()
        self.flushes += 1
        # Everything counted here is on the OS's side now: it survives a kill.
        self.flushed_messages = self.written

    def _channel(self, topic: str, proto_cls=None) -> int:
        cid = self._channels.get(topic)
        if cid is None:
            if proto_cls is not None:
                sid = register_schema(self._w, proto_cls)
                cid = self._w.register_channel(topic, "protobuf", sid)
            else:
                name = JSON_TOPICS[topic]
                sid = self._w.register_schema(name, "jsonschema", _json_schema(name))
                cid = self._w.register_channel(topic, "json", sid)
            self._channels[topic] = cid
        return cid

    def _ns(self, t: float) -> int:
        return max(0, int(round((t + (self.epoch or 0.0)) * 1e9)))

    def _msg(self, topic: str, t: float, data: bytes, proto_cls=None) -> None:
        ns = self._ns(t)
        self._w.add_message(self._channel(topic, proto_cls), log_time=ns, data=data, publish_time=ns)
        self.written += 1

    def _proto(self, topic: str, t: float, msg) -> None:
        self._msg(topic, t, msg.SerializeToString(), type(msg))

    def _write_header(self) -> None:
        now_ns = time.time_ns()
        cfg = self.cfg
        if cfg.file and Path(cfg.file).is_file():
            base = Path(cfg.file).parent
            self._w.add_attachment(now_ns, now_ns, "config.toml", "application/toml", Path(cfg.file).read_bytes())
            for rel in calibration_files(cfg):
                p = Path(rel) if Path(rel).is_absolute() else base / rel
                if p.is_file():
                    self._w.add_attachment(now_ns, now_ns, str(rel), "application/json", p.read_bytes())
        if self.camera is not None:
            self._w.add_attachment(now_ns, now_ns, "camera_model.json", "application/json",
                                   json.dumps(camera_model_dict(self.camera)).encode())
        meta = {"frames": self.frames_mode, "config_name": str(getattr(cfg, "name", "")),
                "config_file": str(cfg.file or ""), "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
        meta.update({k: str(v) for k, v in self.meta.items()})
        self._w.add_metadata("run", meta)

    # -- what the loop and the nodes hand in -----------------------------------
    def _set_epoch(self, t: float) -> None:
        if self.epoch is None:
            # A clock that reads like Unix time is used as is; arena time
            # (twin, replay of a twin run) is placed at the recording's start.
            self.epoch = 0.0 if t > 1e8 else time.time() - t
            self._put(lambda: self._w.add_metadata("clock", {"epoch_s": repr(self.epoch)}))

    def frame(self, image, ns: int, topic: str = "/camera/image", *, jpeg: bytes | None = None,
              exact: bool = False):
        """Record one camera image captured at ``ns`` (integer nanoseconds of
        the loop clock).

        Parameters
        ----------
        image : ndarray
            The frame's pixels.
        ns : int
            Capture time, ns of the loop clock.
        topic : str
        jpeg : bytes, optional
            The JPEG ``image`` was decoded from: recorded as is (JPEG modes).
        exact : bool
            Encode in this thread whatever the mode (reference frames: rare,
            and the tracker learns from them).

        Returns
        -------
        ndarray
            The image the tracker should use: ``image`` itself, or the decoded
            JPEG in ``jpeg`` mode (and with ``exact``) for a frame born raw.
        """
        t = ns / 1e9
        self._set_epoch(t)
        ts = fm.stamp_ns(ns)
        if jpeg is not None and self.frames_mode != "raw":
            self.frames_as_seen += 1
            self._put(lambda: self._proto(topic, t, fm.compressed_image(jpeg, ts)), frame=True)
            return image
        if self.frames_mode == "jpeg" or (exact and self.frames_mode == "jpeg_async"):
            self.frames_as_seen += 1
            msg = fm.compressed_image(fm.encode_jpeg(image, self.jpeg_quality), ts)
            self._put(self._proto, topic, t, msg, frame=True)
            return fm.decode_image(msg)
        if self.frames_mode == "jpeg_async":
            # Encoded by the writer thread (OpenCV releases the GIL): nothing
            # in the loop's path, but the tracker saw the raw pixels, so a
            # replay is close to the run rather than identical.
            if self._hold(image):
                self.frames_encoded_after += 1
                # Encoding starts now on a free encoder; the writer takes the
                # JPEG when its turn comes, so messages stay in order.
                jpg = self._encoders.submit(fm.encode_jpeg, image, self.jpeg_quality)
                if not self._put(self._pixels, image, lambda: self._proto(
                        topic, t, fm.compressed_image(jpg.result(), ts)), frame=True):
                    jpg.cancel()
            return image
        if self._hold(image):
            self.frames_as_seen += 1
            self._put(self._pixels, image, lambda: self._proto(topic, t, fm.raw_image(image, ts)), frame=True)
        return image

    def _hold(self, image) -> bool:
        """Whether the queue may hold one more frame of raw pixels (else it is
        dropped and counted): a writer that falls behind never eats the memory."""
        with self._held_lock:
            if self._held_bytes + image.nbytes > self.max_held_bytes:
                self.dropped += 1
                return False
            self._held_bytes += image.nbytes
            return True

    def _pixels(self, image, write) -> None:
        try:
            write()
        finally:
            self._release(image)

    def _release(self, image) -> None:
        with self._held_lock:
            self._held_bytes -= image.nbytes

    def reference(self, image, t: float):
        """A lamp-off board frame the tracker learns from; returns the image to learn."""
        return self.frame(image, int(round(t * 1e9)), "/camera/reference", exact=True)

    def wrap(self, source) -> RecordedSource:
        return RecordedSource(source, self)

    def message(self, topic: str, t: float, msg, data: bytes | None = None) -> None:
        """A loop message (ArenaState, LightCommand, LightStatus, EStop,
        Heartbeat) on one of the JSON topics; ``data``: its encoding as it
        came off the wire (written as is, not encoded again)."""
        self._set_epoch(t)
        self._put(self._msg, topic, t, data if data is not None else encode(msg))

    def state(self, state, data: bytes | None = None) -> None:
        """An ArenaState that did not come through a loop step (the recorder
        node): the state (``data``: as it came off the wire), its scene and
        its image annotations."""
        t = state.stamp
        self._set_epoch(t)

        def write():
            self._msg("/arena/state", t, data if data is not None else encode(state))
            self._proto("/arena/scene", t, self.annotator.scene(t, state))
            if self.camera is not None:
                self._proto("/camera/annotations", t, self.annotator.image(t, state))
        self._put(write)

    def image_message(self, msg, topic: str = "/camera/image") -> None:
        """A camera frame already encoded as a Foxglove image message (the camera node's)."""
        t = fm.seconds(msg.timestamp)
        self._set_epoch(t)
        self._put(self._proto, topic, t, msg, frame=True)

    def on_start(self, loop) -> None:
        if self.camera is not None:
            t = loop.clock()
            self._set_epoch(t)
            self._put(lambda: self._proto("/camera/calibration", t, fm.camera_calibration(self.camera, t)))

    def on_tick(self, tick: Tick) -> None:
        t = tick.state.stamp if tick.state is not None else tick.t
        self._set_epoch(t)
        self._put(self._tick, tick, t)

    def _tick(self, tick: Tick, t: float) -> None:
        if tick.state is not None:
            self._msg("/arena/state", t, encode(tick.state))
        if tick.command is not None:
            self._msg("/light/command", t, encode(tick.command))
        if tick.status is not None:
            self._msg("/light/status", t, encode(tick.status))
        self._proto("/arena/scene", t, self.annotator.scene(t, tick.state, tick.command))
        if self.camera is not None:
            self._proto("/camera/annotations", t, self.annotator.image(t, tick.state, tick.command))

    def on_event(self, t: float, kind: str, text: str) -> None:
        self._set_epoch(t)
        level = "error" if kind == "error" else "warning" if kind in ("estop", "reset") else "info"
        self._put(lambda: self._proto("/events", t, fm.log(t, kind, text, level)))

    def on_end(self, result) -> None:
        self.close()

    def close(self) -> None:
        """Write what is queued, the summary and the footer; idempotent."""
        if self._closed:
            return
        self._closed = True
        self._put(lambda: self._w.add_metadata("frame_record", {"as_seen": str(self.frames_as_seen),
                                                          "encoded_after": str(self.frames_encoded_after)}))
        self._q.put(None)
        self._thread.join()
        if self._encoders is not None:
            self._encoders.shutdown(wait=True)


def calibration_files(cfg) -> list[str]:
    """Calibration files the config names, as written in it (relative to the config's folder)."""
    out = []
    cam = getattr(cfg, "camera", None)
    if cam is not None and getattr(cam, "calibration", None):
        out.append(cam.calibration)
    raw = getattr(cfg, "raw", None) or {}
    ld = raw.get("light_driver", {}) if isinstance(raw, dict) else {}
    for sec, key in (("projector", "map"), ("dmx", "lamp"), ("can", "lamp"), ("can", "dbc")):
        v = ld.get(sec, {}).get(key) if isinstance(ld.get(sec), dict) else None
        if v:
            out.append(v)
    return out


def camera_model_dict(camera) -> dict:
    return {"K": camera.K.tolist(), "dist": camera.dist.tolist(), "width": int(camera.width),
            "height": int(camera.height), "rvec": camera.rvec.tolist(), "tvec": camera.tvec.tolist(),
            "lens": camera.lens}
