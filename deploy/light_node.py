"""The light node: a thin zenoh shell around ``SafeLight``.

It subscribes to light commands with a one-slot ring ("latest wins": a burst
never queues up stale targets, and a slow loop never blocks the publisher),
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
import json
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

log = logging.getLogger("kbarena.light_node")


def zenoh_config(zc: ZenohConfig) -> zenoh.Config:
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(zc.mode))
    if zc.connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(zc.connect)))
    if zc.listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(zc.listen)))
    conf.insert_json5("scouting/multicast/enabled", json.dumps(bool(zc.multicast_scouting)))
    return conf


def open_session(zc: ZenohConfig, file: str | None = None) -> zenoh.Session:
    if zc.mode == "client" and not zc.connect:
        raise ConfigError(file, "zenoh.connect", "client mode needs at least one endpoint to connect to")
    try:
        return zenoh.open(zenoh_config(zc))
    except zenoh.ZError as e:
        raise ConfigError(file, "zenoh", f"cannot open a zenoh session ({e})") from None


class LightNode:
    def __init__(self, cfg: LightDriverConfig, light, session: zenoh.Session, topics: Topics | None = None):
        self.cfg = cfg
        self.light = light
        self.session = session
        self.topics = topics or Topics(cfg.arena)
        self.bad_messages = 0
        self._cmd_sub = session.declare_subscriber(self.topics.light_cmd, zenoh.handlers.RingChannel(1))
        self._estop_sub = session.declare_subscriber(self.topics.estop, self._on_estop)
        self._status_pub = session.declare_publisher(self.topics.light_status)
        self._hb_pub = session.declare_publisher(self.topics.heartbeat("light"))
        self._hb_seq = 0

    def _on_estop(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), expect=EStop)
        except MessageError as e:
            self.bad_messages += 1
            log.warning("ignored e-stop message: %s", e)
            return
        self.light.on_estop(msg)

    def step(self) -> None:
        sample = self._cmd_sub.try_recv()
        if sample is not None:
            try:
                cmd = decode(sample.payload.to_bytes(), expect=LightCommand)
            except MessageError as e:
                self.bad_messages += 1
                log.warning("ignored light command: %s", e)
            else:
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
            session = session or open_session(cfg.zenoh, cfg.file)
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
    a = p.parse_args(argv)
    sess = open_session(ZenohConfig(mode="peer", connect=tuple(a.connect)))
    pub = sess.declare_publisher(Topics(a.arena).light_cmd)
    seq = a.seq0
    period = 1.0 / a.hz
    print("commander ready", flush=True)
    nxt = time.monotonic()
    while True:
        pub.put(encode(LightCommand(time.time(), seq, a.x, a.y, 1.0, a.radius)))
        seq += 1
        nxt += period
        time.sleep(max(0.0, nxt - time.monotonic()))


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "commander":
        sys.exit(_commander(sys.argv[2:]))
    print("usage: python -m deploy.light_node commander [--connect ENDPOINT] ...; the node itself is "
          "`kbarena node light --config arena.toml`", file=sys.stderr)
    sys.exit(2)
