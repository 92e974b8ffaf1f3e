"""The light node: a thin zenoh shell around ``SafeLight``.

Light commands are validated as they arrive, before anything is kept: a
message that does not decode, comes from a source not allowed, carries a stamp
outside the freshness window or exceeds its source's rate is counted and
dropped, so a flood of bad messages can never push a valid command out. What
passes is kept in one slot per source ("latest wins": a burst never queues up
stale targets, and a slow loop never blocks the publisher). The node
subscribes to e-stops, ticks the safety filter and watchdog at ``tick_hz`` and
publishes ``LightStatus`` at ``status_hz`` and a heartbeat. The watchdog runs
here, at the actuator end, so it holds when the commanding process dies or
freezes. SIGTERM and normal exit go safe before anything else; the teardown
after that (zenoh, the output guard, leftover threads) runs on a deadline
(``deploy.shutdown.SHUTDOWN_BUDGET_S``), and what overruns it is logged and left behind.

``python -m deploy.light_node commander ...`` is a small command source used
by the tests and the bench to stand in for the controller process.
"""
from __future__ import annotations

import argparse
import atexit
import logging
import signal
import sys
import threading
import time

import zenoh

from arena.codec import decode, encode
from arena.errors import ConfigError, MessageError
from arena.light_config import LightDriverConfig, ZenohConfig
from arena.messages import EStop, Heartbeat, LightCommand, LightOutput
from arena.topics import Topics
from deploy.shutdown import BoundedShutdown
from deploy.zenoh import open_session, zenoh_config  # noqa: F401  (the node's session helpers)

log = logging.getLogger("kbarena.light_node")


MAX_COMMAND_BYTES = 4096
MAX_SOURCES = 64


class CommandInbox:
    """Validation before the ring: ``offer`` takes raw bytes from any thread and
    keeps only decodable, allowed, fresh-stamped commands within their source's
    rate, the latest per source; ``take`` hands them to the loop.

    Parameters
    ----------
    light : SafeLight
        Judges stamps (``stamp_ok``) by its own clock.
    cfg : CommandsConfig
        Allowed sources and the per-source rate (commands per second).
    clock : callable
        Monotonic seconds for the rate limit.
    """

    def __init__(self, light, cfg, clock=time.monotonic):
        self.light = light
        self.cfg = cfg
        self.clock = clock
        self._lock = threading.Lock()
        self._latest: dict[str, LightCommand] = {}
        self._bucket: dict[str, list[float]] = {}  # source -> [tokens, last refill time]
        self.counts = {"accepted": 0, "bad": 0, "unknown-source": 0, "stale-stamp": 0, "rate": 0,
                       "too-many-sources": 0}
        self.last_bad = ""
        self._logged = 0.0

    def _drop(self, why: str, text: str = "") -> str:
        self.counts[why] += 1
        if text:
            self.last_bad = text
        now = self.clock()
        if now - self._logged >= 1.0:  # one line a second, however hard the flood
            self._logged = now
            log.warning("dropping light commands (%s); last: %s", ", ".join(
                f"{k} {v}" for k, v in self.counts.items() if v and k != "accepted"), self.last_bad[:200])
        return why

    def _rate_ok(self, source: str, now: float) -> bool:
        b = self._bucket.get(source)
        rate = self.cfg.max_rate_hz
        burst = max(2.0, rate * 0.1)
        if b is None:
            b = self._bucket[source] = [burst, now]
        b[0] = min(burst, b[0] + (now - b[1]) * rate)
        b[1] = now
        if b[0] < 1.0:
            return False
        b[0] -= 1.0
        return True

    def offer(self, data: bytes) -> str:
        """Judge one raw message; returns ``accepted`` or why it was dropped."""
        if len(data) > MAX_COMMAND_BYTES:
            return self._drop("bad", f"{len(data)} bytes, over the {MAX_COMMAND_BYTES}-byte limit")
        try:
            cmd = decode(data, expect=LightCommand)
        except MessageError as e:
            return self._drop("bad", str(e))
        source = cmd.source
        if self.cfg.sources and source not in self.cfg.sources:
            return self._drop("unknown-source", f"source {source[:40]!r}")
        why = self.light.stamp_ok(cmd.stamp)
        if why is not None:
            return self._drop("stale-stamp", why)
        with self._lock:
            now = self.clock()
            if source not in self._bucket and len(self._bucket) >= MAX_SOURCES:
                # forget sources idle for a second; a lab sets commands.sources so strangers never get here
                for k in [k for k, b in self._bucket.items() if now - b[1] > 1.0]:
                    del self._bucket[k]
                if len(self._bucket) >= MAX_SOURCES:
                    return self._drop("too-many-sources", f"source {source[:40]!r}")
            if not self._rate_ok(source, now):
                return self._drop("rate", f"source {source[:40]!r} over {self.cfg.max_rate_hz:g}/s")
            self._latest[source] = cmd
            self.counts["accepted"] += 1
        return "accepted"

    def take(self) -> list[LightCommand]:
        with self._lock:
            out = list(self._latest.values())
            self._latest.clear()
        return out

    @property
    def dropped(self) -> int:
        return sum(v for k, v in self.counts.items() if k != "accepted")


