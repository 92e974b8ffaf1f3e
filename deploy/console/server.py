"""The console's web server: one page, a WebSocket per viewer, on its own thread.

Frames go to a viewer only when it has drawn the previous one (it answers each
frame with an ``ack``), and always the newest: a slow phone on Wi-Fi sees fewer
frames, never older ones, and never holds the loop up. Each frame is encoded
once, however many viewers there are, no wider than the widest waiting page
shows it (each ack says how wide; see :func:`shown_width`).

Access: loopback only unless configured. Listening on any other address needs a
token (``[console] token`` or ``token_file``) or TLS with client certificates;
a request without the token is refused with 401. Every control action is
logged with the operator's name and address.
"""
from __future__ import annotations

import asyncio
import concurrent.futures
import hmac
import ipaddress
import json
import logging
import math
import os
import ssl
import threading
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
from aiohttp import WSMsgType, web

from arena.config import ArenaConfig
from arena.errors import ConfigError
from arena.models import CameraModel

from .calibration import calibration_files
from .hub import ACTIONS, ConsoleHub, Snapshot
from .views import decode_reduced, encode_frame, pixel_to_table, snapshot_view

log = logging.getLogger("kbarena.console")

COOKIE = "kbarena_console"


class ConsoleError(ConfigError):
    """The console cannot serve as configured."""
MAX_MESSAGE = 16 * 1024


@dataclass(frozen=True)
class ConsoleConfig:
    """The ``[console]`` section.

    host : address to listen on (``127.0.0.1``; anything else needs ``token`` or TLS client certs)
    port : TCP port (0 picks a free one)
    token : a shared secret every request must carry; ``token_file`` reads it from a file
    fps : most frames per second sent to a viewer
    image_width : width in pixels of the image sent (the camera frame is scaled down to it)
    jpeg_quality : 1-100
    tls_cert, tls_key : serve HTTPS; with ``tls_client_ca`` a client certificate signed by it is required
    process : serve from a child process (:mod:`deploy.console.process`, the default), so the console's
        own Python work never holds the loop's interpreter lock; false serves from a thread of the loop's
        process (no child to start)
    nice : niceness the child process adds to its own, as a batch task (Linux), when above 0: on a busy
        machine the loop's CPU comes first and the page's frame later (0, the default, leaves it alone)
    """
    host: str = "127.0.0.1"
    port: int = 8470
    token: str | None = None
    fps: float = 10.0
    image_width: int = 960
    jpeg_quality: int = 80
    tls_cert: str | None = None
    tls_key: str | None = None
    tls_client_ca: str | None = None
    process: bool = True
    nice: int = 0

    @classmethod
    def from_config(cls, cfg: ArenaConfig, **overrides) -> "ConsoleConfig":
        s = cfg.section("console")
        base = Path(cfg.file).parent if cfg.file else Path(".")

        def path(key):
            v = s.str(key, None)
            return None if v is None else str((base / v) if not Path(v).is_absolute() else Path(v))

        token = s.str("token", None)
        token_file = path("token_file")
        if token_file:
            try:
                token = Path(token_file).read_text(encoding="utf-8").strip()
            except (OSError, UnicodeDecodeError) as e:
                raise ConfigError(cfg.file, "console.token_file", f"cannot read {token_file}: {e}") from None
            if not token:
                raise ConfigError(cfg.file, "console.token_file", f"{token_file} is empty")
        c = cls(host=s.str("host", cls.host), port=s.int("port", cls.port, min=0, max=65535), token=token,
                fps=s.float("fps", cls.fps, min=0.5, max=120.0),
                image_width=s.int("image_width", cls.image_width, min=160, max=4096),
                jpeg_quality=s.int("jpeg_quality", cls.jpeg_quality, min=1, max=100),
                tls_cert=path("tls_cert"), tls_key=path("tls_key"), tls_client_ca=path("tls_client_ca"),
                process=s.bool("process", cls.process), nice=s.int("nice", cls.nice, min=0, max=19))
        s.finish()
        kw = {k: v for k, v in overrides.items() if v is not None}
        return cls(**{**c.__dict__, **kw})


