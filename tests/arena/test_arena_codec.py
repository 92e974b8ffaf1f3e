import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from arena.codec import decode, encode
from arena.errors import MessageError
from arena.messages import (ArenaState, EStop, Heartbeat, LightCommand, LightObs, LightStatus, PartState)

fin = st.floats(-1e3, 1e3, allow_nan=False, allow_infinity=False)
pos = st.floats(0, 1e3, allow_nan=False, allow_infinity=False)
seqs = st.integers(0, 2**40)


@st.composite
def states(draw):
    n = draw(st.integers(0, 12))
    ids = draw(st.lists(st.integers(0, 10**6), min_size=n, max_size=n, unique=True))
    xy = [[draw(fin), draw(fin)] for _ in range(n)]
    hd = [draw(st.one_of(st.just(float("nan")), st.floats(-math.pi, math.pi))) for _ in range(n)]
    parts = tuple(PartState(i, draw(st.sampled_from(["square", "T", "C"])), draw(fin), draw(fin), draw(fin))
                  for i in range(draw(st.integers(0, 3))))
    light = draw(st.one_of(st.none(), st.builds(LightObs, fin, fin, pos, pos)))
    return ArenaState(draw(fin), draw(seqs), np.array(ids, dtype=np.int64), np.array(xy).reshape(-1, 2),
                      np.array(hd), parts, light, draw(st.booleans()))


messages = st.one_of(
    states(),
    st.builds(LightCommand, fin, seqs, fin, fin, st.floats(0, 1), pos),
    st.builds(LightStatus, fin, seqs, st.sampled_from(["armed", "safe", "fault", "estop"]),
              st.one_of(st.none(), fin), st.one_of(st.none(), fin), st.booleans(),
              st.one_of(st.none(), pos), st.sampled_from(["up", "down", "reconnecting"]), st.text(max_size=8),
              st.text(max_size=20)),
    st.builds(Heartbeat, fin, seqs, st.text(max_size=10)),
    st.builds(EStop, fin, seqs, st.booleans(), st.text(max_size=10)),
)


@settings(deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(messages)
def test_round_trip(msg):
    back = decode(encode(msg))
    assert type(back) is type(msg)
    assert back == msg


def _state_dict():
    s = ArenaState(1.5, 3, [4], [[0.1, 0.2]], [np.nan], (PartState(0, "square", 0, 0, 0),), None)
    return json.loads(encode(s))


@pytest.mark.parametrize("mutate, field", [
    (lambda d: d.pop("seq"), "seq"),
    (lambda d: d.__setitem__("seq", -1), "seq"),
    (lambda d: d.__setitem__("stamp", "now"), "stamp"),
    (lambda d: d["robots"][0].__setitem__("x", None), "robots[0].x"),
    (lambda d: d["robots"][0].pop("id"), "robots[0].id"),
    (lambda d: d["parts"][0].__setitem__("theta", True), "parts[0].theta"),
    (lambda d: d.__setitem__("light", {"x": 0, "y": 0, "radius": -1, "intensity": 1}), "light.radius"),
    (lambda d: d.__setitem__("stale", "no"), "stale"),
    (lambda d: d.__setitem__("v", 99), "v"),
    (lambda d: d.__setitem__("type", "Bogus"), "type"),
])
def test_bad_state_names_field(mutate, field):
    d = _state_dict()
    mutate(d)
    with pytest.raises(MessageError) as e:
        decode(json.dumps(d))
    assert e.value.field == field
    assert field in str(e.value)


def test_bad_command_fields():
    good = json.loads(encode(LightCommand(0.0, 1, 0.1, 0.2, 0.5, 0.2)))
    for key, val in [("intensity", 1.5), ("x", float("inf")), ("radius", -0.1), ("seq", 1.5)]:
        d = dict(good)
        d[key] = val
        with pytest.raises(MessageError, match=key):
            decode(json.dumps(d).replace("Infinity", "1e999"))


def test_garbage_and_wrong_type():
    with pytest.raises(MessageError, match="JSON"):
        decode(b"\xff\x00")
    with pytest.raises(MessageError, match="expected LightCommand"):
        decode(encode(Heartbeat(0.0, 0, "x")), expect=LightCommand)
    with pytest.raises(MessageError, match="unique"):
        d = _state_dict()
        d["robots"].append(dict(d["robots"][0]))
        decode(json.dumps(d))


def test_nan_never_leaves_encoder():
    cmd = LightCommand(0.0, 1, float("nan"), 0.0, 0.5, 0.2)
    with pytest.raises(ValueError):
        encode(cmd)