class RemoteTwinSink:
    """The twin backend's sink when the twin runs in another process: every
    output, and the last one again each tick (``beat``), goes out as
    ``LightOutput``; the twin's side (``sim.twin_lamp``) darkens on silence."""

    def __init__(self, session: zenoh.Session, topics: Topics, max_hz: float = 100.0):
        self._pub = session.declare_publisher(topics.light_output)
        self._last = (0.0, 0.0, 0.0, 0.0)
        self._seq = 0
        self._period = 1.0 / max_hz
        self._next = 0.0

    def _put(self) -> None:
        self._seq += 1
        x, y, i, r = self._last
        self._pub.put(encode(LightOutput(time.time(), self._seq, x, y, i, r)))

    def set_light_target(self, x, y, intensity=0.0, radius=0.0) -> None:
        self._last = (float(x), float(y), float(intensity or 0.0), float(radius or 0.0))
        self._put()
        self._next = time.monotonic() + self._period

    def beat(self, _safe=None) -> None:
        now = time.monotonic()
        if now >= self._next:
            self._next = now + self._period
            self._put()

    def close(self) -> None:
        try:
            self._pub.undeclare()
        except Exception:
            pass


class LightNode:
    def __init__(self, cfg: LightDriverConfig, light, session: zenoh.Session, topics: Topics | None = None,
                 guard=None):
        self.cfg = cfg
        self.light = light
        self.guard = guard
        self.session = session
        self.topics = topics or Topics(cfg.arena)
        self.bad_messages = 0
        self.inbox = CommandInbox(light, cfg.commands)
        self._cmd_sub = session.declare_subscriber(self.topics.light_cmd, self._on_command)
        self._estop_sub = session.declare_subscriber(self.topics.estop, self._on_estop)
        self._status_pub = session.declare_publisher(self.topics.light_status)
        self._hb_pub = session.declare_publisher(self.topics.heartbeat("light"))
        self._hb_seq = 0

    def _on_command(self, sample: zenoh.Sample) -> None:
        try:
            self.inbox.offer(sample.payload.to_bytes())
        except Exception:  # a subscriber callback must never die: the next message still counts
            log.exception("light command handling failed")

    def _on_estop(self, sample: zenoh.Sample) -> None:
        try:
            data = sample.payload.to_bytes()
            msg = decode(data[:MAX_COMMAND_BYTES + 1], expect=EStop)
        except MessageError as e:
            self.bad_messages += 1
            log.warning("ignored e-stop message: %s", e)
            return
        except Exception:
            log.exception("e-stop handling failed")
            return
        self.light.on_estop(msg)

    def step(self) -> None:
        for cmd in self.inbox.take():
            self.light.command(cmd)
        self.light.tick()
        if self.guard is not None:
            self.guard.beat(self.light.driver.guard_safe())

    def run(self, stop: threading.Event) -> None:
        node = self.cfg.node
        tick = 1.0 / node.tick_hz
        status_every = 1.0 / node.status_hz
        hb_every = 1.0 / node.heartbeat_hz
        next_status = next_hb = time.monotonic()
        try:
            while not stop.is_set():
                t0 = time.monotonic()
                try:
                    self.step()
                except Exception:  # one bad step never stops the loop; the watchdog still holds
                    log.exception("light step failed")
                    self.light.driver.go_safe(t0)
                now = time.monotonic()
                if now >= next_status:
                    next_status = now + status_every
                    self._status_pub.put(encode(self.light.status()))
                if now >= next_hb:
                    next_hb = now + hb_every
                    self._hb_seq += 1
                    self._hb_pub.put(encode(Heartbeat(time.time(), self._hb_seq, "light")))
                stop.wait(max(0.0, tick - (time.monotonic() - t0)))
        finally:
            self.light.shutdown()
            try:
                self._status_pub.put(encode(self.light.status()))
            except Exception:
                pass

    def close(self) -> None:
        for ent in (self._cmd_sub, self._estop_sub, self._status_pub, self._hb_pub):
            try:
                ent.undeclare()
            except Exception:
                pass


