"""DMX backend over a real pseudo-terminal: bytes on the wire, the emulated moving head,
a port that vanishes and returns, and the writer's own dead-man."""
import os
import select
import time
import tty

import numpy as np
import pytest

from arena.errors import ConfigError
from arena.messages import LightCommand
from light_driver import open_light
from light_driver.dmx_map import ChannelMap
from light_driver.enttec import EnttecParser, enttec_dmx_frame, enttec_params_message
from light_testkit import RecordingSink, lamp_model, make_config
from sim.dmx_emulator import DmxMovingHeadEmulator


def _cfg(port, **dmx):
    return make_config({"backend": "dmx", "dmx": {"port": port, "reconnect_s": 0.05, **dmx},
                        "safety": {"max_lamp_rate_deg": 2000.0, "max_speed": 5.0, "intensity_rate": 100.0},
                        "watchdog": {"timeout_ms": 300}})


def _drive(light, x, y, seq0=1, n=15, dt=0.01, intensity=1.0):
    for i in range(n):
        light.command(LightCommand(time.time(), seq0 + i, x, y, intensity, 0.1))
        light.tick()
        time.sleep(dt)
    return seq0 + n


@pytest.fixture
def emu(tmp_path):
    e = DmxMovingHeadEmulator(lamp_model(), link_path=str(tmp_path / "ttyDMX"), pan_rate_deg_s=2000.0,
                              tilt_rate_deg_s=2000.0)
    yield e
    e.close()


def test_wire_bytes_are_params_then_exact_send_dmx_frames():
    master, slave = os.openpty()
    tty.setraw(master)
    path = os.ttyname(slave)
    cfg = _cfg(path, slots=32, break_us=100.0, mab_us=16.0, fps=20.0)
    light = open_light(cfg, lamp=lamp_model())
    try:
        _drive(light, 0.0, 0.0, n=5)
        light.shutdown()
        data = b""
        while select.select([master], [], [], 0.2)[0]:
            data += os.read(master, 65536)
    finally:
        os.close(master)
        os.close(slave)
    assert data.startswith(enttec_params_message(100.0, 16.0, 20))
    msgs = EnttecParser().feed(data[len(enttec_params_message(100.0, 16.0, 20)):])
    assert msgs and all(m.label == 6 and len(m.payload) == 33 and m.payload[0] == 0 for m in msgs)
    cmap = ChannelMap(cfg.dmx.fixture, 32)
    lit = [m for m in msgs if cmap.decode(m.payload[1:])["dimmer"] > 0]
    assert lit, "the lamp was never switched on"
    pan, tilt = lamp_model().aim(np.array([0.0, 0.0]))
    assert lit[-1].payload[1:] == bytes(cmap.universe(cmap.decode(lit[-1].payload[1:])["pan"], float(tilt), 1.0, True))
    # the last frame written on shutdown is dark with the shutter closed
    last = cmap.decode(msgs[-1].payload[1:])
    assert last["dimmer"] == 0.0 and not last["shutter_open"]
    assert data.endswith(enttec_dmx_frame(bytes(msgs[-1].payload[1:])))


def test_command_moves_the_emulated_head_and_the_twin_light(emu):
    sink = RecordingSink()
    emu.sink = sink
    light = open_light(_cfg(emu.path), lamp=lamp_model())
    try:
        _drive(light, 0.25, -0.1, n=30)
        assert emu.wait_for(lambda s: s.lit and abs(s.pan - s.target_pan) < 1e-6, 2.0)
        time.sleep(0.05)
        x, y, inten, r = emu.spot()
        assert abs(x - 0.25) < 2e-3 and abs(y + 0.1) < 2e-3 and inten == 1.0
        assert sink.last is not None and abs(sink.last[0] - 0.25) < 5e-3
        # silence: the watchdog at the driver blacks the head out
        assert emu.wait_for(lambda s: not s.lit, 2.0)
        assert light.tick() == "safe"
    finally:
        light.shutdown()


def test_port_that_vanishes_and_returns_on_the_same_path(emu):
    light = open_light(_cfg(emu.path), lamp=lamp_model())
    try:
        seq = _drive(light, 0.1, 0.1, n=10)
        assert emu.wait_for(lambda s: s.lit, 2.0)
        emu.vanish()
        deadline = time.monotonic() + 3.0
        while light.driver.link == "up" and time.monotonic() < deadline:
            seq = _drive(light, 0.1, 0.1, seq, n=1)
        assert light.driver.link == "reconnecting"
        st = light.status()
        assert st.state == "fault" and st.link == "reconnecting" and ("lost" in st.detail or "open" in st.detail)
        emu.restore()
        deadline = time.monotonic() + 3.0
        while light.driver.link != "up" and time.monotonic() < deadline:
            seq = _drive(light, -0.1, 0.1, seq, n=1)
        assert light.driver.link == "up" and light.driver.reconnects >= 1
        seq = _drive(light, -0.1, 0.1, seq, n=20)
        assert emu.wait_for(lambda s: s.lit, 2.0)
        time.sleep(0.05)
        x, y, _, _ = emu.spot()
        assert abs(x + 0.1) < 5e-3 and abs(y - 0.1) < 5e-3
    finally:
        light.shutdown()


