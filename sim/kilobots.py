"""Kilobot locomotion models: what velocity each robot asks its legs for.

Both models are vectorised over the swarm and keep their per-robot state in
numpy arrays (so a snapshot is a dict copy). The physics carries the commanded
velocity to the robot body through a force-capped joint, so a robot that is
blocked stays blocked.

``direct`` (the learning model of the paper): velocity = (light - robot) per
second, capped at ``max_speed``; with ``light_radius_only`` robots outside the
light radius stand still. Heading follows the direction of travel.

``phototaxis`` (the real robot): a Kilobot moves by pivoting about one of its
legs, so while it turns at rate w its centre moves forward at w * r_pivot,
with r_pivot = max_speed / turn_rate (about 12.7 mm: 45 deg/s gives 1 cm/s).
It has one light sensor, ``sensor_offset`` from the centre at
``sensor_angle_deg`` from the heading. At its own sensing rate (random phase
per robot) it reads the light's profile at the sensor position times the
sensor's angular response (ARGoS kilobot model: 1 - k*dphi/pi, dphi the angle
between the sensor's best direction, ``sensor_facing_deg`` from the heading,
and the bearing of the light; k = ``sensor_directionality``), plus Gaussian
noise, on a 10-bit scale. It runs the relative-threshold rule: keep turning
the same way while the reading holds or improves (tracking the best reading
since the last change); when it falls ``threshold`` (relative) below that best,
pivot the other way. The heading swings about the bearing of the light and
the path is a zigzag towards it; where the light is too faint for the noise,
the robot wanders. (Without the angular response a pivoting robot with a
position-only reading mostly circles in place: its arcs are 13 mm wide.) Each robot's
left and right pivot rates differ by ``motor_variation`` (relative std), as
uncalibrated vibration motors do.

A model is a class built as ``Model(cfg, n, rng)`` whose ``command(t, xy,
light, dt)`` returns the (n, 2) velocities (m/s) the robots at ``xy`` (n, 2)
ask for at time ``t`` (s); it reads the light through ``light.pos`` (the spot
centre, (2,) or one row per robot), ``light.radius`` and
``light.intensity_sq(d2)``, and keeps its state in ``get_state()`` /
``set_state()`` dicts. ``make_model`` picks one by ``robots.model``. With
``batchable = True`` (state rows per robot, ``t``, ``light.pos`` and
``light.radius`` given per robot broadcast) one instance steps many arenas
(sim/batch.py).
"""
from __future__ import annotations

import math

import numpy as np

from arena.config import RobotsConfig

ADC_LEVELS = 1023.0
# bound once: a module global is one lookup, np.subtract two
_subtract, _multiply, _add, _sqrt, _maximum, _divide = (np.subtract, np.multiply, np.add, np.sqrt,
                                                       np.maximum, np.divide)