def run_light_node(cfg: LightDriverConfig, *, stop: threading.Event | None = None, session=None,
                   backend: str | None = None, shutdown: BoundedShutdown | None = None, **driver_kw) -> int:
    """Open the backend and the session, run until ``stop`` or SIGTERM/SIGINT.

    The light goes safe first; the rest of the teardown (zenoh entities and
    session, the output guard, the twin sink) then runs against ``shutdown``'s
    deadline, and what overruns it is logged and left behind. A node process
    ends with ``shutdown.exit(rc)`` so that it is gone within the budget.

    Parameters
    ----------
    shutdown : BoundedShutdown, optional
        The teardown deadline (default: ``deploy.shutdown.SHUTDOWN_BUDGET_S`` from the light going safe).

    Returns
    -------
    int
        0 once stopped.
    """
    from light_driver import open_light

    shutdown = shutdown or BoundedShutdown()
    name = backend or cfg.backend
    own_session = session is None
    twin_sink = None
    if name == "twin" and "sink" not in driver_kw:
        # the twin runs in another process: outputs go out over zenoh, and the
        # twin's side darkens on its own when they stop (sim.twin_lamp)
        session = session or open_session(cfg.zenoh, cfg.file, Topics(cfg.arena))
        twin_sink = RemoteTwinSink(session, Topics(cfg.arena))
        driver_kw["sink"] = twin_sink
    if name == "projector":
        # the window lives in a presenter process that goes black when this one stops
        driver_kw.setdefault("presenter", cfg.node.guard)
    light = open_light(cfg, name, **driver_kw)
    atexit.register(light.shutdown)
    guard = None
    spec = light.driver.guard_spec() if cfg.node.guard else None
    if spec is not None:
        from light_driver.outguard import OutputGuard
        guard = OutputGuard(spec, cfg.node.guard_timeout_ms)
    stop = stop or threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    node = None
    try:
        session = session or open_session(cfg.zenoh, cfg.file, Topics(cfg.arena))
        node = LightNode(cfg, light, session, guard=guard or twin_sink)
        print(f"kbarena light node: backend {light.driver.name}, commands on {node.topics.light_cmd}", file=sys.stderr,
              flush=True)
        node.run(stop)  # ends with the light safe
    finally:
        light.shutdown()  # safe first (again, for a failure before the loop ran)
        shutdown.begin()
        for sig, h in old.items():
            signal.signal(sig, h)

        def close_zenoh():
            if node is not None:
                node.close()
            if twin_sink is not None:
                twin_sink.close()
            if own_session and session is not None:
                session.close()
        # The guard and zenoh do not wait on each other: both run against the one deadline.
        shutdown.start("zenoh session", close_zenoh)
        if guard is not None:
            shutdown.start("output guard", guard.close)
        shutdown.wait()
        log.info("light node stopped (light safe%s)", "; left behind: " + ", ".join(shutdown.abandoned)
                 if shutdown.abandoned else "")
    return 0


# -- a stand-in commanding process -------------------------------------------------


def _commander(argv) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.light_node commander",
                                description="Publish LightCommands at a steady rate (tests and bench).")
    p.add_argument("--connect", action="append", default=[], help="zenoh endpoint to connect to")
    p.add_argument("--arena", default="default", help="arena name (topic prefix)")
    p.add_argument("--hz", type=float, default=50.0, help="commands per second")
    p.add_argument("--x", type=float, default=0.1, help="target x in table metres")
    p.add_argument("--y", type=float, default=0.1, help="target y in table metres")
    p.add_argument("--radius", type=float, default=0.1, help="spot radius in metres")
    p.add_argument("--seq0", type=int, default=1, help="first sequence number")
    p.add_argument("--source", default="controller", help="the name commands carry")
    a = p.parse_args(argv)
    sess = open_session(ZenohConfig(mode="peer", connect=tuple(a.connect)))
    pub = sess.declare_publisher(Topics(a.arena).light_cmd)
    seq = a.seq0
    period = 1.0 / a.hz
    print("commander ready", flush=True)
    nxt = time.monotonic()
    while True:
        pub.put(encode(LightCommand(time.time(), seq, a.x, a.y, 1.0, a.radius, a.source)))
        seq += 1
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))