def _is_loopback(host: str) -> bool:
    if host in ("localhost",):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _static(name: str) -> bytes:
    return resources.files("deploy.console").joinpath("static", name).read_bytes()


_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".svg": "image/svg+xml"}
_STATIC = ("index.html", "calibration.html", "console.js", "calibration.js", "console.css")


#: How often the console looks for a new snapshot while a viewer waits for one, s.
POLL_S = 0.005

#: Niceness added to the console's image threads (scaling and JPEG): on a
#: busy machine the tracker's thread comes first, the viewer's frame later.
IMAGE_NICE = 10


def lower_priority(step: int = IMAGE_NICE) -> None:
    """Make the calling thread ``step`` nicer (Linux: a thread's own niceness).
    Only for threads that spend their time in OpenCV without the interpreter
    lock: a thread that holds the lock must not be starved while others wait."""
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + step))
    except (AttributeError, OSError):  # not Linux, or not allowed: full priority then
        pass


class _Viewer:
    def __init__(self, ws: web.WebSocketResponse, who: str):
        self.ws = ws
        self.who = who
        self.ready = asyncio.Event()
        self.ready.set()
        self.width: int | None = None  # device pixels the page shows the image across, once it says


def shown_width(image_width: int, wanted: int | None) -> int:
    """The width an image is sent at: ``image_width`` halved while the half is
    still at least as wide as the page shows it (``wanted``), so a small
    window or a phone gets a smaller image, scaled by whole powers of two
    (OpenCV's and libjpeg's fast paths), never more than ``image_width``.

    Parameters
    ----------
    image_width : int
        ``[console] image_width``, px.
    wanted : int or None
        The widest any waiting viewer shows it, device px (None: not said).
    """
    w = int(image_width)
    if wanted is None:
        return w
    while w % 2 == 0 and w // 2 >= max(int(wanted), 80):
        w //= 2
    return w


def check_access(cfg: ArenaConfig, conf: ConsoleConfig) -> None:
    """Refuse a ``[console]`` that would let strangers on the network steer the light.

    Raises
    ------
    ConfigError
        naming the ``console.*`` key.
    """
    if not _is_loopback(conf.host) and not conf.token and not conf.tls_client_ca:
        raise ConfigError(cfg.file, "console.host",
                          f"listening on {conf.host} (not loopback) needs console.token, console.token_file "
                          "or console.tls_client_ca, so that strangers on the network cannot steer the light")
    if bool(conf.tls_cert) != bool(conf.tls_key):
        raise ConfigError(cfg.file, "console.tls_cert", "tls_cert and tls_key go together")
    if conf.tls_client_ca and not conf.tls_cert:
        raise ConfigError(cfg.file, "console.tls_client_ca", "client certificates need tls_cert and tls_key")