def test_open_dmx_frames_reach_the_head(tmp_path):
    emu = DmxMovingHeadEmulator(lamp_model(), protocol="open", slots=64, link_path=str(tmp_path / "ttyOPEN"),
                                pan_rate_deg_s=5000.0, tilt_rate_deg_s=5000.0)
    light = open_light(_cfg(emu.path, protocol="open", slots=64), lamp=lamp_model())
    try:
        _drive(light, -0.2, 0.15, n=30)
        assert emu.wait_for(lambda s: s.lit, 2.0)
        assert emu.bad_bytes == 0 and len(emu.slots_seen) == 64
    finally:
        light.shutdown()
        emu.close()


def test_writer_goes_dark_on_its_own_when_the_owning_loop_stalls(emu):
    light = open_light(_cfg(emu.path), lamp=lamp_model())
    try:
        light.driver.output_timeout = 0.15
        _drive(light, 0.0, 0.2, n=10)
        assert emu.wait_for(lambda s: s.lit, 2.0)
        # no tick, no command: only the writer thread is running now
        assert emu.wait_for(lambda s: not s.lit, 2.0)
        assert "stalled" in light.driver.detail
    finally:
        light.shutdown()


def test_bad_channel_map_keys_are_clear_config_errors():
    with pytest.raises(ConfigError, match=r"light_driver\.dmx\.fixture\.zoom.*unknown key"):
        make_config({"backend": "dmx", "dmx": {"fixture": {"zoom": 9}}})
    with pytest.raises(ConfigError, match=r"light_driver\.dmx\.fixture\.tilt.*already used by 'pan'"):
        make_config({"backend": "dmx", "dmx": {"fixture": {"pan": 3, "tilt": 3}}})
    with pytest.raises(ConfigError, match=r"fixture\.fixed\.x"):
        make_config({"backend": "dmx", "dmx": {"fixture": {"fixed": {"x": 1}}}})
    with pytest.raises(ConfigError, match=r"light_driver\.dmx\.protocol.*enttec, open"):
        make_config({"backend": "dmx", "dmx": {"protocol": "artnet"}})
    with pytest.raises(ConfigError, match=r"beyond the 24-slot universe"):
        make_config({"backend": "dmx", "dmx": {"slots": 24, "fixture": {"address": 20}}})


def test_missing_lamp_calibration_is_a_clear_config_error():
    with pytest.raises(ConfigError, match=r"light_driver\.dmx\.lamp"):
        open_light(_cfg("/dev/null"))


def test_command_to_serial_bytes_to_emulated_head_to_the_twin_light(emu):
    from arena.config import config_from_dict
    from sim.world import Twin

    twin = Twin(config_from_dict({"robots": {"count": 0}, "light": {"max_step": 1.0, "intensity": 0.0}}))
    emu.sink = twin
    light = open_light(_cfg(emu.path), lamp=lamp_model())
    try:
        _drive(light, -0.3, 0.2, n=30)
        assert emu.wait_for(lambda s: s.lit and abs(s.pan - s.target_pan) < 1e-6, 2.0)
        time.sleep(0.1)
        st = twin.light.get_state()
        assert abs(st.x + 0.3) < 5e-3 and abs(st.y - 0.2) < 5e-3 and st.intensity == 1.0
        light.shutdown()
        assert emu.wait_for(lambda s: not s.lit, 2.0)
        time.sleep(0.1)
        assert twin.light.get_state().intensity == 0.0
    finally:
        light.shutdown()


def test_twin_backend_moves_the_real_twin_light():
    from arena.config import config_from_dict
    from sim.world import Twin
    from light_testkit import FakeClock

    twin = Twin(config_from_dict({"robots": {"count": 0}, "light": {"max_step": 1.0}}))
    clock = FakeClock()
    light = open_light(make_config({"backend": "twin", "safety": {"intensity_rate": 100.0}}), sink=twin, clock=clock)
    light.command(LightCommand(time.time(), 1, 0.2, -0.1, 0.8, 0.15))
    clock.advance(0.1)
    light.command(LightCommand(time.time(), 2, 0.2, -0.1, 0.8, 0.15))
    st = twin.light.get_state()
    assert (st.x, st.y, st.intensity, st.radius) == pytest.approx((0.2, -0.1, 0.8, 0.15))
    clock.advance(1.0)
    light.tick()
    assert twin.light.get_state().intensity == 0.0


def test_raw_angles_for_calibration_reach_the_head(emu):
    from light_driver import open_driver

    driver = open_driver(_cfg(emu.path), lamp=lamp_model())
    try:
        driver.set_raw(200.0, 100.0, 1.0, True)
        assert emu.wait_for(lambda s: s.lit and abs(s.pan - 200.0) < 0.05 and abs(s.tilt - 100.0) < 0.05, 2.0)
        driver.set_raw(200.0, 100.0, 0.0, False)
        assert emu.wait_for(lambda s: not s.lit, 2.0)
    finally:
        driver.close()
