"""Reading a recorded run (``run.mcap``, see :mod:`deploy.recorder`) with
``mcap``'s own reader -- also a file whose writer was killed: its messages
are read up to the last complete chunk.

    run = RunFile("runs/20261216-141500/run.mcap")
    run.metadata["run"]["controller"]
    for topic, t, msg in run.messages(["/arena/state"]):   # decoded messages
        ...
    source = McapFrameSource(run)                           # a frame source for the tracker
"""
from __future__ import annotations

import json
import struct
from pathlib import Path
from typing import Iterable, Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Footer, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, StreamReader
from mcap_protobuf.decoder import DecoderFactory

from arena.codec import decode
from arena.errors import ArenaError
from arena.models import CameraModel
from vision.sources import FrameSource

from . import foxglove_msgs as fm
from .frames import with_jpeg


class RunFileError(ArenaError):
    """A recording that cannot be read at all."""


_TRUNCATION = (McapError, CRCValidationError, struct.error, EOFError, ValueError)


class RunFile:
    """One recorded run. ``complete`` tells whether the file has its footer
    (False after a killed writer); ``truncated`` whether reading stopped at a
    broken tail."""

    def __init__(self, path):
        self.path = Path(path)
        if not self.path.is_file():
            raise RunFileError(f"{self.path}: no such recording")
        self.attachments: dict[str, bytes] = {}
        self.metadata: dict[str, dict] = {}
        self.complete = False
        self.truncated = False
        self._decoders = DecoderFactory()
        # Attachments and metadata come first in the data section; the footer
        # tells whether the writer finished.
        for rec in self._records(stop_at_message=True):
            pass
        with open(self.path, "rb") as fh:
            fh.seek(0, 2)
            size = fh.tell()
            if size >= 8 + 29:
                fh.seek(size - 8)
                self.complete = fh.read(8) == b"\x89MCAP0\r\n"
        if self.complete:
            # Metadata written at the end (what the recorder knows only then,
            # e.g. ``frame_record``) is found through the summary's index.
            try:
                with open(self.path, "rb") as fh:
                    for rec in make_reader(fh).iter_metadata():
                        self.metadata.setdefault(rec.name, {}).update(rec.metadata)
            except _TRUNCATION:
                pass

    def _records(self, stop_at_message: bool = False) -> Iterator:
        try:
            fh = open(self.path, "rb")
        except OSError as e:
            raise RunFileError(f"{self.path}: {e.strerror}") from None
        with fh:
            reader = StreamReader(fh, validate_crcs=True)
            it = reader.records
            while True:
                try:
                    rec = next(it)
                except StopIteration:
                    return
                except _TRUNCATION:
                    # A killed writer leaves a partial record at the end.
                    self.truncated = True
                    return
                if isinstance(rec, Attachment):
                    self.attachments[rec.name] = rec.data
                elif isinstance(rec, Metadata):
                    self.metadata.setdefault(rec.name, {}).update(rec.metadata)
                elif isinstance(rec, Footer):
                    self.complete = True
                elif isinstance(rec, Message) and stop_at_message:
                    return
                yield rec

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[tuple[str, float, object]]:
        """``(topic, log_time_s, decoded)`` in file order: kbarena JSON topics
        decode to :mod:`arena.messages`, protobuf ones to Foxglove messages."""
        want = set(topics) if topics is not None else None
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        decoders = {}
        for rec in self._records():
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None or (want is not None and ch.topic not in want):
                    continue
                dec = decoders.get(ch.id)
                if dec is None:
                    if ch.message_encoding == "json":
                        dec = decode
                    else:
                        dec = self._decoders.decoder_for(ch.message_encoding, schemas.get(ch.schema_id))
                        if dec is None:
                            raise RunFileError(f"{self.path}: no decoder for {ch.topic} ({ch.message_encoding})")
                    decoders[ch.id] = dec
                yield ch.topic, rec.log_time / 1e9, dec(rec.data)

    def extract(self, folder) -> Path | None:
        """Write the recorded config and calibration files into ``folder``
        (the calibrations at their paths relative to the config); returns the
        config's path, or None when the run recorded none."""
        folder = Path(folder)
        if "config.toml" not in self.attachments:
            return None
        from arena.atomic import atomic_write

        for name, data in self.attachments.items():
            if name == "camera_model.json" or Path(name).is_absolute() or ".." in Path(name).parts:
                continue
            (folder / name).parent.mkdir(parents=True, exist_ok=True)
            atomic_write(folder / name, data)
        return folder / "config.toml"

    def camera_model(self) -> CameraModel | None:
        data = self.attachments.get("camera_model.json")
        if data is None:
            return None
        d = json.loads(data)
        return CameraModel(d["K"], d["dist"], d["width"], d["height"], d["rvec"], d["tvec"], d.get("lens"))

    def references(self) -> list:
        """The lamp-off board frames the tracker learnt from."""
        return [fm.decode_image(m) for _, _, m in self.messages(["/camera/reference"])]


class McapFrameSource(FrameSource):
    """The recorded camera frames of a run, with their capture times, through
    the same checks as any frame source."""

    kind = "mcap"

    def __init__(self, run: RunFile | str | Path, topic: str = "/camera/image", **kw):
        self.run = run if isinstance(run, RunFile) else RunFile(run)
        super().__init__(f"mcap:{self.run.path.name}", None, **kw)
        self._it = self.run.messages([topic])
        self._i = 0
        self.fps = None

    def _next(self, timeout):
        for _, _, msg in self._it:
            image = fm.decode_image(msg)
            t = fm.seconds(msg.timestamp)
            i = self._i
            self._i += 1
            jpeg = msg.data if msg.DESCRIPTOR.full_name == "foxglove.CompressedImage" and msg.format == "jpeg" else None
            self._jpeg = bytes(jpeg) if jpeg else None
            return image, t, i
        return None

    def read(self, timeout=None):
        # The recorded JPEG stays on the frame: a recording of the replay
        # writes the same bytes again, without encoding.
        self._jpeg = None
        frame = super().read(timeout)
        if frame is None or not self._jpeg:
            return frame
        return with_jpeg(frame, self._jpeg)
