"""One versioned, language-neutral wire format for every message: JSON.

Envelope: ``{"type": "<MessageName>", "v": 1, ...fields}``. Robots travel as a
list of ``{"id", "x", "y", "heading"}`` with ``heading`` null when unknown.
``decode`` validates every field and raises ``MessageError`` naming it.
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
    LightStatus,
    PartState,
)

MESSAGE_TYPES = {c.__name__: c for c in (ArenaState, LightCommand, LightStatus, Heartbeat, EStop)}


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
            {"id": int(p.id), "shape": p.shape, "x": float(p.x), "y": float(p.y), "theta": float(p.theta)}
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

    def raw(self, key, optional=False):
        if key not in self.d:
            if optional:
                return None
            raise MessageError(self._name(key), "missing", self.t)
        return self.d[key]

    def num(self, key, optional=False, lo=None, hi=None, nullable=False):
        v = self.raw(key, optional)
        if v is None:
            if optional or nullable:
                return None
            raise MessageError(self._name(key), "must be a number, got null", self.t)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise MessageError(self._name(key), f"must be a number, got {json.dumps(v)[:40]}", self.t)
        v = float(v)
        if not math.isfinite(v):
            raise MessageError(self._name(key), "must be finite", self.t)
        if lo is not None and v < lo:
            raise MessageError(self._name(key), f"must be >= {lo}, got {v}", self.t)
        if hi is not None and v > hi:
            raise MessageError(self._name(key), f"must be <= {hi}, got {v}", self.t)
        return v

    def int(self, key, lo=None):
        v = self.raw(key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise MessageError(self._name(key), f"must be an integer, got {json.dumps(v)[:40]}", self.t)
        if lo is not None and v < lo:
            raise MessageError(self._name(key), f"must be >= {lo}, got {v}", self.t)
        return v

    def bool(self, key):
        v = self.raw(key)
        if not isinstance(v, bool):
            raise MessageError(self._name(key), f"must be true or false, got {json.dumps(v)[:40]}", self.t)
        return v

    def str(self, key, choices=None):
        v = self.raw(key)
        if not isinstance(v, str):
            raise MessageError(self._name(key), f"must be a string, got {json.dumps(v)[:40]}", self.t)
        if choices is not None and v not in choices:
            raise MessageError(self._name(key), f"must be one of {', '.join(choices)}; got '{v}'", self.t)
        return v

    def list(self, key):
        v = self.raw(key)
        if not isinstance(v, list):
            raise MessageError(self._name(key), "must be a list", self.t)
        return v


def _decode_state(r: _Reader) -> ArenaState:
    robots = r.list("robots")
    n = len(robots)
    ids = np.empty(n, dtype=np.int64)
    xy = np.empty((n, 2))
    hd = np.empty(n)
    for i, rob in enumerate(robots):
        rr = _Reader(rob, f"robots[{i}]", r.t)
        ids[i] = rr.int("id", lo=0)
        xy[i] = rr.num("x"), rr.num("y")
        h = rr.num("heading", nullable=True)
        hd[i] = np.nan if h is None else h
    if len(np.unique(ids)) != n:
        raise MessageError("robots", "robot ids must be unique", r.t)
    parts = []
    for i, p in enumerate(r.list("parts")):
        pr = _Reader(p, f"parts[{i}]", r.t)
        parts.append(PartState(pr.int("id", lo=0), pr.str("shape"), pr.num("x"), pr.num("y"), pr.num("theta")))
    light_d = r.raw("light")
    light = None
    if light_d is not None:
        lr = _Reader(light_d, "light", r.t)
        light = LightObs(lr.num("x"), lr.num("y"), lr.num("radius", lo=0.0), lr.num("intensity", lo=0.0))
    return ArenaState(r.num("stamp"), r.int("seq", lo=0), ids, xy, hd, tuple(parts), light, r.bool("stale"))


def decode(data: bytes | str, expect: type | None = None):
    """Parse and validate one message. ``expect`` pins the message type."""
    try:
        d = json.loads(data)
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise MessageError("<root>", f"not valid JSON ({e})") from None
    if not isinstance(d, dict):
        raise MessageError("<root>", "expected a JSON object")
    t = d.get("type")
    if t not in MESSAGE_TYPES:
        raise MessageError("type", f"unknown message type {json.dumps(t)[:40]}; known: {', '.join(MESSAGE_TYPES)}")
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
                            r.num("intensity", lo=0.0, hi=1.0), r.num("radius", lo=0.0))
    if t == "LightStatus":
        return LightStatus(r.num("stamp"), r.int("seq", lo=0), r.str("state", LIGHT_STATES),
                           r.num("target_x", nullable=True), r.num("target_y", nullable=True),
                           r.bool("clamped"), r.num("command_age", nullable=True, lo=0.0),
                           r.str("link", LINK_STATES), r.str("backend"), r.str("detail"))
    if t == "Heartbeat":
        return Heartbeat(r.num("stamp"), r.int("seq", lo=0), r.str("node"))
    return EStop(r.num("stamp"), r.int("seq", lo=0), r.bool("engaged"), r.str("source"))
