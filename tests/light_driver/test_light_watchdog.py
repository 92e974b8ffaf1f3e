"""Dead-man watchdog with a fake clock: freshness by sequence number, expiry, restart."""
from light_driver.watchdog import FRESH, OLD, REPEAT, RESTART_PENDING, Watchdog


def test_fresh_commands_hold_it_and_silence_expires_it():
    w = Watchdog(0.3)
    assert not w.holds(0.0) and w.age(0.0) is None
    assert w.offer(1, 0.0) == FRESH
    assert w.holds(0.299) and not w.holds(0.3)
    assert w.age(0.25) == 0.25


def test_repeated_or_older_sequence_does_not_feed_it():
    w = Watchdog(0.3)
    w.offer(5, 0.0)
    assert w.offer(5, 0.1) == REPEAT  # stuck counter
    assert w.offer(4, 0.2) == OLD  # delayed packet
    assert not w.holds(0.31)  # neither refreshed it
    assert w.offer(6, 0.4) == FRESH and w.holds(0.5)


def test_a_restarted_stream_needs_several_increasing_commands_after_expiry():
    w = Watchdog(0.3, restart_confirm=3)
    w.offer(1000, 0.0)
    assert w.offer(1, 0.1) == OLD  # lower numbers never count while it holds
    assert w.offer(1, 1.0) == RESTART_PENDING
    assert w.offer(2, 1.02) == RESTART_PENDING
    assert w.offer(2, 1.03) == RESTART_PENDING  # a repeat restarts the count
    assert w.offer(3, 1.04) == RESTART_PENDING
    assert w.offer(4, 1.05) == FRESH
    assert w.last_seq == 4 and w.holds(1.1)


def test_expire_forgets_the_last_fresh_time_but_not_the_counter():
    w = Watchdog(0.3)
    w.offer(7, 0.0)
    w.expire()
    assert not w.holds(0.01)
    assert w.offer(7, 0.02) == REPEAT
    assert w.offer(8, 0.03) == FRESH