def flood_payloads(arena: str = "default") -> list[bytes]:
    """Messages on the command topic that must all be refused: garbage, bad JSON,
    wrong types, deep nesting, huge numbers, stamps out of the window, forged
    sources and sequence numbers."""
    import json as _json
    now = time.time()
    good = _json.loads(encode(LightCommand(now, 1, 0.3, 0.3, 1.0, 0.1, "controller")))
    out = [b"", b"\xff\xfe garbage", b"[" * 5000, b'{"type":[]}', b'{"type":"LightCommand","v":1,"x":"left"}',
           b'{"type":"LightCommand","v":1,"stamp":1,"seq":' + b"9" * 400 + b"}", b"null", b"1e999",
           _json.dumps({**good, "intensity": 7}).encode(), _json.dumps({**good, "seq": -1}).encode(),
           _json.dumps({**good, "x": None}).encode(), _json.dumps({**good, "v": 2}).encode(),
           _json.dumps({**good, "type": "EStop"}).encode(), b'{"a":' * 50 + b"1" + b"}" * 50]
    return out


def _flood(argv) -> int:
    p = argparse.ArgumentParser(prog="python -m deploy.light_node flood",
                                description="Publish invalid light commands as fast as asked (the light bench's attacker).")
    p.add_argument("--connect", action="append", default=[], help="zenoh endpoint to connect to")
    p.add_argument("--arena", default="default", help="arena name (topic prefix)")
    p.add_argument("--hz", type=float, default=10000.0, help="messages per second")
    p.add_argument("--seconds", type=float, default=10.0, help="how long; then the achieved rate goes to stdout")
    a = p.parse_args(argv)
    sess = open_session(ZenohConfig(mode="peer", connect=tuple(a.connect)))
    pub = sess.declare_publisher(Topics(a.arena).light_cmd)
    fixed = flood_payloads(a.arena)
    print("flood ready", flush=True)
    n = 0
    t0 = nxt = time.monotonic()
    batch = max(1, int(a.hz / 1000))
    while time.monotonic() - t0 < a.seconds:
        for _ in range(batch):
            k = n % (len(fixed) + 3)
            if k < len(fixed):
                data = fixed[k]
            else:  # valid-looking, but stale, from the future, or a forged leap
                stamp = time.time() + (-3600.0, 30.0, 0.0)[k - len(fixed)]
                seq = 2**62 if k - len(fixed) == 2 else n
                data = encode(LightCommand(stamp, seq, 0.5, 0.4, 1.0, 0.3, "intruder" if seq != 2**62 else "x" * 300))
            pub.put(data)
            n += 1
        nxt += batch / a.hz
        d = nxt - time.monotonic()
        if d > 0:
            time.sleep(d)
    print(f"{n / (time.monotonic() - t0):.0f}", flush=True)
    sess.close()
    return 0


def _node(argv) -> int:
    """What ``kbarena node light --config FILE`` runs, without loading every other command first."""
    p = argparse.ArgumentParser(prog="python -m deploy.light_node node",
                                description="Run the light node from an arena config (as `kbarena node light`).")
    p.add_argument("--config", required=True, help="arena config (TOML) with a [light_driver] section")
    a = p.parse_args(argv)
    from arena.config import load_config
    from arena.light_config import light_driver_config
    shutdown = BoundedShutdown()
    return shutdown.main(lambda: run_light_node(light_driver_config(load_config(a.config)), shutdown=shutdown))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "node":
        sys.exit(_node(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "commander":
        sys.exit(_commander(sys.argv[2:]))
    if len(sys.argv) > 1 and sys.argv[1] == "flood":
        sys.exit(_flood(sys.argv[2:]))
    print("usage: python -m deploy.light_node commander [--connect ENDPOINT] ...; the node itself is "
          "`kbarena node light --config arena.toml`", file=sys.stderr)
    sys.exit(2)
