"""CAN backend on a real python-can bus with the emulated lamp: frames, faults, bus errors."""
import itertools
import time

import can
import pytest

from arena.errors import ConfigError
from arena.messages import LightCommand
from light_driver import open_light
from light_driver.can_protocol import DEFAULT_DBC, LampProtocol
from light_testkit import RecordingSink, lamp_model, make_config
from sim.can_lamp_emulator import CanLampEmulator

_names = itertools.count()


def _channel():
    return f"kbarena-light-test-{time.monotonic_ns()}-{next(_names)}"


def _cfg(channel, interface="virtual", **can_kw):
    return make_config({"backend": "can",
                        "can": {"interface": interface, "channel": channel, "reconnect_s": 0.05,
                                "lamp_timeout_ms": 300, **can_kw},
                        "safety": {"max_lamp_rate_deg": 2000.0, "max_speed": 5.0, "intensity_rate": 100.0},
                        "watchdog": {"timeout_ms": 300}})


def _drive(light, x, y, seq0=1, n=15, dt=0.01):
    for i in range(n):
        light.command(LightCommand(time.time(), seq0 + i, x, y, 1.0, 0.1))
        light.tick()
        time.sleep(dt)
    return seq0 + n


def _until(cond, timeout=3.0, step=None):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if step:
            step()
        if cond():
            return True
        time.sleep(0.01)
    return cond()


@pytest.fixture
def rig():
    ch = _channel()
    lamp_bus = can.Bus(interface="virtual", channel=ch, receive_own_messages=False)
    sink = RecordingSink()
    emu = CanLampEmulator(lamp_bus, DEFAULT_DBC, lamp_model(), pan_rate_deg_s=2000.0, tilt_rate_deg_s=2000.0,
                          timeout_s=0.3, sink=sink)
    light = open_light(_cfg(ch), lamp=lamp_model())
    yield ch, emu, light, sink
    light.shutdown()
    emu.close()
    lamp_bus.shutdown()


def test_command_reaches_the_lamp_and_status_comes_back(rig):
    ch, emu, light, sink = rig
    _drive(light, -0.2, 0.15, n=30)
    assert emu.wait_for(lambda s: s.lit and abs(s.pan - s.target_pan) < 1e-6, 2.0)
    time.sleep(0.05)
    x, y, inten, _ = emu.spot()
    assert abs(x + 0.2) < 2e-3 and abs(y - 0.15) < 2e-3 and inten == 1.0
    assert abs(sink.last[0] + 0.2) < 5e-3
    assert _until(lambda: light.driver.link == "up")
    st = light.driver.lamp_status
    assert st is not None and abs(st["pan_deg"] - emu.state().pan) < 1.0
    assert light.status().state == "armed"
    # silence from the commanding side: dark at the lamp
    assert emu.wait_for(lambda s: not s.lit, 2.0)


def test_raw_angles_for_calibration_reach_the_lamp(rig):
    ch, emu, light, sink = rig
    light.driver.set_raw(250.0, 120.0, 1.0, True)
    assert emu.wait_for(lambda s: s.lit and abs(s.pan - 250.0) < 0.05 and abs(s.tilt - 120.0) < 0.05, 2.0)


def test_bad_checksum_and_stuck_counter_are_refused_by_the_lamp(rig):
    ch, emu, light, sink = rig
    _drive(light, 0.1, 0.1, n=10)
    assert emu.wait_for(lambda s: s.lit, 2.0)
    light.shutdown()  # only the injector talks from now on
    assert emu.wait_for(lambda s: not s.lit, 2.0)
    proto = LampProtocol(node_id=1)
    inj = can.Bus(interface="virtual", channel=ch)
    try:
        good = proto.encode_command(300.0, 150.0, 1.0, True, 5)
        bad = bytearray(good)
        bad[7] ^= 0xFF
        n0 = emu.accepted
        inj.send(can.Message(arbitration_id=proto.cmd_id, data=bytes(bad), is_extended_id=False))
        assert _until(lambda: emu.rejected["checksum"] >= 1)
        assert emu.accepted == n0 and not emu.state().lit
        # a stream that advances lights the lamp; then the counter sticks: repeats are refused
        c = emu._counter
        for k in range(1, 6):
            inj.send(can.Message(arbitration_id=proto.cmd_id, is_extended_id=False,
                                 data=proto.encode_command(300.0, 150.0, 1.0, True, c + k)))
            time.sleep(0.02)
        assert emu.wait_for(lambda s: s.lit, 2.0)
        stuck = proto.encode_command(300.0, 150.0, 1.0, True, c + 5)
        for _ in range(40):
            inj.send(can.Message(arbitration_id=proto.cmd_id, data=stuck, is_extended_id=False))
            time.sleep(0.02)
        assert emu.rejected["counter"] >= 30
        assert emu.wait_for(lambda s: not s.lit, 2.0)
        assert "fault_timeout" in emu.state().faults
    finally:
        inj.shutdown()