class ConsoleServer:
    """Serve the console for a running loop; :meth:`start` returns once it listens."""

    def __init__(self, hub: ConsoleHub, cfg: ArenaConfig, camera: CameraModel, conf: ConsoleConfig):
        check_access(cfg, conf)
        self.hub, self.cfg, self.cam, self.conf = hub, cfg, camera, conf
        self.port: int | None = None
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self._stop: asyncio.Event | None = None
        self._wake: asyncio.Event | None = None
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="console-encode",
                                                           initializer=lower_priority)
        self._cache: tuple[tuple[int, int], Snapshot, bytes | None, float, dict] | None = None
        self._encode_lock: asyncio.Lock | None = None
        self.viewers: set[_Viewer] = set()
        self.refused = 0

    # -- life ------------------------------------------------------------------

    @property
    def url(self) -> str:
        scheme = "https" if self.conf.tls_cert else "http"
        host = self.conf.host if ":" not in self.conf.host else f"[{self.conf.host}]"
        return f"{scheme}://{host}:{self.port}/"

    def start(self, timeout: float = 10.0) -> str:
        self._thread = threading.Thread(target=self._run, name="console", daemon=True)
        self._thread.start()
        if not self._ready.wait(timeout):
            raise RuntimeError("the console did not start listening in time")
        if self._error is not None:
            raise self._error
        log.info("console: serving %s", self.url)
        return self.url

    def stop(self) -> None:
        if self._loop is not None and self._stop is not None and self._thread and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(5.0)
        self._pool.shutdown(wait=False, cancel_futures=True)

    def _run(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._serve())
        except BaseException as e:  # the arena's loop keeps running without its console
            if self._ready.is_set():
                log.error("console stopped: %s", e)
            self._error = e
            self._ready.set()
        finally:
            loop.close()

    def _ssl(self) -> ssl.SSLContext | None:
        if not self.conf.tls_cert:
            return None
        ctx = ssl.create_default_context(ssl.Purpose.CLIENT_AUTH)
        key = "console.tls_cert"
        try:
            ctx.load_cert_chain(self.conf.tls_cert, self.conf.tls_key)
            if self.conf.tls_client_ca:
                key = "console.tls_client_ca"
                ctx.load_verify_locations(self.conf.tls_client_ca)
                ctx.verify_mode = ssl.CERT_REQUIRED
        except (OSError, ssl.SSLError) as e:
            raise ConsoleError(self.cfg.file, key, f"cannot load: {e}") from None
        return ctx

    async def _serve(self) -> None:
        self._stop = asyncio.Event()
        self._wake = asyncio.Event()
        self._encode_lock = asyncio.Lock()
        app = web.Application(middlewares=[self._auth], client_max_size=MAX_MESSAGE)
        app.router.add_get("/", self._page("index.html"))
        app.router.add_get("/calibration", self._page("calibration.html"))
        app.router.add_get("/static/{name}", self._static)
        app.router.add_get("/api/calibration", self._calibration)
        app.router.add_get("/api/calibration/{index}/report.png", self._calibration_report)
        app.router.add_get("/ws", self._ws)
        if self.hub.wakes:  # a hub outside the loop's thread (the console process's) says when a snapshot came
            loop = asyncio.get_running_loop()
            self.hub.add_listener(lambda: loop.call_soon_threadsafe(self._wake.set))
        runner = web.AppRunner(app, access_log=None)
        await runner.setup()
        site = web.TCPSite(runner, self.conf.host, self.conf.port, ssl_context=self._ssl())
        try:
            await site.start()
        except OSError as e:
            await runner.cleanup()
            raise ConsoleError(self.cfg.file, "console.port",
                               f"cannot listen on {self.conf.host}:{self.conf.port}: {e.strerror or e}; "
                               "choose another with --console-port (0 = any free port)") from None
        self.port = int(site._server.sockets[0].getsockname()[1])
        self._ready.set()
        broadcaster = asyncio.create_task(self._broadcast())
        try:
            await self._stop.wait()
        finally:
            broadcaster.cancel()
            for v in list(self.viewers):
                await v.ws.close()
            await runner.cleanup()

    # -- access ------------------------------------------------------------------

    @web.middleware
    async def _auth(self, request: web.Request, handler):
        token = self.conf.token
        if token:
            given = request.query.get("token") or request.cookies.get(COOKIE) or ""
            auth = request.headers.get("Authorization", "")
            if auth.startswith("Bearer "):
                given = auth[7:]
            if not hmac.compare_digest(given.encode(), token.encode()):
                self.refused += 1
                log.warning("console: refused %s %s from %s (no valid token)", request.method, request.path,
                            request.remote)
                return web.Response(status=401, text="kbarena console: this console needs its token "
                                                     "(open the URL with ?token=...)\n")
        resp = await handler(request)
        if token and request.query.get("token") and isinstance(resp, web.Response):
            resp.set_cookie(COOKIE, token, httponly=True, samesite="Strict", secure=bool(self.conf.tls_cert))
        return resp

    # -- pages -------------------------------------------------------------------

    def _page(self, name: str):
        async def handler(request):
            return web.Response(body=_static(name), content_type="text/html")
        return handler

    async def _static(self, request):
        name = request.match_info["name"]
        if name not in _STATIC:
            raise web.HTTPNotFound()
        return web.Response(body=_static(name), content_type=_TYPES[Path(name).suffix])

    async def _calibration(self, request):
        files = [{k: v for k, v in f.items() if k != "report_path"} for f in calibration_files(self.cfg)]
        return web.json_response({"config": self.cfg.file, "files": files})

    async def _calibration_report(self, request):
        files = calibration_files(self.cfg)
        try:
            f = files[int(request.match_info["index"])]
        except (ValueError, IndexError):
            raise web.HTTPNotFound() from None
        if not f.get("report_path"):
            raise web.HTTPNotFound()
        return web.FileResponse(f["report_path"])

    # -- viewers -------------------------------------------------------------------

    async def _ws(self, request: web.Request):
        # No per-message deflate: JPEG does not shrink, and zlib on every frame
        # cost more CPU than the frame's encoding.
        ws = web.WebSocketResponse(heartbeat=10.0, max_msg_size=MAX_MESSAGE, compress=False)
        await ws.prepare(request)
        viewer = _Viewer(ws, f"viewer@{request.remote}")
        self.viewers.add(viewer)
        await ws.send_str(json.dumps({"type": "hello", "server_wall": time.time(), "arena": self.cfg.name,
                                      "config": self.cfg.file, "fps": self.conf.fps, "actions": list(ACTIONS),
                                      "events": list(self.hub.events)[-50:]}))
        self._wake.set()
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                await self._on_message(viewer, request, msg.data)
        finally:
            self.viewers.discard(viewer)
        return ws

    async def _on_message(self, viewer: _Viewer, request: web.Request, text: str) -> None:
        try:
            m = json.loads(text)
            if not isinstance(m, dict):
                raise ValueError("a message is a JSON object")
        except ValueError as e:
            await viewer.ws.send_str(json.dumps({"type": "answer", "ok": False, "text": f"bad message: {e}"}))
            return
        kind = m.get("type")
        if kind == "ack":
            width = m.get("width")
            if isinstance(width, (int, float)) and not isinstance(width, bool) and math.isfinite(width) and width > 0:
                viewer.width = int(min(width, 16384))
            viewer.ready.set()
            self._wake.set()
            return
        if kind == "ping":
            await viewer.ws.send_str(json.dumps({"type": "pong", "id": m.get("id"), "server_wall": time.time()}))
            return
        if kind != "control":
            await viewer.ws.send_str(json.dumps({"type": "answer", "ok": False, "text": f"unknown type {kind!r}"}))
            return
        name = str(m.get("operator") or "anonymous")[:40]
        who = f"{name}@{request.remote}"
        action = m.get("action")
        try:
            args = self._control_args(action, m)
            text = self.hub.control(action, who, **args)
            ok = True
        except (ValueError, TypeError) as e:
            text, ok = str(e), False
        await viewer.ws.send_str(json.dumps({"type": "answer", "ok": ok, "action": action, "text": text,
                                             "wall": time.time()}))

    def _control_args(self, action, m: dict) -> dict:
        if action == "jog":
            u, v, scale = (float(m[k]) for k in ("u", "v", "scale"))
            if not all(map(math.isfinite, (u, v, scale))) or scale <= 0:
                raise ValueError("jog needs finite u, v and a positive scale")
            x, y = pixel_to_table(self.cam, u, v, scale)
            return {"x": round(x, 4), "y": round(y, 4)}
        if action == "select":
            choice = str(m.get("choice", ""))[:80]
            if not choice:
                raise ValueError("select needs a choice")
            return {"choice": choice}
        if action == "reset":
            return {"confirm": m.get("confirm")}
        return {}

    async def _broadcast(self) -> None:
        """Send the newest snapshot to every viewer that has drawn the last one, at most ``fps`` a second."""
        period = 1.0 / self.conf.fps
        last_sent: dict[_Viewer, int] = {}
        next_t = 0.0
        while True:
            if any(v.ready.is_set() for v in self.viewers) and not self.hub.wakes:
                # Someone waits for a frame: look for a new snapshot every few
                # ms. The loop's publish never wakes this thread itself: a
                # wake-up from the loop's thread hands the interpreter lock
                # over in the middle of its step and costs it milliseconds.
                await asyncio.sleep(POLL_S)
            else:
                await self._wake.wait()  # a viewer's ack or arrival, or a hub that wakes us
            self._wake.clear()
            now = time.monotonic()
            if now < next_t:
                await asyncio.sleep(next_t - now)
            widths = [v.width for v in self.viewers if v.ready.is_set()]
            if widths:  # the console process's hub asks the loop's for a frame this wide
                self.hub.image_width = shown_width(self.conf.image_width, None if None in widths else max(widths))
            width = self.hub.image_width or self.conf.image_width
            version, snap = self.hub.latest()
            if snap is None:
                continue
            due = [v for v in self.viewers if v.ready.is_set() and last_sent.get(v) != version]
            if not due:
                continue
            next_t = time.monotonic() + period
            try:
                jpeg, view = await self._encoded(version, snap, width)
            except Exception as e:  # a bad frame is skipped, the console goes on
                log.error("console: cannot show frame %s: %s", snap.seq, e)
                continue
            view = {**view, "viewers": len(self.viewers), "events": list(self.hub.events)[-8:],
                    "server_wall": time.time()}
            text = json.dumps(view)
            for v in due:
                v.ready.clear()
                last_sent[v] = version
                try:
                    await v.ws.send_str(text)
                    if jpeg is not None:
                        await v.ws.send_bytes(jpeg)
                except (ConnectionError, RuntimeError):
                    self.viewers.discard(v)
            for v in list(last_sent):
                if v not in self.viewers:
                    del last_sent[v]

    async def _encoded(self, version: int, snap, width: int):
        async with self._encode_lock:
            c = self._cache
            if c is not None and c[0] == (version, width) and c[1] is snap:
                return c[2], c[4]
            if c is not None and c[0] == (version, width):
                # The same frame, completed with its own state since: the image is done already.
                jpeg, scale = c[2], c[3]
            else:
                loop = asyncio.get_running_loop()
                jpeg, scale = await loop.run_in_executor(self._pool, self._image, snap, width)
            # The image thread spends its time in OpenCV, which lets go of the
            # interpreter lock; the view is small Python work, done here.
            view = snapshot_view(snap, self.cfg, self.cam, scale)
            view["scale"] = scale
            view["has_image"] = jpeg is not None
            self._cache = ((version, width), snap, jpeg, scale, view)
            return jpeg, view

    def _image(self, snap, width: int | None = None):
        """The JPEG a viewer gets and its scale (image px per camera px); on the image thread.

        The decoded frame is scaled and encoded when the snapshot has it (a
        resize costs less than decoding the camera's JPEG again, even at a
        reduced size); the camera's JPEG is used when it is all there is (the
        console node), sent as it came when it is small enough."""
        width, quality = width or self.conf.image_width, self.conf.jpeg_quality
        if snap.jpeg is not None and not isinstance(snap.frame, np.ndarray):
            full = self.cam.width
            if full <= width:
                return snap.jpeg, 1.0  # the camera's own JPEG is small enough: sent as it came
            img = decode_reduced(snap.jpeg, full, width)
            if img is not None:
                jpeg, scale = encode_frame(img, width, quality)
                return jpeg, scale * img.shape[1] / full
        frame = snap.frame() if callable(snap.frame) else snap.frame
        if frame is not None:
            if snap.jpeg is not None and frame.shape[1] <= width:
                return snap.jpeg, snap.frame_scale
            jpeg, scale = encode_frame(frame, width, quality)
            return jpeg, scale * snap.frame_scale
        return None, min(1.0, width / self.cam.width)
