"""One versioned, language-neutral wire format for every message: JSON.

Envelope: ``{"type": "<MessageName>", "v": 1, ...fields}``. Robots travel as a
list of ``{"id", "x", "y", "heading"}`` with ``heading`` null when unknown.
``decode`` validates every field and raises ``MessageError`` naming it, and
nothing else, whatever the bytes: a message is at most ``MAX_MESSAGE_BYTES``,
nested at most ``MAX_DEPTH`` deep, its numbers finite, its integers within
``MAX_INT`` (sequence numbers, stamps and ids survive a round trip through a
double), its strings at most ``MAX_STR`` characters and its lists bounded.
"""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np

from .errors import MessageError
from .messages import (
    LIGHT_STATES,
    LINK_STATES,
    SCHEMA_VERSION,
    ArenaState,
    EStop,
    Heartbeat,
    LightCommand,
    LightObs,
    LightOutput,
    LightStatus,
    PartState,
)

MESSAGE_TYPES = {c.__name__: c for c in (ArenaState, LightCommand, LightOutput, LightStatus, Heartbeat, EStop)}

MAX_MESSAGE_BYTES = 4 * 1024 * 1024
MAX_DEPTH = 6
MAX_INT = 2**53
MAX_ID = 2**31 - 1
MAX_STR = 256
MAX_DETAIL = 4096
MAX_ROBOTS = 100_000
MAX_PARTS = 1000


def _num(v: float | None):
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _to_dict(msg) -> dict[str, Any]:
    name = type(msg).__name__
    if name not in MESSAGE_TYPES:
        raise TypeError(f"not a message: {type(msg)!r}")
    d: dict[str, Any] = {"type": name, "v": SCHEMA_VERSION}
    if isinstance(msg, ArenaState):
        d["stamp"] = float(msg.stamp)
        d["seq"] = int(msg.seq)
        hd = msg.robot_heading
        d["robots"] = [
            {"id": int(i), "x": float(p[0]), "y": float(p[1]), "heading": _num(h)}
            for i, p, h in zip(msg.robot_ids.tolist(), msg.robot_xy.tolist(), hd.tolist())
        ]
        d["parts"] = [
            {"id": int(p.id), "shape": p.shape, "x": float(p.x), "y": float(p.y), "theta": float(p.theta),
             "seen": bool(p.seen), "age": float(p.age)}
            for p in msg.parts
        ]
        d["light"] = None if msg.light is None else {
            "x": float(msg.light.x), "y": float(msg.light.y),
            "radius": float(msg.light.radius), "intensity": float(msg.light.intensity),
        }
        d["stale"] = bool(msg.stale)
        return d
    for k, v in msg.__dict__.items():
        if isinstance(v, (bool, str)) or v is None:
            d[k] = v
        elif isinstance(v, (int, np.integer)):
            d[k] = int(v)
        else:
            d[k] = float(v)
    return d


def encode(msg) -> bytes:
    return json.dumps(_to_dict(msg), separators=(",", ":"), allow_nan=False).encode()


class _Reader:
    """Typed field access that names the field on every failure."""

    def __init__(self, d: Any, path: str, msg_type: str):
        if not isinstance(d, dict):
            raise MessageError(path or "<root>", f"expected an object, got {type(d).__name__}", msg_type)
        self.d, self.path, self.t = d, path, msg_type

    def _name(self, key):
        return f"{self.path}.{key}" if self.path else key

    def _err(self, key, text):
        return MessageError(self._name(key), text, self.t)

    def raw(self, key, optional=False):
        if key not in self.d:
            if optional:
                return None
            raise self._err(key, "missing")
        return self.d[key]

    def num(self, key, optional=False, lo=None, hi=None, nullable=False, default=None):
        if optional and key not in self.d:
            return default
        v = self.raw(key)
        if v is None:
            if nullable:
                return None
            raise self._err(key, "must be a number, got null")
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self._err(key, f"must be a number, got {_show(v)}")
        if isinstance(v, int) and abs(v) > MAX_INT:
            raise self._err(key, f"must be a number within +-2^53, got a {len(str(abs(v)))}-digit integer")
        v = float(v)
        if not math.isfinite(v):
            raise self._err(key, "must be finite")
        if lo is not None and v < lo:
            raise self._err(key, f"must be >= {lo}, got {v}")
        if hi is not None and v > hi:
            raise self._err(key, f"must be <= {hi}, got {v}")
        return v

    def int(self, key, lo=None, hi=MAX_INT):
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self._err(key, f"must be an integer, got {_show(v)}")
        if lo is not None and v < lo:
            raise self._err(key, f"must be >= {lo}, got {_show(v)}")
        if hi is not None and v > hi:
            raise self._err(key, f"must be <= {hi}, got {_show(v)}")
        return v

    def bool(self, key, optional=False, default=False):
        if optional and key not in self.d:
            return default
        v = self.raw(key)
        if not isinstance(v, bool):
            raise self._err(key, f"must be true or false, got {_show(v)}")
        return v

    def str(self, key, choices=None, optional=False, default="", max_len=MAX_STR):
        if optional and key not in self.d:
            return default
        v = self.raw(key)
        if not isinstance(v, str):
            raise self._err(key, f"must be a string, got {_show(v)}")
        if len(v) > max_len:
            raise self._err(key, f"must be at most {max_len} characters, got {len(v)}")
        if choices is not None and v not in choices:
            raise self._err(key, f"must be one of {', '.join(choices)}; got {_show(v)}")
        return v

    def list(self, key, max_len):
        v = self.raw(key)
        if not isinstance(v, list):
            raise self._err(key, "must be a list")
        if len(v) > max_len:
            raise self._err(key, f"must hold at most {max_len} entries, got {len(v)}")
        return v