def test_status_fault_flags_reach_the_light_status(rig):
    ch, emu, light, sink = rig
    _drive(light, 0.0, 0.1, n=10)
    assert _until(lambda: light.driver.link == "up")
    with emu._lock:
        emu._st.faults.add("fault_overtemp")
    assert _until(lambda: light.driver.fault == "overtemp", step=light.tick)
    st = light.status()
    assert st.state == "fault" and "overtemp" in st.detail


def test_bus_off_error_frame_is_reported_and_recovered_from(rig):
    ch, emu, light, sink = rig
    seq = _drive(light, 0.1, -0.1, n=10)
    assert _until(lambda: light.driver.link == "up")
    inj = can.Bus(interface="virtual", channel=ch)
    try:
        inj.send(can.Message(arbitration_id=0x004, is_error_frame=True, is_extended_id=False, data=bytes(8)))
        assert _until(lambda: light.driver.error_frames >= 1)
        assert "controller" in light.driver.detail
        inj.send(can.Message(arbitration_id=0x040, is_error_frame=True, is_extended_id=False, data=bytes(8)))
        assert _until(lambda: light.driver.bus_offs >= 1)
        saw = []
        state = {"seq": seq}

        def step():
            state["seq"] = _drive(light, 0.1, -0.1, state["seq"], n=1, dt=0.0)
            saw.append(light.driver.link)
        assert _until(lambda: light.driver.link == "up" and "reconnecting" in saw, step=step)
        assert "bus-off" in light.driver.detail or light.driver.detail == "" or "error frames" in light.driver.detail
        assert emu.wait_for(lambda s: s.lit, 2.0)
    finally:
        inj.shutdown()


class _FlakyBus(can.BusABC):
    """A virtual bus whose sends fail for a while: an adapter dropping off and coming back."""
    fail_sends = 0

    def __init__(self, channel, **kw):
        self._inner = can.Bus(interface="virtual", channel=channel)
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        if _FlakyBus.fail_sends > 0:
            _FlakyBus.fail_sends -= 1
            raise can.CanOperationError("transmit buffer full")
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout):
        return self._inner.recv(timeout), False

    def shutdown(self):
        self._inner.shutdown()
        super().shutdown()


def test_failing_sends_reopen_the_bus():
    ch = _channel()
    lamp_bus = can.Bus(interface="virtual", channel=ch)
    emu = CanLampEmulator(lamp_bus, DEFAULT_DBC, lamp_model(), timeout_s=0.3)
    opened = []

    def factory(cfg):
        opened.append(1)
        return _FlakyBus(cfg.channel)

    light = open_light(_cfg(ch), lamp=lamp_model(), bus_factory=factory)
    try:
        seq = _drive(light, 0.0, 0.0, n=5)
        _FlakyBus.fail_sends = 3
        state = {"seq": seq}

        def step():
            state["seq"] = _drive(light, 0.05, 0.0, state["seq"], n=1, dt=0.0)
        assert _until(lambda: len(opened) >= 2 and light.driver.link == "up", step=step)
        assert emu.wait_for(lambda s: s.lit, 2.0)
    finally:
        light.shutdown()
        emu.close()
        lamp_bus.shutdown()


def test_silent_lamp_means_link_down_and_fault(rig):
    ch, emu, light, sink = rig
    _drive(light, 0.0, 0.0, n=5)
    assert _until(lambda: light.driver.link == "up")
    emu.silent = True
    assert _until(lambda: light.driver.link == "down")
    st = light.status()
    assert st.state == "fault" and "no status or heartbeat" in st.detail


def test_unknown_can_interface_is_a_clear_config_error():
    with pytest.raises(ConfigError, match=r"light_driver\.can\.interface.*python-can knows"):
        open_light(_cfg("x", interface="nonesuch"), lamp=lamp_model())


def test_missing_dbc_is_a_clear_config_error(tmp_path):
    with pytest.raises(ConfigError, match=r"no such DBC file"):
        open_light(make_config({"backend": "can", "can": {"interface": "virtual", "dbc": str(tmp_path / "x.dbc")}}),
                   lamp=lamp_model())


def _vcan_available():
    try:
        b = can.Bus(interface="socketcan", channel="vcan0")
    except Exception:
        return False
    b.shutdown()
    return True


@pytest.mark.skipif(not _vcan_available(), reason="no SocketCAN vcan0 on this machine")
def test_socketcan_vcan_round_trip():
    lamp_bus = can.Bus(interface="socketcan", channel="vcan0")
    emu = CanLampEmulator(lamp_bus, DEFAULT_DBC, lamp_model(), pan_rate_deg_s=2000.0, tilt_rate_deg_s=2000.0)
    light = open_light(_cfg("vcan0", interface="socketcan"), lamp=lamp_model())
    try:
        _drive(light, 0.1, 0.1, n=20)
        assert emu.wait_for(lambda s: s.lit, 2.0)
    finally:
        light.shutdown()
        emu.close()
        lamp_bus.shutdown()
