"""Light driver figures: dead-man time after the commanding process is killed or frozen, serial reconnect time, command -> bytes-out latency per backend.

watchdog_ms: a real light node process (`kbarena node light`, DMX backend) drives
an emulated moving head on a pseudo-terminal; a real commanding process
publishes commands over zenoh on loopback and is sent SIGKILL or SIGSTOP at a
random phase of its command period. The figure is the worst, over the trials,
of the time from the signal to the first dark frame decoded by the emulator.

reconnect_s: the emulated adapter vanishes (pty closed, symlink removed) and
returns on the same path; the worst time from its return to the first lit frame.

latency_ms: in-process, the median time from SafeLight.command() returning to
the bytes being out -- read back by the DMX emulator from the pty, received by
the CAN lamp emulator on a virtual bus, or the projector frame flipped (SDL).
"""
from __future__ import annotations

import os
import random
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p):
    p.add_argument("--trials", type=int, default=20, help="kill trials and freeze trials each")
    p.add_argument("--timeout-ms", type=float, default=250.0, help="watchdog timeout of the node under test")
    p.add_argument("--hz", type=float, default=50.0, help="command rate of the commanding process")
    p.add_argument("--reconnect-trials", type=int, default=5, help="port vanish/return trials")
    p.add_argument("--latency-samples", type=int, default=200, help="commands per backend for the latency median")


def _log(*a):
    print("bench light:", *a, file=sys.stderr, flush=True)


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _lamp():
    from arena.models import LampModel
    return LampModel(np.array([0.0, 0.0, 2.0]))


def _config_text(port_path, listen, timeout_ms, name):
    return f"""
name = "{name}"
[table]
width = 1.2
height = 0.9
[zenoh]
mode = "peer"
listen = ["{listen}"]
[light_driver]
backend = "dmx"
[light_driver.dmx]
port = "{port_path}"
lamp = "lamp.json"
reconnect_s = 0.05
[light_driver.safety]
max_lamp_rate_deg = 2000.0
max_speed = 5.0
intensity_rate = 1000.0
[light_driver.watchdog]
timeout_ms = {timeout_ms}
"""


def _wait(pred, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.001)
    return pred()


def _node_figures(args, tmp: Path) -> tuple[dict, float]:
    from arena import calibfile
    from sim.dmx_emulator import DmxMovingHeadEmulator

    calibfile.save(tmp / "lamp.json", _lamp())
    emu = DmxMovingHeadEmulator(_lamp(), link_path=str(tmp / "ttyDMX"), pan_rate_deg_s=5000.0, tilt_rate_deg_s=5000.0)
    endpoint = f"tcp/127.0.0.1:{_free_port()}"
    name = f"bench{os.getpid()}"
    (tmp / "arena.toml").write_text(_config_text(emu.path, endpoint, args.timeout_ms, name))
    node = subprocess.Popen([sys.executable, "-m", "deploy.cli", "node", "light", "--config", str(tmp / "arena.toml")],
                            cwd=REPO, stderr=subprocess.PIPE)
    node.stderr.readline()
    times = {"kill": [], "stop": []}
    reconnect = []
    period = 1.0 / args.hz

    def commander(seq0):
        p = subprocess.Popen([sys.executable, "-m", "deploy.light_node", "commander", "--connect", endpoint,
                              "--arena", name, "--hz", str(args.hz), "--seq0", str(seq0)],
                             cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
        p.stdout.readline()
        return p

    try:
        seq0 = 1
        rng = random.Random(0)
        for how in ("kill", "stop"):
            for i in range(args.trials):
                proc = commander(seq0)
                seq0 += 100000
                try:
                    if not emu.wait_for(lambda s: s.lit, 10.0):
                        raise RuntimeError("the commanding process never lit the lamp")
                    time.sleep(0.2 + rng.uniform(0.0, period))
                    t0 = time.perf_counter()
                    os.kill(proc.pid, signal.SIGKILL if how == "kill" else signal.SIGSTOP)
                    if not emu.wait_for(lambda s: not s.lit, 5.0):
                        raise RuntimeError("the lamp stayed on after the commanding process stopped")
                    times[how].append((emu.dark_at - t0) * 1000.0)
                finally:
                    proc.kill()
                    proc.wait()
                _log(f"{how} trial {i + 1}/{args.trials}: {times[how][-1]:.1f} ms")
        proc = commander(seq0)
        try:
            for i in range(args.reconnect_trials):
                if not emu.wait_for(lambda s: s.lit, 10.0):
                    raise RuntimeError("commands never lit the lamp")
                emu.vanish()
                time.sleep(0.3)
                t0 = time.perf_counter()
                emu.restore()
                if not _wait(lambda: emu.first_frame_at is not None and emu.state().lit, 10.0):
                    raise RuntimeError("commands did not flow again after the port returned")
                reconnect.append(emu.first_frame_at - t0)
                _log(f"reconnect trial {i + 1}: {reconnect[-1] * 1000:.0f} ms")
        finally:
            proc.kill()
            proc.wait()
    finally:
        node.send_signal(signal.SIGTERM)
        try:
            node.wait(timeout=10)
        except subprocess.TimeoutExpired:
            node.kill()
        emu.close()
    return {k: round(max(v), 1) for k, v in times.items()}, round(max(reconnect), 3)


def _drive_latency(light, emu_ready, samples):
    """Median ms from command() to the backend's bytes being out, for new targets each time."""
    from arena.messages import LightCommand
    rng = np.random.default_rng(1)
    lat = []
    seq = 1
    light.command(LightCommand(0.0, seq, 0.0, 0.0, 1.0, 0.1))
    time.sleep(0.05)
    for _ in range(samples):
        seq += 1
        x, y = rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4)
        t0 = time.perf_counter()
        light.command(LightCommand(0.0, seq, float(x), float(y), 1.0, 0.1))
        t_out = emu_ready(t0)
        if t_out is not None:
            lat.append((t_out - t0) * 1000.0)
        time.sleep(0.003)
    return round(statistics.median(lat), 3) if lat else None


