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
freezes. SIGTERM and normal exit go safe before anything else.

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
from arena.messages import EStop, Heartbeat, LightCommand
from arena.topics import Topics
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


class LightNode:
    def __init__(self, cfg: LightDriverConfig, light, session: zenoh.Session, topics: Topics | None = None):
        self.cfg = cfg
        self.light = light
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
                   backend: str | None = None, **driver_kw) -> int:
    """Open the backend and the session, run until ``stop`` or SIGTERM/SIGINT."""
    from light_driver import open_light

    name = backend or cfg.backend
    if name == "twin" and "sink" not in driver_kw:
        raise ConfigError(cfg.file, "light_driver.backend",
                          "the twin backend runs inside the process that owns the twin (kbarena demo); "
                          "a light node drives projector, dmx or can")
    light = open_light(cfg, name, **driver_kw)
    atexit.register(light.shutdown)
    stop = stop or threading.Event()
    old = {}
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGINT):
            old[sig] = signal.signal(sig, lambda *_: stop.set())
    own_session = session is None
    try:
        try:
            session = session or open_session(cfg.zenoh, cfg.file, Topics(cfg.arena))
        except BaseException:
            light.shutdown()
            raise
        node = LightNode(cfg, light, session)
        print(f"kbarena light node: backend {light.driver.name}, commands on {node.topics.light_cmd}", file=sys.stderr,
              flush=True)
        try:
            node.run(stop)
        finally:
            node.close()
            if own_session:
                session.close()
    finally:
        light.shutdown()
        for sig, h in old.items():
            signal.signal(sig, h)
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


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "commander":
        sys.exit(_commander(sys.argv[2:]))
    print("usage: python -m deploy.light_node commander [--connect ENDPOINT] ...; the node itself is "
          "`kbarena node light --config arena.toml`", file=sys.stderr)
    sys.exit(2)
