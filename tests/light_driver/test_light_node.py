"""The light node on real zenoh sessions (loopback, multicast scouting off, unique ports),
with the commanding side a real process that is killed or frozen."""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from arena.codec import decode, encode
from arena.config import load_config
from arena.light_config import ZenohConfig, light_driver_config
from arena.messages import EStop, LightCommand, LightStatus
from arena.topics import Topics
from deploy.light_node import open_session, run_light_node
from light_testkit import lamp_model

from deploy.lab import free_port
from sim.dmx_emulator import DmxMovingHeadEmulator

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


def _write_config(tmp_path, port_path, listen, timeout_ms=300, name="lighttest"):
    from arena import calibfile
    calibfile.save(tmp_path / "lamp.json", lamp_model())
    p = tmp_path / "arena.toml"
    p.write_text(f"""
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
intensity_rate = 100.0
[light_driver.watchdog]
timeout_ms = {timeout_ms}
[light_driver.node]
status_hz = 50
""")
    return p


@pytest.fixture
def node(tmp_path):
    emu = DmxMovingHeadEmulator(lamp_model(), link_path=str(tmp_path / "ttyDMX"), pan_rate_deg_s=3000.0,
                                tilt_rate_deg_s=3000.0)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg = light_driver_config(load_config(_write_config(tmp_path, emu.path, endpoint)))
    stop = threading.Event()
    t = threading.Thread(target=run_light_node, args=(cfg,), kwargs={"stop": stop}, daemon=True)
    t.start()
    yield cfg, emu, endpoint
    stop.set()
    t.join(timeout=5.0)
    emu.close()


def _commander(endpoint, arena, x=0.1, y=0.1, seq0=1):
    return subprocess.Popen([sys.executable, "-m", "deploy.light_node", "commander", "--connect", endpoint,
                             "--arena", arena, "--x", str(x), "--y", str(y), "--seq0", str(seq0)],
                            cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)


def _client(endpoint):
    return open_session(ZenohConfig(mode="peer", connect=(endpoint,)))


@pytest.mark.parametrize("how", ["kill", "freeze"])
def test_commanding_process_killed_or_frozen_leaves_the_lamp_dark(node, how):
    cfg, emu, endpoint = node
    proc = _commander(endpoint, cfg.arena, x=0.2, y=-0.1)
    try:
        assert proc.stdout.readline().strip() == b"commander ready"
        assert emu.wait_for(lambda s: s.lit, 10.0), "commands never lit the lamp"
        time.sleep(0.1)
        x, y, _, _ = emu.spot()
        assert abs(x - 0.2) < 5e-3 and abs(y + 0.1) < 5e-3
        os.kill(proc.pid, signal.SIGKILL if how == "kill" else signal.SIGSTOP)
        assert emu.wait_for(lambda s: not s.lit, 5.0), "the lamp stayed on"
        if how == "freeze":
            # thawed, it carries on with higher sequence numbers: fresh again
            os.kill(proc.pid, signal.SIGCONT)
            assert emu.wait_for(lambda s: s.lit, 5.0)
    finally:
        proc.kill()
        proc.wait()


def test_status_estop_latch_and_bad_messages_over_zenoh(node):
    cfg, emu, endpoint = node
    topics = Topics(cfg.arena)
    sess = _client(endpoint)
    statuses = []
    sub = sess.declare_subscriber(topics.light_status, lambda s: statuses.append(decode(s.payload.to_bytes(), LightStatus)))
    pub = sess.declare_publisher(topics.light_cmd)
    seq = [0]

    def send_for(seconds, x=0.0, y=0.2):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            seq[0] += 1
            pub.put(encode(LightCommand(time.time(), seq[0], x, y, 1.0, 0.1)))
            time.sleep(0.02)
    try:
        send_for(1.0)
        pub.put(b'{"type": "LightCommand", "v": 1, "x": "left"}')  # one bad message never stops the node
        send_for(0.5)
        assert emu.wait_for(lambda s: s.lit, 5.0)
        assert any(s.state == "armed" and s.backend == "dmx" and s.link == "up" for s in statuses)
        sess.put(topics.estop, encode(EStop(time.time(), 1, True, "test")))
        assert emu.wait_for(lambda s: not s.lit, 5.0)
        send_for(0.5)
        assert not emu.state().lit
        assert statuses[-1].state == "estop"
        sess.put(topics.estop, encode(EStop(time.time(), 2, False, "test")))
        send_for(0.5)
        assert emu.wait_for(lambda s: s.lit, 5.0)
        # stop sending: the node's watchdog goes safe and says so
        assert emu.wait_for(lambda s: not s.lit, 5.0)
        time.sleep(0.1)
        assert statuses[-1].state == "safe" and statuses[-1].command_age > 0.3
    finally:
        sub.undeclare()
        sess.close()


def test_node_process_goes_safe_on_sigterm(tmp_path):
    emu = DmxMovingHeadEmulator(lamp_model(), link_path=str(tmp_path / "ttyDMX"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    cfg_path = _write_config(tmp_path, emu.path, endpoint, timeout_ms=5000)
    node = subprocess.Popen([sys.executable, "-m", "deploy.cli", "node", "light", "--config", str(cfg_path)],
                            cwd=REPO, stderr=subprocess.PIPE)
    proc = None
    try:
        assert b"light node" in node.stderr.readline()
        # drain the rest, so a chatty shutdown can never block the node on a full pipe
        log = []
        drain = threading.Thread(target=lambda: log.extend(node.stderr), daemon=True)
        drain.start()
        proc = _commander(endpoint, "lighttest")
        assert emu.wait_for(lambda s: s.lit, 10.0)
        proc.kill()
        node.send_signal(signal.SIGTERM)
        # the 5 s watchdog has not fired: only the SIGTERM path can make it dark this soon
        assert emu.wait_for(lambda s: not s.lit, 3.0)
        assert node.wait(timeout=10) == 0
        drain.join(timeout=10)
        text = b"".join(log).decode(errors="replace")
        assert "light node stopped (light safe" in text, text
        assert "Traceback" not in text, text
    finally:
        for p in (proc, node):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        emu.close()


def test_bad_config_is_a_one_line_error_from_the_node_command(tmp_path):
    p = tmp_path / "a.toml"
    p.write_text('[light_driver]\nbackend = "laser"\n')
    r = subprocess.run([sys.executable, "-m", "deploy.cli", "node", "light", "--config", str(p)], cwd=REPO,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "light_driver.backend" in r.stderr and "laser" in r.stderr