def _latency_dmx(samples, tmp: Path):
    from light_driver import open_light
    from sim.dmx_emulator import DmxMovingHeadEmulator
    from arena.config import config_from_dict
    from arena.light_config import light_driver_config

    emu = DmxMovingHeadEmulator(_lamp(), link_path=str(tmp / "ttyLAT"))
    cfg = light_driver_config(config_from_dict({"light_driver": {
        "backend": "dmx", "dmx": {"port": emu.path},
        "safety": {"max_lamp_rate_deg": 2000.0, "max_speed": 20.0, "intensity_rate": 1000.0}}}))
    light = open_light(cfg, lamp=_lamp())
    try:
        def ready(t0):
            want = bytes(light.driver.universe[:512])
            if _wait(lambda: emu.slots_seen == want and emu.last_frame_time > t0, 1.0):
                return emu.last_frame_time
            return None
        return _drive_latency(light, ready, samples)
    finally:
        light.shutdown()
        emu.close()


def _latency_can(samples):
    import can
    from arena.config import config_from_dict
    from arena.light_config import light_driver_config
    from light_driver import open_light
    from light_driver.can_protocol import DEFAULT_DBC
    from sim.can_lamp_emulator import CanLampEmulator

    ch = f"bench-light-{os.getpid()}"
    bus = can.Bus(interface="virtual", channel=ch)
    emu = CanLampEmulator(bus, DEFAULT_DBC, _lamp())
    cfg = light_driver_config(config_from_dict({"light_driver": {
        "backend": "can", "can": {"interface": "virtual", "channel": ch},
        "safety": {"max_lamp_rate_deg": 2000.0, "max_speed": 20.0, "intensity_rate": 1000.0}}}))
    light = open_light(cfg, lamp=_lamp())
    try:
        def ready(t0):
            pan, tilt = light.driver._cmd[0], light.driver._cmd[1]
            if _wait(lambda: emu.last_frame_time is not None and emu.last_frame_time > t0
                     and abs(emu._st.target_pan - pan) < 0.006 and abs(emu._st.target_tilt - tilt) < 0.006, 1.0):
                return emu.last_frame_time
            return None
        return _drive_latency(light, ready, samples)
    finally:
        light.shutdown()
        emu.close()
        bus.shutdown()


def _latency_projector(samples):
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    from arena.config import config_from_dict
    from arena.light_config import light_driver_config
    from arena.models import ProjectorMap
    from light_driver import open_light

    cfg = light_driver_config(config_from_dict({"light_driver": {
        "backend": "projector", "projector": {"fullscreen": False, "headless": False},
        "safety": {"max_speed": 20.0, "intensity_rate": 1000.0}}}))
    light = open_light(cfg, projector_map=ProjectorMap.fit_rectangle(1.2, 0.9, 1280, 800))
    try:
        def ready(t0):
            w = light.driver.last_write
            return w[1] if w is not None and w[1] > t0 else None
        return _drive_latency(light, ready, samples)
    finally:
        light.shutdown()


def run(args) -> dict:
    with tempfile.TemporaryDirectory(prefix="kbarena-bench-light-") as d:
        tmp = Path(d)
        _log("latency: projector, dmx, can")
        latency = {"projector": _latency_projector(args.latency_samples),
                   "dmx": _latency_dmx(args.latency_samples, tmp),
                   "can": _latency_can(args.latency_samples)}
        _log(f"latency {latency}; watchdog with a {args.timeout_ms:.0f} ms timeout, {args.trials} trials each")
        watchdog, reconnect = _node_figures(args, tmp)
    return {"watchdog_ms": watchdog, "reconnect_s": reconnect, "latency_ms": latency,
            "watchdog_timeout_ms": args.timeout_ms, "trials": args.trials}
