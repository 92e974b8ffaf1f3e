"""The console's web server in a child process, fed from the loop's hub.

In the loop's process, every bit of Python the console runs (building a
frame's view, JSON, the web server itself) holds the interpreter lock, and
the tracker, which gives the lock up around each OpenCV call, waits to get it
back: the loop pays for the console's work even on an idle core.
:class:`ServerProcess` has the face of :class:`~deploy.console.server.ConsoleServer`
(``start``, ``stop``, ``url``, ``port``, ``cfg``) and runs that very server in
a child interpreter. What stays in the loop's process is a relay thread that
sleeps in a pipe and, only while a viewer waits for a frame, looks for a new
snapshot every :data:`~deploy.console.server.POLL_S` and sends it (the loop's
publish never wakes it: see :meth:`ServerProcess._relay`): the
snapshot's table-frame data pickled down the pipe, and its image -- the
camera's own JPEG when there is one (decoded in the child at the size it is
shown), else the raw pixels scaled to the width shown straight into shared
memory by ``cv2.resize``, which lets go of the lock (a 1080p frame down a pipe
cost 5 ms of CPU here and 14 ms there). Nothing is encoded or projected in
the loop's process; without a viewer nothing at all is sent.

With ``[console] nice`` above 0 the child runs that much nicer than the
loop and as a batch task, so on a busy machine its work waits for the
loop's. The page says how wide it shows the image and the relay scales to
that (whole halves of ``image_width``).

Controls come back the same way and reach the loop's own
:class:`~deploy.console.hub.ConsoleHub`: the e-stop calls the running
``SafeLight``'s ``estop`` from the relay thread, whatever the loop is doing.
If the child dies the loop runs on without its console; if the loop's process
dies, the child sees its pipe close and exits.
"""
from __future__ import annotations

import collections
import dataclasses
import itertools
import logging
import os
import pickle
import socket
import subprocess
import sys
import threading
import time
from multiprocessing import shared_memory
from multiprocessing.connection import Connection

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.models import CameraModel

from .hub import ConsoleHub, Snapshot
from .server import POLL_S, ConsoleConfig, ConsoleError, check_access

log = logging.getLogger("kbarena.console")

#: Longest wait for the page's control to be answered by the loop's process, s.
CONTROL_TIMEOUT_S = 2.0



