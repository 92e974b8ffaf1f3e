"""Commands that cannot hijack or replay their way onto the lamp: freshness by the
receiver's clock, per-source sequence numbers with bounded jumps, one source at a
time, conflicting streams, stale-state commands, and e-stop resets."""
import pytest

from arena.messages import EStop, LightCommand
from light_driver import open_light
from light_testkit import FakeClock, RecordingSink, make_config


def _light(**commands):
    clock = FakeClock(1000.0)
    sink = RecordingSink()
    cfg = make_config({"backend": "twin", "watchdog": {"timeout_ms": 300}, "safety": {"intensity_rate": 1000.0},
                       "commands": commands})
    return open_light(cfg, sink=sink, clock=clock, stamp_clock=clock), sink, clock


def cmd(clock, seq, source="controller", stamp=None, stale=False, x=0.1):
    return LightCommand(clock.t if stamp is None else stamp, seq, x, 0.0, 1.0, 0.1, source, stale)


def _run(light, clock, source, seq0, n, period=0.02, **kw):
    verdicts = []
    for i in range(n):
        clock.advance(period)
        verdicts.append(light.command(cmd(clock, seq0 + i, source, **kw)))
        light.tick()
    return verdicts


@pytest.mark.parametrize("offset", [-86400.0, -1.0, 0.5, 3.15e7, -1e300])
def test_stamps_outside_the_window_are_refused_and_counted(offset):
    light, sink, clock = _light(max_age_ms=500, max_lead_ms=100)
    assert light.command(cmd(clock, 1, stamp=clock.t + offset)) == "stale-stamp"
    assert light.state == "safe" and light.counts["stale-stamp"] == 1
    assert light.command(cmd(clock, 2, stamp=clock.t - 0.4)) == "fresh"


def test_a_huge_sequence_number_does_not_make_the_real_controller_old():
    light, sink, clock = _light(max_seq_jump=1000)
    assert _run(light, clock, "controller", 1, 10)[-1] == "fresh"
    # forged under the controller's own name: refused as a leap, the controller carries on
    assert light.command(cmd(clock, 2**62)) == "jump"
    assert _run(light, clock, "controller", 11, 10) == ["fresh"] * 10
    assert light.state == "armed"


def test_another_source_cannot_take_the_light_while_its_owner_is_live():
    light, sink, clock = _light()
    _run(light, clock, "controller", 1, 5)
    assert _run(light, clock, "intruder", 2**62, 3, x=0.5) == ["busy"] * 3
    assert abs(light.output.x - 0.1) < 1e-9
    # once the owner falls silent the light goes safe; a new source must prove itself
    clock.advance(0.5)
    assert light.tick() == "safe"
    assert _run(light, clock, "spare", 1, 3) == ["restart-pending", "restart-pending", "fresh"]
    assert light.owner == "spare"


def test_a_second_publisher_under_the_same_name_darkens_the_light():
    light, sink, clock = _light(conflict_limit=5)
    _run(light, clock, "controller", 1000, 5)
    verdicts = []
    for i in range(12):  # the attacker replays old numbers and leaps, interleaved with the real stream
        clock.advance(0.02)
        verdicts.append(light.command(cmd(clock, 1005 + i)))
        verdicts.append(light.command(cmd(clock, 10 + i if i % 2 else 10**9, x=0.5)))
        light.tick()
    assert "conflict" in verdicts
    assert light.state == "fault" and sink.last[2] == 0.0
    assert "conflicting command streams" in light.status().detail


def test_only_configured_sources_may_command():
    light, sink, clock = _light(sources=["controller"])
    assert light.command(cmd(clock, 1, source="someone")) == "unknown-source"
    assert light.command(cmd(clock, 1, source="controller")) == "fresh"


def test_commands_on_a_stale_state_never_light_and_go_safe_after_the_timeout():
    light, sink, clock = _light(stale_timeout_ms=200)
    _run(light, clock, "controller", 1, 5)
    assert sink.last[2] > 0
    _run(light, clock, "controller", 6, 3, stale=True)
    assert sink.last[2] == 0.0 and light.state == "armed"
    _run(light, clock, "controller", 9, 10, stale=True)
    assert light.state == "safe" and "stale" in light.status().detail
    _run(light, clock, "controller", 19, 2)
    assert light.state == "armed" and sink.last[2] > 0


def test_estop_reset_needs_a_fresh_stamp_an_operator_and_a_new_sequence_number():
    light, sink, clock = _light(operators=["alice"])
    _run(light, clock, "controller", 1, 5)
    assert light.on_estop(EStop(0.0, 7, True, "alice")) == "accepted"  # engaging is always taken
    assert light.state == "estop"
    assert light.on_estop(EStop(0.0, 0, False, "mallory")) == "refused"   # the old replayed reset
    assert light.on_estop(EStop(clock.t, 8, False, "mallory")) == "refused"  # not an operator
    assert light.on_estop(EStop(clock.t, 8, False, "")) == "refused"      # nobody named
    assert light.on_estop(EStop(clock.t - 5, 8, False, "alice")) == "refused"  # stale stamp
    assert light.on_estop(EStop(clock.t, 7, False, "alice")) == "refused"  # seq not above the engage
    assert light.state == "estop"
    assert light.on_estop(EStop(clock.t, 8, False, "alice")) == "accepted"
    assert light.state == "safe"
    assert light.on_estop(EStop(clock.t, 8, False, "alice")) == "refused"  # the same reset again
    assert light.counts["reset-refused"] == 6


def test_the_inbox_keeps_valid_commands_whatever_floods_in_between():
    from arena.codec import encode
    from deploy.light_node import CommandInbox, flood_payloads
    light, sink, clock = _light(max_rate_hz=100)
    inbox = CommandInbox(light, light.cfg, clock=clock)
    bad = flood_payloads()
    taken = []
    for i in range(50):  # 50 Hz of valid commands, 200 invalid ones between each two
        clock.advance(0.02)
        assert inbox.offer(encode(cmd(clock, i + 1))) == "accepted"
        for b in bad * 15:
            assert inbox.offer(b) != "accepted"
        got = inbox.take()
        taken += got
        for c in got:
            light.command(c)
        light.tick()
    assert [c.seq for c in taken] == list(range(1, 51))
    assert light.state == "armed" and inbox.counts["bad"] == 50 * 15 * len(bad)
    # one source over its rate: the excess is dropped before the ring
    verdicts = [inbox.offer(encode(cmd(clock, 100 + k))) for k in range(40)]
    assert verdicts.count("rate") > 0 and inbox.take()[-1].seq < 139