class DirectModel:
    """Per-robot state: the last velocity each robot moved with (its heading
    is that direction, read on demand rather than every step)."""
    name = "direct"
    # state rows per robot, command() broadcasting over a light and a clock
    # per robot: sim.batch can step many arenas with one model
    batchable = True

    def __init__(self, cfg: RobotsConfig, n: int, rng: np.random.Generator):
        self.cfg = cfg
        self.n = n
        self.heading = rng.uniform(-math.pi, math.pi, n)
        self._buf = None
        self._spare = None
        # read once: the per-step path looks up nothing it can keep
        self._ms = float(cfg.max_speed)
        self._radius_only = bool(cfg.light_radius_only)
        self._watch = self._radius_only or self._ms <= 2e-6

    @property
    def heading(self) -> np.ndarray:
        return np.arctan2(self.dir[:, 1], self.dir[:, 0])

    @heading.setter
    def heading(self, h) -> None:
        h = np.asarray(h, dtype=float)
        self.dir = np.stack([np.cos(h), np.sin(h)], -1)

    def _buffers(self, n: int) -> tuple:
        if self._buf is None or len(self._buf[0]) != n:
            d, sq = np.empty((n, 2)), np.empty((n, 2))
            dist, scale, tmp = np.empty(n), np.empty(n), np.empty(n)
            moving = np.empty(n, dtype=bool)
            self._buf = (d, sq, dist, scale, tmp, moving, scale[:, None], moving[:, None])
            self._spare = None
        return self._buf

    def command(self, t: float, xy: np.ndarray, light, dt: float) -> np.ndarray:
        # In place on buffers kept between steps: at 15 robots the numpy
        # calls, not the arithmetic, are the cost, so every call saved counts.
        # The returned array may be overwritten by the next call.
        buf = self._buf
        if buf is None or len(buf[0]) != len(xy):
            buf = self._buffers(len(xy))
        d, sq, dist, scale, tmp, moving, scale_col, moving_col = buf
        # the velocity goes into a spare array, which becomes the heading
        # directions when every robot moves (no copy); never the live one
        v = self._spare
        if v is None or v is self.dir or v.shape != xy.shape:
            v = self._spare = np.empty(xy.shape)
        ms = self._ms
        _subtract(light.pos, xy, out=d)
        _multiply(d, d, out=sq)
        _add(sq[:, 0], sq[:, 1], out=dist)          # the same sums as einsum("ij,ij->i")
        _sqrt(dist, out=dist)
        # velocity = d / 1 s, capped at max_speed: scale = min(1, ms / max(dist,
        # 1e-12)), which is ms / max(dist, ms) to the bit (x / x is exactly 1)
        # when ms >= 1e-12, in two calls instead of three
        if ms >= 1e-12:
            _maximum(dist, ms, out=tmp)
            _divide(ms, tmp, out=scale)
        else:
            _maximum(dist, 1e-12, out=tmp)
            _divide(ms, tmp, out=tmp)
            np.minimum(1.0, tmp, out=scale)
        if self._radius_only:
            scale[dist > light.radius] = 0.0
        _multiply(d, scale_col, out=v)
        # a robot moves (and turns its heading) when |v| = dist * scale >
        # 1e-6; |v| >= min(dist, max_speed) up to rounding, so when every
        # robot is farther than 2e-6 m and not held still all of them move
        if len(dist) and (self._watch or dist.min() <= 2e-6):
            _multiply(dist, scale, out=tmp)
            np.greater(tmp, 1e-6, out=moving)
            np.copyto(self.dir, v, where=moving_col)
        else:
            self._spare, self.dir = self.dir, v
        return v

    def get_state(self) -> dict:
        return {"dir": self.dir.copy()}

    def set_state(self, st: dict) -> None:
        self.dir = st["dir"].copy()

    def set_heading(self, heading: np.ndarray) -> None:
        self.heading = np.broadcast_to(np.asarray(heading, dtype=float), (self.n,))


