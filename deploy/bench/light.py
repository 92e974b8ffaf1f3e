"""Light driver figures: dark after the light node itself or its commander is killed or frozen, lit fraction under a flood of invalid commands, serial reconnect time, command -> bytes-out latency per backend.

node_kill_ms, node_stop_ms: for every backend a real light node process
(`kbarena node light`) is lit by a real commanding process over zenoh on
loopback and then itself sent SIGKILL or SIGSTOP; the figure is the worst over
the trials of the time from the signal to the light being dark as seen from
outside the node: the DMX emulator decoding a dark frame on its pty (written
by the node's output guard), the CAN lamp emulator's own command timeout (the
bus is python-can's serial interface over a pair of ptys), the projector
presenter's window read back after its flip (SDL dummy video driver), and the
twin's side of the zenoh link darkening the twin's light.

lit_fraction_under_flood: DMX node, a commander at 50 Hz and a second process
publishing invalid commands at 10 kHz on the same topic; the fraction of a
sampled interval during which the emulated lamp was lit (with the same figure
without the flood beside it).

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

from deploy.lab import free_port

REPO = Path(__file__).resolve().parents[2]


def add_arguments(p):
    p.add_argument("--trials", type=int, default=20, help="kill trials and freeze trials each")
    p.add_argument("--node-trials", type=int, default=20, help="light-node kill and freeze trials per backend")
    p.add_argument("--backends", default="projector,dmx,can,twin", help="backends for the node figures")
    p.add_argument("--flood-hz", type=float, default=10000.0, help="invalid commands per second for the flood")
    p.add_argument("--flood-s", type=float, default=10.0, help="seconds of flood sampled")
    p.add_argument("--timeout-ms", type=float, default=250.0, help="watchdog timeout of the node under test")
    p.add_argument("--hz", type=float, default=50.0, help="command rate of the commanding process")
    p.add_argument("--reconnect-trials", type=int, default=5, help="port vanish/return trials")
    p.add_argument("--latency-samples", type=int, default=200, help="commands per backend for the latency median")


def _log(*a):
    print("bench light:", *a, file=sys.stderr, flush=True)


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
    endpoint = f"tcp/127.0.0.1:{free_port()}"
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
    light.command(LightCommand(time.time(), seq, 0.0, 0.0, 1.0, 0.1))
    time.sleep(0.05)
    for _ in range(samples):
        seq += 1
        x, y = rng.uniform(-0.5, 0.5), rng.uniform(-0.4, 0.4)
        t0 = time.perf_counter()
        light.command(LightCommand(time.time(), seq, float(x), float(y), 1.0, 0.1))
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


_CONFIG_TAIL = """
[light_driver.safety]
max_lamp_rate_deg = 2000.0
max_speed = 5.0
intensity_rate = 1000.0
[light_driver.watchdog]
timeout_ms = {timeout_ms}
[light_driver.node]
guard_timeout_ms = {guard_ms}
"""


class _Rig:
    """One backend under test: the config a node runs with, and how the light looks from outside."""

    clock = staticmethod(time.perf_counter)

    def __init__(self, backend, tmp: Path, timeout_ms: float, guard_ms: float):
        from arena import calibfile
        from arena.models import ProjectorMap

        self.backend = backend
        self.tmp = tmp
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.name = f"bench{backend}{os.getpid()}"
        self.env = dict(os.environ)
        self._closers = []
        calibfile.save(tmp / "lamp.json", _lamp())
        head = f'name = "{self.name}"\n[table]\nwidth = 1.2\nheight = 0.9\n[zenoh]\nlisten = ["{self.endpoint}"]\n' \
               f'[light_driver]\nbackend = "{backend}"\n'
        if backend == "dmx":
            from sim.dmx_emulator import DmxMovingHeadEmulator
            self.emu = DmxMovingHeadEmulator(_lamp(), link_path=str(tmp / f"tty{backend}"), pan_rate_deg_s=5000.0,
                                             tilt_rate_deg_s=5000.0)
            self._closers.append(self.emu.close)
            head += f'[light_driver.dmx]\nport = "{self.emu.path}"\nlamp = "lamp.json"\n'
        elif backend == "can":
            import can
            from light_driver.can_protocol import DEFAULT_DBC
            from sim.can_lamp_emulator import CanLampEmulator
            from sim.null_modem import NullModem
            self.modem = NullModem()
            self.bus = can.Bus(interface="serial", channel=self.modem.paths[1])
            # the lamp's own command timeout is the dead-man that survives the node
            self.emu = CanLampEmulator(self.bus, DEFAULT_DBC, _lamp(), timeout_s=0.25, pan_rate_deg_s=5000.0,
                                       tilt_rate_deg_s=5000.0)
            self._closers += [self.emu.close, self.bus.shutdown, self.modem.close]
            head += f'[light_driver.can]\ninterface = "serial"\nchannel = "{self.modem.paths[0]}"\nlamp = "lamp.json"\n'
        elif backend == "projector":
            calibfile.save(tmp / "projector.json", ProjectorMap.fit_rectangle(1.2, 0.9, 640, 400))
            head += '[light_driver.projector]\nmap = "projector.json"\nfullscreen = false\n'
            self.env["SDL_VIDEODRIVER"] = "dummy"
            self.report = None
        elif backend == "twin":
            from arena.light_config import ZenohConfig
            from arena.topics import Topics
            from deploy.zenoh import open_session
            from sim.twin_lamp import TwinLampLink
            self.sess = open_session(ZenohConfig(connect=(self.endpoint,)))
            self.sink = _Sink()
            self.link = TwinLampLink(self.sess, self.sink, Topics(self.name), timeout_s=0.25)
            self._closers += [self.link.close, self.sess.close]
        (tmp / f"{backend}.toml").write_text(head + _CONFIG_TAIL.format(timeout_ms=timeout_ms, guard_ms=guard_ms))
        self.config = tmp / f"{backend}.toml"
        self._n = 0

    def start_node(self):
        env = self.env
        if self.backend == "projector":
            self._n += 1
            self.report = self.tmp / f"present{self._n}.log"
            env = {**env, "KBARENA_PRESENTER_REPORT": str(self.report)}
        # the node as `kbarena node light` runs it, without loading every other command first
        node = subprocess.Popen([sys.executable, "-m", "deploy.light_node", "node", "--config", str(self.config)],
                                cwd=REPO, stderr=subprocess.PIPE, env=env)
        line = node.stderr.readline()
        if b"light node" not in line:
            raise RuntimeError(f"the {self.backend} light node did not start: {line!r}")
        return node

    def lit(self) -> bool:
        if self.backend in ("dmx", "can"):
            return self.emu.state().lit
        if self.backend == "twin":
            return self.sink.lit
        lines = self.report.read_text().split() if self.report and self.report.exists() else []
        return bool(lines) and int(lines[-1]) > 0

    def dark_since(self, t0: float) -> float | None:
        """Seconds from t0 (this rig's clock) to the first dark output after it, or None."""
        if self.backend in ("dmx", "can"):
            d = self.emu.dark_at
            return None if d is None or self.emu.state().lit else d - t0
        if self.backend == "twin":
            d = self.sink.dark_at
            return None if d is None or self.sink.lit else d - t0
        if not self.report.exists():
            return None
        for line in self.report.read_text().splitlines():
            t, peak = line.split()
            if float(t) >= t0 and int(peak) == 0:
                return float(t) - t0
        return None

    def now(self) -> float:
        return time.monotonic() if self.backend == "projector" else time.perf_counter()

    def close(self):
        for c in self._closers:
            try:
                c()
            except Exception:
                pass


class _Sink:
    """Stands in for the twin's light: what it was told and when it went dark."""

    def __init__(self):
        self.lit = False
        self.dark_at = None

    def set_light_target(self, x, y, intensity=0.0, radius=0.0):
        lit = bool(intensity and intensity > 0)
        if self.lit and not lit:
            self.dark_at = time.perf_counter()
        self.lit = lit


def _commander_proc(endpoint, name, seq0, hz=50.0):
    p = subprocess.Popen([sys.executable, "-m", "deploy.light_node", "commander", "--connect", endpoint,
                          "--arena", name, "--hz", str(hz), "--seq0", str(seq0)],
                         cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    p.stdout.readline()
    return p


def _stop(p):
    if p is None:
        return
    if p.poll() is None:
        try:
            os.kill(p.pid, signal.SIGCONT)
        except OSError:
            pass
        p.kill()
    p.wait()


def _end_node(node):
    """SIGTERM (the node goes safe first), then kill if it does not leave."""
    if node is None:
        return
    if node.poll() is None:
        os.kill(node.pid, signal.SIGCONT)
        node.send_signal(signal.SIGTERM)
    try:
        node.wait(timeout=10)
    except subprocess.TimeoutExpired:
        _stop(node)


def _node_survival(args, tmp: Path) -> tuple[dict, dict]:
    kill, stop = {}, {}
    rng = random.Random(1)
    for backend in [b.strip() for b in args.backends.split(",") if b.strip()]:
        rig = _Rig(backend, tmp, args.timeout_ms, 200.0)
        proc = node = None
        try:
            proc_seq = 1
            ks, ss = [], []
            node = rig.start_node()
            proc = _commander_proc(rig.endpoint, rig.name, proc_seq)
            # frozen: the same node is thawed and lit again between trials
            for i in range(args.node_trials):
                if not _wait(rig.lit, 20.0):
                    raise RuntimeError(f"{backend}: the commander never lit the light")
                time.sleep(0.3 + rng.uniform(0.0, 0.02))
                t0 = rig.now()
                os.kill(node.pid, signal.SIGSTOP)
                if not _wait(lambda: rig.dark_since(t0) is not None, 5.0):
                    raise RuntimeError(f"{backend}: the light stayed on with the light node frozen")
                ss.append(rig.dark_since(t0) * 1000.0)
                os.kill(node.pid, signal.SIGCONT)
                _log(f"{backend} node frozen {i + 1}/{args.node_trials}: {ss[-1]:.1f} ms")
            for i in range(args.node_trials):
                if node is None:
                    node = rig.start_node()
                if not _wait(rig.lit, 20.0):
                    raise RuntimeError(f"{backend}: the commander never lit the light")
                time.sleep(0.3 + rng.uniform(0.0, 0.02))
                t0 = rig.now()
                os.kill(node.pid, signal.SIGKILL)
                node.wait()
                node = None
                if not _wait(lambda: rig.dark_since(t0) is not None, 5.0):
                    raise RuntimeError(f"{backend}: the light stayed on with the light node killed")
                ks.append(rig.dark_since(t0) * 1000.0)
                _log(f"{backend} node killed {i + 1}/{args.node_trials}: {ks[-1]:.1f} ms")
                time.sleep(1.2)  # the killed node's guard lets go of the output
            kill[backend], stop[backend] = round(max(ks), 1), round(max(ss), 1)
        finally:
            _stop(proc)
            _end_node(node)
            rig.close()
    return kill, stop


def _lit_fraction(rig, seconds: float) -> tuple[float, int]:
    """Fraction of samples (every 2 ms) with the lamp lit, and the number of on/off toggles."""
    lit = n = toggles = 0
    prev = None
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        v = rig.lit()
        lit += v
        n += 1
        toggles += prev is not None and v != prev
        prev = v
        time.sleep(0.002)
    return lit / max(n, 1), toggles


def _flood_figures(args, tmp: Path) -> dict:
    rig = _Rig("dmx", tmp / "flood", args.timeout_ms, 200.0) if (tmp / "flood").mkdir() is None else None
    node = proc = flood = None
    try:
        node = rig.start_node()
        proc = _commander_proc(rig.endpoint, rig.name, 1)
        if not _wait(rig.lit, 20.0):
            raise RuntimeError("the commander never lit the lamp")
        quiet, quiet_toggles = _lit_fraction(rig, min(3.0, args.flood_s))
        # two attackers, each at half the rate: one Python publisher does not reach 10 kHz here
        flood = [subprocess.Popen([sys.executable, "-m", "deploy.light_node", "flood", "--connect", rig.endpoint,
                                   "--arena", rig.name, "--hz", str(args.flood_hz / 2),
                                   "--seconds", str(args.flood_s + 2)],
                                  cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL) for _ in range(2)]
        for f in flood:
            f.stdout.readline()
        time.sleep(1.0)
        frac, toggles = _lit_fraction(rig, args.flood_s)
        rate = sum(float(f.stdout.readline() or 0) for f in flood)
        _log(f"flood at {rate:.0f}/s: lit {frac:.4f} ({toggles} toggles); without: {quiet:.4f}")
        return {"lit_fraction_under_flood": round(frac, 4), "flood_toggles": toggles,
                "flood_rate_hz": round(rate), "lit_fraction_no_flood": round(quiet, 4)}
    finally:
        for p in (flood or []) + [proc]:
            _stop(p)
        _end_node(node)
        rig.close()


def run(args) -> dict:
    with tempfile.TemporaryDirectory(prefix="kbarena-bench-light-") as d:
        tmp = Path(d)
        _log("latency: projector, dmx, can")
        latency = {"projector": _latency_projector(args.latency_samples),
                   "dmx": _latency_dmx(args.latency_samples, tmp),
                   "can": _latency_can(args.latency_samples)}
        _log(f"latency {latency}; watchdog with a {args.timeout_ms:.0f} ms timeout, {args.trials} trials each")
        watchdog, reconnect = _node_figures(args, tmp)
        _log("the light node itself killed and frozen, per backend")
        node_kill, node_stop = _node_survival(args, tmp)
        _log("flood of invalid commands")
        flood = _flood_figures(args, tmp)
    return {"node_kill_ms": node_kill, "node_stop_ms": node_stop, **flood,
            "watchdog_ms": watchdog, "reconnect_s": reconnect, "latency_ms": latency,
            "watchdog_timeout_ms": args.timeout_ms, "guard_timeout_ms": 200.0, "trials": args.trials,
            "node_trials": args.node_trials}