class ServerProcess:
    """A :class:`~deploy.console.server.ConsoleServer` in a child process.

    Parameters
    ----------
    hub : ConsoleHub
        The loop's hub: snapshots are read from it, controls go into it.
    cfg, camera, conf
        As for ``ConsoleServer`` (checked here, before the child starts).
    """

    def __init__(self, hub: ConsoleHub, cfg: ArenaConfig, camera: CameraModel, conf: ConsoleConfig):
        check_access(cfg, conf)
        self.hub, self._cfg, self.cam, self.conf = hub, cfg, camera, conf
        self.port: int | None = None
        self.sent = 0               # snapshots sent to the child
        self._proc = None
        self._conn = None
        self._thread: threading.Thread | None = None
        self._closing = threading.Event()
        self._send_lock = threading.Lock()
        self._shm: shared_memory.SharedMemory | None = None

    @property
    def url(self) -> str:
        scheme = "https" if self.conf.tls_cert else "http"
        host = self.conf.host if ":" not in self.conf.host else f"[{self.conf.host}]"
        return f"{scheme}://{host}:{self.port}/"

    @property
    def cfg(self) -> ArenaConfig:
        return self._cfg

    @cfg.setter
    def cfg(self, cfg: ArenaConfig) -> None:
        self._cfg = cfg
        if self._conn is not None:
            self._send(("config", cfg))

    def start(self, timeout: float = 60.0) -> str:
        # A fresh interpreter running this module (never a fork of a process
        # that runs threads, and unlike multiprocessing's spawn it does not
        # import the caller's main script again), on one end of a socket pair.
        mine, theirs = socket.socketpair()
        try:
            self._proc = subprocess.Popen([sys.executable, "-m", __name__, str(theirs.fileno())],
                                          pass_fds=[theirs.fileno()], stdin=subprocess.DEVNULL)
        finally:
            theirs.close()
        self._conn = Connection(mine.detach())
        self._send((self._cfg, self.cam, self.conf, logging.getLogger().getEffectiveLevel()))
        if not self._conn.poll(timeout):
            self._kill()
            raise RuntimeError("the console process did not start listening in time")
        try:
            msg = self._conn.recv()
        except EOFError:
            self._kill()
            raise RuntimeError(f"the console process exited ({self._proc.wait(5)}) before it listened") from None
        if msg[0] == "error":
            self._kill()
            raise ConsoleError(self._cfg.file, msg[1], msg[2])
        self.port = int(msg[1])
        self._thread = threading.Thread(target=self._relay, name="console-relay", daemon=True)
        self._thread.start()
        log.info("console: serving %s (process %s)", self.url, self._proc.pid)
        return self.url

    def stop(self) -> None:
        self._closing.set()
        if self._conn is not None:
            try:
                self._send(("stop",))
            except OSError:
                pass
        if self._thread is not None:
            self._thread.join(5.0)
        if self._proc is not None:
            try:
                self._proc.wait(5.0)
            except subprocess.TimeoutExpired:
                self._kill()
        if self._shm is not None:
            self._shm.close()
            self._shm.unlink()
            self._shm = None

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def _kill(self) -> None:
        if self.alive:
            self._proc.kill()
            self._proc.wait(5.0)

    def _send(self, obj, data=None) -> None:
        with self._send_lock:
            self._conn.send(obj)
            if data is not None:
                self._conn.send_bytes(data)

    # -- the relay thread (loop's process) ----------------------------------------
    def _relay(self) -> None:
        want = False
        last = None
        width = self.conf.image_width
        try:
            while not self._closing.is_set():
                # Asleep in the pipe until the child asks; then looking for a
                # new snapshot every POLL_S until one comes. The loop's publish
                # never wakes this thread: a byte down a pipe from the loop's
                # thread let go of the interpreter lock there and handed it to
                # this thread mid-step -- 13 ms of the loop's thread a publish
                # at the median in `kbarena bench console`, against 0.05 ms so.
                if self._conn.poll(POLL_S if want else 0.25):
                    msg = self._conn.recv()
                    if msg[0] == "want":
                        want = True
                        width = msg[1] or self.conf.image_width
                    elif msg[0] == "control":
                        self._control(*msg[1:])
                if want:
                    version, snap = self.hub.latest()
                    if snap is not None and version != last:
                        self._ship(version, snap, width)
                        last, want = version, False
        except (EOFError, OSError) as e:
            if not self._closing.is_set():
                log.error("console process ended (%s); the loop runs on without its console", e)

    def _control(self, cid: int, action: str, who: str, args: dict) -> None:
        try:
            text, ok = self.hub.control(action, who, **args), True
        except (ValueError, TypeError) as e:
            text, ok = str(e), False
        except Exception as e:  # the console goes on; the page hears what went wrong
            log.exception("console control %s failed", action)
            text, ok = f"{action} failed: {e}", False
        self._send(("answer", cid, ok, text))

    def _ship(self, version: int, snap: Snapshot, width: int) -> None:
        image = None
        # Pixels in hand (the loop's decoded frame) are scaled here, which costs
        # less than the child decoding the camera's JPEG again; a frame that
        # exists only as a JPEG or a render goes as the JPEG, or is drawn here.
        if snap.frame is not None and (isinstance(snap.frame, np.ndarray) or snap.jpeg is None):
            try:
                frame = snap.frame() if callable(snap.frame) else snap.frame
                image = None if frame is None else self._scaled(np.asarray(frame), width)
            except Exception as e:  # a bad frame is skipped, the console goes on
                log.error("console: cannot draw frame %s: %s", snap.seq, e)
        scale = snap.frame_scale if image is None else snap.frame_scale * image[2]
        meta = dataclasses.replace(snap, frame=None, frame_scale=scale, jpeg=None if image is not None else snap.jpeg)
        events = list(self.hub.events)[-50:]
        self._send(("snap", version, pickle.dumps(meta, protocol=pickle.HIGHEST_PROTOCOL),
                    None if image is None else image[:2], events))
        self.sent += 1

    def _scaled(self, frame: np.ndarray, width: int):
        """``frame`` at ``width`` px across (or as it is, if narrower), in shared
        memory: (segment name, shape, scale)."""
        h, w = frame.shape[:2]
        scale = min(1.0, width / w)
        size = (max(1, int(round(w * scale))), max(1, int(round(h * scale))))
        shape = (size[1], size[0], *frame.shape[2:])
        nbytes = int(np.prod(shape)) * frame.dtype.itemsize
        if self._shm is None or self._shm.size < nbytes:
            if self._shm is not None:  # the child holds its own copy of what it was sent
                self._shm.close()
                self._shm.unlink()
            self._shm = shared_memory.SharedMemory(create=True, size=nbytes)
        dst = np.ndarray(shape, frame.dtype, self._shm.buf)
        if scale < 1.0:
            cv2.resize(frame, size, dst=dst, interpolation=cv2.INTER_AREA)
        else:
            np.copyto(dst, frame)
        del dst  # no view may outlive the segment
        return self._shm.name, (shape, frame.dtype.str), size[0] / w


