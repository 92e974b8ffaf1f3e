"""SafeLight with a fake clock: arming, dead-man, stale and bad commands, e-stop latch, status."""
import math

import pytest

from arena.errors import ConfigError
from arena.messages import EStop, LightCommand
from light_driver import SafeLight, open_driver, open_light
from light_driver.twin import TwinDriver
from light_testkit import FakeClock, RecordingSink, make_config


_CLOCK = [FakeClock()]


def _light(**light):
    cfg = make_config({"backend": "twin", **light})
    clock = FakeClock()
    _CLOCK[0] = clock
    sink = RecordingSink()
    return open_light(cfg, sink=sink, clock=clock, stamp_clock=clock), sink, clock


def cmd(seq, x=0.1, y=0.0, intensity=1.0, radius=0.1, stamp=None, source="", stale=False, clock=None):
    """A command stamped now by the light's stamp clock (the FakeClock of ``_light``)."""
    return LightCommand(_CLOCK[0].t if stamp is None else stamp, seq, x, y, intensity, radius, source, stale)


def test_fresh_commands_arm_and_silence_goes_safe_after_the_timeout():
    light, sink, clock = _light(watchdog={"timeout_ms": 300})
    assert light.tick() == "safe"
    assert light.command(cmd(1)) == "fresh"
    clock.advance(0.5)
    light.command(cmd(2))
    assert light.state == "armed" and sink.last[2] > 0
    clock.advance(0.299)
    assert light.tick() == "armed"
    clock.advance(0.002)
    assert light.tick() == "safe"
    assert sink.last[2] == 0.0
    st = light.status()
    assert st.state == "safe" and "no fresh command" in st.detail and st.command_age == pytest.approx(0.301)


def test_dropped_delayed_and_duplicated_commands():
    light, sink, clock = _light(watchdog={"timeout_ms": 300})
    light.command(cmd(10))
    # duplicated and delayed copies do not keep it alive
    for i in range(10):
        clock.advance(0.05)
        assert light.command(cmd(10 if i % 2 else 9)) in ("repeat", "old", "restart-pending")
        light.tick()
    assert light.state == "safe" and sink.last[2] == 0.0
    # a gap in the counter (dropped packets) is still fresh
    assert light.command(cmd(15)) == "fresh"
    assert light.state == "armed"


def test_stuck_counter_goes_dark_even_with_moving_targets():
    light, sink, clock = _light()
    light.command(cmd(3))
    for i in range(20):
        clock.advance(0.05)
        light.command(cmd(3, x=0.01 * i))
        light.tick()
    assert light.state == "safe" and sink.last[2] == 0.0
    assert "repeat" in light.status().detail


def test_nan_commands_are_rejected_and_do_not_feed_the_watchdog():
    light, sink, clock = _light()
    light.command(cmd(1))
    clock.advance(0.2)
    assert light.command(cmd(2, x=math.nan)) == "rejected"
    clock.advance(0.15)
    assert light.tick() == "safe"
    assert "rejected" in light.status().detail


def test_intensity_ramps_up_after_re_arm():
    light, sink, clock = _light(safety={"intensity_rate": 2.0})
    light.command(cmd(1))
    assert sink.last[2] == 0.0
    clock.advance(0.1)
    light.command(cmd(2))
    assert sink.last[2] == pytest.approx(0.2)


def test_estop_latches_until_explicit_reset_and_then_needs_a_fresh_command():
    light, sink, clock = _light()
    light.command(cmd(1))
    clock.advance(0.1)
    light.command(cmd(2))
    light.on_estop(EStop(0.0, 1, True, "gui"))
    assert light.state == "estop" and sink.last[2] == 0.0
    for s in range(3, 10):
        clock.advance(0.05)
        light.command(cmd(s))
        assert light.tick() == "estop"
    assert "e-stop engaged by gui" in light.status().detail
    assert light.on_estop(EStop(0.0, 2, False, "gui")) == "refused"  # a reset stamped long ago
    assert light.state == "estop"
    assert light.on_estop(EStop(clock.t, 2, False, "gui")) == "accepted"
    assert light.state == "safe"  # reset alone does not switch the light on
    clock.advance(0.05)
    assert light.command(cmd(9)) == "repeat"
    assert light.state == "safe"
    light.command(cmd(10))
    assert light.state == "armed"


def test_status_reports_clamped_target_link_and_backend():
    light, sink, clock = _light()
    light.command(cmd(1, x=5.0, y=0.0))
    st = light.status()
    assert st.clamped and st.target_x == pytest.approx(0.6) and st.target_y == 0.0
    assert st.link == "up" and st.backend == "twin" and st.seq == 1
    assert light.status().seq == 2


def test_shutdown_goes_safe_first():
    light, sink, clock = _light()
    light.command(cmd(1))
    clock.advance(0.1)
    light.command(cmd(2))
    assert light.status().state == "armed"
    light.shutdown()
    assert sink.last[2] == 0.0
    assert light.state == "safe" and light.status().state == "safe"
    light.shutdown()


def test_unknown_backend_name_is_a_clear_config_error():
    with pytest.raises(ConfigError, match="backend") as e:
        make_config({"backend": "laser"})
    assert "projector, dmx, can, twin" in str(e.value) and "arena.toml" in str(e.value)
    cfg = make_config({"backend": "twin"})
    with pytest.raises(ConfigError, match="known backends: can, dmx, projector, twin"):
        open_driver(cfg, backend="laser")


def test_twin_backend_needs_a_sink():
    with pytest.raises(TypeError, match="set_light_target"):
        TwinDriver(object())


def test_safe_light_accepts_any_backend():
    sink = RecordingSink()
    cfg = make_config({"backend": "twin"})
    light = SafeLight(TwinDriver(sink), cfg.safety, cfg.watchdog, clock=FakeClock())
    assert light.command(cmd(1)) == "fresh"