def _show(v) -> str:
    """A short, safe rendering of a bad value for an error line."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**20:
        return f"a {len(str(abs(v)))}-digit integer" if abs(v) < 10**4000 else "a huge integer"
    if isinstance(v, (dict, list)):
        return f"a {type(v).__name__} of {len(v)}"
    try:
        text = json.dumps(v)
    except (ValueError, TypeError, RecursionError):
        text = repr(type(v).__name__)
    return text[:40]


def _depth_ok(d, limit: int) -> bool:
    """True when nesting of lists and objects stays within ``limit`` levels (no recursion)."""
    stack = [(d, 1)]
    while stack:
        v, k = stack.pop()
        if isinstance(v, dict):
            v = v.values()
        elif not isinstance(v, list):
            continue
        if k > limit:
            return False
        stack.extend((x, k + 1) for x in v if isinstance(x, (dict, list)))
    return True


def _decode_state(r: _Reader) -> ArenaState:
    robots = r.list("robots", MAX_ROBOTS)
    n = len(robots)
    ids = np.empty(n, dtype=np.int64)
    xy = np.empty((n, 2))
    hd = np.empty(n)
    for i, rob in enumerate(robots):
        rr = _Reader(rob, f"robots[{i}]", r.t)
        ids[i] = rr.int("id", lo=0, hi=MAX_ID)
        xy[i] = rr.num("x"), rr.num("y")
        h = rr.num("heading", nullable=True)
        hd[i] = np.nan if h is None else h
    if len(np.unique(ids)) != n:
        raise MessageError("robots", "robot ids must be unique", r.t)
    parts = []
    for i, p in enumerate(r.list("parts", MAX_PARTS)):
        pr = _Reader(p, f"parts[{i}]", r.t)
        parts.append(PartState(pr.int("id", lo=0, hi=MAX_ID), pr.str("shape"), pr.num("x"), pr.num("y"),
                               pr.num("theta"), pr.bool("seen", optional=True, default=True),
                               pr.num("age", optional=True, lo=0.0, default=0.0)))
    light_d = r.raw("light")
    light = None
    if light_d is not None:
        lr = _Reader(light_d, "light", r.t)
        light = LightObs(lr.num("x"), lr.num("y"), lr.num("radius", lo=0.0), lr.num("intensity", lo=0.0))
    return ArenaState(r.num("stamp"), r.int("seq", lo=0), ids, xy, hd, tuple(parts), light, r.bool("stale"))


def decode(data: bytes | str, expect: type | None = None):
    """Parse and validate one message. ``expect`` pins the message type.

    Raises
    ------
    MessageError
        for anything that is not a valid message, naming the field; never
        another exception, whatever ``data`` holds.
    """
    if isinstance(data, (bytearray, memoryview)):
        data = bytes(data)
    if not isinstance(data, (bytes, str)):
        raise MessageError("<root>", f"expected bytes or text, got {type(data).__name__}")
    if len(data) > MAX_MESSAGE_BYTES:
        raise MessageError("<root>", f"message of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    try:
        d = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MessageError("<root>", f"not valid JSON ({e})") from None
    except RecursionError:
        raise MessageError("<root>", f"nested deeper than {MAX_DEPTH} levels") from None
    except (ValueError, OverflowError, MemoryError) as e:  # e.g. an integer of more than 4300 digits
        raise MessageError("<root>", f"not a usable JSON document ({str(e)[:80]})") from None
    if not isinstance(d, dict):
        raise MessageError("<root>", "expected a JSON object")
    if not _depth_ok(d, MAX_DEPTH):
        raise MessageError("<root>", f"nested deeper than {MAX_DEPTH} levels")
    t = d.get("type")
    if not isinstance(t, str) or t not in MESSAGE_TYPES:
        raise MessageError("type", f"unknown message type {_show(t)}; known: {', '.join(MESSAGE_TYPES)}")
    if expect is not None and MESSAGE_TYPES[t] is not expect:
        raise MessageError("type", f"expected {expect.__name__}, got {t}")
    r = _Reader(d, "", t)
    v = r.int("v")
    if v != SCHEMA_VERSION:
        raise MessageError("v", f"schema version {v} not supported (this build speaks {SCHEMA_VERSION})", t)
    if t == "ArenaState":
        return _decode_state(r)
    if t == "LightCommand":
        return LightCommand(r.num("stamp"), r.int("seq", lo=0), r.num("x"), r.num("y"),
                            r.num("intensity", lo=0.0, hi=1.0), r.num("radius", lo=0.0),
                            r.str("source", optional=True), r.bool("stale", optional=True))
    if t == "LightOutput":
        return LightOutput(r.num("stamp"), r.int("seq", lo=0), r.num("x"), r.num("y"),
                           r.num("intensity", lo=0.0, hi=1.0), r.num("radius", lo=0.0))
    if t == "LightStatus":
        return LightStatus(r.num("stamp"), r.int("seq", lo=0), r.str("state", LIGHT_STATES),
                           r.num("target_x", nullable=True), r.num("target_y", nullable=True),
                           r.bool("clamped"), r.num("command_age", nullable=True, lo=0.0),
                           r.str("link", LINK_STATES), r.str("backend"), r.str("detail", max_len=MAX_DETAIL))
    if t == "Heartbeat":
        return Heartbeat(r.num("stamp"), r.int("seq", lo=0), r.str("node"))
    return EStop(r.num("stamp"), r.int("seq", lo=0), r.bool("engaged"), r.str("source"))