# ------------------------------------------------------------------ the child
class _ChildHub(ConsoleHub):
    """The server's hub in the child: snapshots arrive from the loop's process
    when asked for; controls leave for it and wait for its answer."""

    wakes = True  # no loop in this process: the reader thread wakes the server

    def __init__(self, conn):
        super().__init__()
        self._conn = conn
        self._asked = False
        self._returned = -1
        self._cids = itertools.count(1)
        self._answers: dict[int, tuple[bool, str]] = {}
        self._answered = threading.Condition()
        self._send_lock = threading.Lock()
        self._shm: shared_memory.SharedMemory | None = None

    def _segment(self, name: str) -> shared_memory.SharedMemory:
        if self._shm is None or self._shm.name != name:
            if self._shm is not None:
                self._shm.close()
            self._shm = shared_memory.SharedMemory(name=name)
            # The loop's process owns and unlinks it: this one's tracker must not.
            from multiprocessing import resource_tracker
            resource_tracker.unregister(self._shm._name, "shared_memory")
        return self._shm

    def _send(self, obj) -> None:
        with self._send_lock:
            self._conn.send(obj)

    def latest(self):
        # The server looks only while a viewer is ready for a frame; asking
        # again for the version it was already handed means it wants a newer
        # one: that is when the loop's process is asked, never ahead of time
        # (a frame fetched early would be older than the newest when drawn).
        with self._lock:
            ask = (self._snap is None or self._version == self._returned) and not self._asked
            self._asked = self._asked or ask
            self._returned = self._version
            out = self._version, self._snap
        if ask:
            self._send(("want", self.image_width))
        return out

    def control(self, action: str, who: str, **args) -> str:
        cid = next(self._cids)
        self._send(("control", cid, action, who, args))
        end = time.monotonic() + CONTROL_TIMEOUT_S
        with self._answered:
            while cid not in self._answers:
                left = end - time.monotonic()
                if left <= 0:
                    raise ValueError(f"{action}: the loop did not answer in {CONTROL_TIMEOUT_S:g} s")
                self._answered.wait(left)
            ok, text = self._answers.pop(cid)
        if not ok:
            raise ValueError(text)
        return text

    def read(self, server) -> None:
        """Messages from the loop's process until it says stop or its pipe closes."""
        while True:
            msg = self._conn.recv()
            kind = msg[0]
            if kind == "snap":
                _, version, meta, image, events = msg
                snap = pickle.loads(meta)
                if image is not None:
                    # A copy of our own, taken before the next ask: the loop's
                    # process writes the segment only when asked again.
                    name, (shape, dtype) = image
                    pixels = np.array(np.ndarray(shape, np.dtype(dtype), self._segment(name).buf))
                    snap = dataclasses.replace(snap, frame=pixels)
                self.events = collections.deque(events, maxlen=self.events.maxlen)
                with self._lock:
                    self._snap, self._version, self._asked = snap, version, False
                    listeners = tuple(self._listeners)
                for wake in listeners:
                    wake()
            elif kind == "answer":
                with self._answered:
                    self._answers[msg[1]] = (msg[2], msg[3])
                    self._answered.notify_all()
            elif kind == "config":
                server.cfg = msg[1]
            elif kind == "stop":
                return


def _lower_process_priority(step: int) -> None:
    """Make every thread of this process ``step`` nicer, and batch tasks: the
    scheduler lets them run when the loop's threads are done with their slice
    instead of preempting them each time a viewer's ack wakes them. Threads
    started later inherit both (Linux: niceness and policy are per thread)."""
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]  # numpy's pool started at import
    except OSError:
        tids = [0]
    for tid in tids:
        try:
            os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + step))
        except (AttributeError, OSError):  # not allowed or not POSIX: full priority then
            pass
        try:
            os.sched_setscheduler(tid, os.SCHED_BATCH, os.sched_param(0))
        except (AttributeError, OSError):
            pass


def _child_main(fd: int) -> None:
    import signal

    from .server import ConsoleServer

    conn = Connection(fd)
    cfg, camera, conf, level = conn.recv()
    if conf.nice > 0:  # before the server's threads start: they inherit it
        _lower_process_priority(conf.nice)

    # Ctrl-C is the loop's to handle: it stops the console through the pipe.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    cv2.setNumThreads(1)  # one frame at a time: OpenCV's worker threads would only spin
    logging.basicConfig(level=level or logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    hub = _ChildHub(conn)
    server = ConsoleServer(hub, cfg, camera, conf)
    try:
        server.start()
    except ConsoleError as e:
        conn.send(("error", e.key, e.message))
        return
    except Exception as e:
        conn.send(("error", "console", str(e)))
        return
    conn.send(("ready", server.port))
    try:
        hub.read(server)
    except (EOFError, OSError):
        pass  # the loop's process is gone
    finally:
        server.stop()


if __name__ == "__main__":
    _child_main(int(sys.argv[1]))