class PhototaxisModel:
    """Per-robot state: ``u`` = exp(i*heading) (heading as a unit complex
    number, so turning is a multiplication and sensing needs no per-step
    trigonometry), ``turn``, ``best``, ``next_sense`` and ``rates``."""
    name = "phototaxis"
    batchable = True

    def __init__(self, cfg: RobotsConfig, n: int, rng: np.random.Generator):
        self.cfg = cfg
        self.n = n
        self.rng = rng
        w = math.radians(cfg.turn_rate_deg)
        self.r_pivot = cfg.max_speed / w if w > 0 else 0.0
        spread = np.clip(rng.normal(0.0, 1.0, (n, 2)), -2.5, 2.5) * cfg.motor_variation
        # column 0: left pivot (counter-clockwise), column 1: right pivot
        self.rates = w * np.clip(1.0 + spread, 0.1, None)
        self.heading = rng.uniform(-math.pi, math.pi, n)
        self.turn = np.where(rng.random(n) < 0.5, 1.0, -1.0)   # +1 left, -1 right
        self.best = np.full(n, -1.0)                           # no reading yet
        self.period = 1.0 / cfg.sensing_hz
        self.next_sense = rng.uniform(0.0, self.period, n)
        self.sensor_angle = math.radians(cfg.sensor_angle_deg)
        self.sensor_facing = math.radians(cfg.sensor_facing_deg)
        # sensor position and best direction relative to the heading
        self._sensor_at = cfg.sensor_offset * complex(math.cos(self.sensor_angle), math.sin(self.sensor_angle))
        self._facing = complex(math.cos(self.sensor_facing), math.sin(self.sensor_facing))
        self._table_dt = None
        #: None: the sensor noise of every robot comes from ``rng``; a list of
        #: generators, one per arena when one model steps many (sim.batch):
        #: each arena's robots draw from their own, as a single twin's would
        self.streams = None
        self._reading = None

    @property
    def heading(self) -> np.ndarray:
        return np.arctan2(self.u.imag, self.u.real)

    @heading.setter
    def heading(self, h) -> None:
        h = np.asarray(h, dtype=float)
        self.u = np.cos(h) + 1j * np.sin(h)

    def _pivot_table(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Per robot, complex (n, 2): column 0 the velocity over a step as a
        multiple of u (centre speed along the mid-step direction), column 1
        the turn of the heading over the step. Returned as (mean, half
        difference) of the left and right pivots, so that the value for
        ``turn`` = +1 (left) or -1 (right) is ``mean + turn * half``: two
        arithmetic passes instead of a gather."""
        if self._table_dt != dt:
            w = self.rates * np.array([1.0, -1.0])
            tab = np.stack([self.rates * self.r_pivot * np.exp(0.5j * w * dt), np.exp(1j * w * dt)], -1)
            self._table = (0.5 * (tab[:, 0] + tab[:, 1]), 0.5 * (tab[:, 0] - tab[:, 1]))
            self._table_dt = dt
        return self._table

    def sense(self, xy: np.ndarray, light) -> np.ndarray:
        """One light reading per robot on the 10-bit scale, in [0, 1]."""
        z = np.ascontiguousarray(xy, dtype=float).view(complex).reshape(-1)
        # (1,) for one light, (n,) when every robot sees its own arena's light
        d = light.pos.view(complex).reshape(-1) - (z + self.u * self._sensor_at)
        # the bearing of the light in the frame of the sensor's best direction
        rel = d * (self.u * self._facing).conj()
        off = np.abs(np.arctan2(rel.imag, rel.real))
        gain = ADC_LEVELS - (ADC_LEVELS * self.cfg.sensor_directionality / math.pi) * off
        d2 = d.real * d.real
        d2 += d.imag * d.imag
        r = light.intensity_sq(d2) * gain
        r += self._noise(self._reading)
        np.maximum(r, 0.0, out=r)
        np.minimum(r, ADC_LEVELS, out=r)
        np.rint(r, out=r)
        r *= 1.0 / ADC_LEVELS
        return r

    def _noise(self, due) -> np.ndarray:
        """The sensor noise of every robot (10-bit units). With per-arena
        streams an arena draws only when one of its robots reads, as a
        single twin does; the others get zeros (their readings are dropped)."""
        sd = self.cfg.sensor_noise * ADC_LEVELS
        if self.streams is None:
            return self.rng.normal(0.0, sd, self.n)
        k = len(self.streams)
        per = self.n // k
        out = np.zeros(self.n)
        reads = np.ones(k, dtype=bool) if due is None else due.reshape(k, per).any(axis=1)
        for j in np.flatnonzero(reads):
            out[j * per:(j + 1) * per] = self.streams[j].normal(0.0, sd, per)
        return out

    def command(self, t: float, xy: np.ndarray, light, dt: float) -> np.ndarray:
        due = self.next_sense <= t + 1e-9
        if due.any():
            self._reading = due           # whose readings count, for per-arena noise
            r = self.sense(xy, light)
            self._reading = None
            # best is -1 before the first reading and r >= 0: no drop then
            drop = r < self.best * (1.0 - self.cfg.threshold)
            if not due.all():
                drop &= due
                np.copyto(r, self.best, where=~due)
            self.turn = np.where(drop, -self.turn, self.turn)
            self.best = np.where(drop, r, np.maximum(self.best, r))
            # one sensing per robot per physics step at most; late ones catch up in phase
            late = np.floor((t - self.next_sense) / self.period) + 1.0
            np.maximum(late, 0.0, out=late)
            self.next_sense = self.next_sense + late * self.period
        mean, half = self._pivot_table(dt)
        p = half * self.turn[:, None]
        p += mean
        v = self.u * p[:, 0]
        self.u = self.u * p[:, 1]
        return v.view(float).reshape(-1, 2)

    def get_state(self) -> dict:
        return {k: getattr(self, k).copy() for k in ("u", "turn", "best", "next_sense", "rates")}

    def set_state(self, st: dict) -> None:
        for k, v in st.items():
            setattr(self, k, v.copy())
        self._table_dt = None

    def set_heading(self, heading: np.ndarray) -> None:
        self.heading = np.broadcast_to(np.asarray(heading, dtype=float), (self.n,))
        self.best = np.full(self.n, -1.0)


MODELS = {"direct": DirectModel, "phototaxis": PhototaxisModel}


def make_model(cfg: RobotsConfig, n: int, rng: np.random.Generator):
    if cfg.model == "firmware":
        # the Kilobot program in firmware/, built for the host (sim/firmware_model.py)
        from .firmware_model import FirmwareModel
        return FirmwareModel(cfg, n, rng)
    return MODELS[cfg.model](cfg, n, rng)
