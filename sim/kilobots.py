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
"""
from __future__ import annotations

import math

import numpy as np

from arena.config import RobotsConfig

ADC_LEVELS = 1023.0


class DirectModel:
    name = "direct"

    def __init__(self, cfg: RobotsConfig, n: int, rng: np.random.Generator):
        self.cfg = cfg
        self.n = n
        self.heading = rng.uniform(-math.pi, math.pi, n)

    def command(self, t: float, xy: np.ndarray, light, dt: float) -> np.ndarray:
        d = light.xy[None, :] - xy
        dist = np.hypot(d[:, 0], d[:, 1])
        # velocity = d / 1 s, capped at max_speed
        scale = np.minimum(1.0, self.cfg.max_speed / np.maximum(dist, 1e-12))
        v = d * scale[:, None]
        if self.cfg.light_radius_only:
            v[dist > light.state.radius] = 0.0
        moving = np.hypot(v[:, 0], v[:, 1]) > 1e-6
        self.heading = np.where(moving, np.arctan2(v[:, 1], v[:, 0]), self.heading)
        return v

    def get_state(self) -> dict:
        return {"heading": self.heading.copy()}

    def set_state(self, st: dict) -> None:
        self.heading = st["heading"].copy()

    def set_heading(self, heading: np.ndarray) -> None:
        self.heading = np.asarray(heading, dtype=float).copy()


class PhototaxisModel:
    name = "phototaxis"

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

    def sense(self, xy: np.ndarray, light) -> np.ndarray:
        a = self.heading + self.sensor_angle
        p = xy + self.cfg.sensor_offset * np.stack([np.cos(a), np.sin(a)], -1)
        bearing = np.arctan2(light.state.y - p[:, 1], light.state.x - p[:, 0])
        off = np.abs(np.mod(bearing - self.heading - self.sensor_facing + math.pi, 2 * math.pi) - math.pi)
        gain = 1.0 - self.cfg.sensor_directionality * off / math.pi
        r = light.intensity_at(p) * gain + self.rng.normal(0.0, self.cfg.sensor_noise, self.n)
        return np.round(np.clip(r, 0.0, 1.0) * ADC_LEVELS) / ADC_LEVELS

    def command(self, t: float, xy: np.ndarray, light, dt: float) -> np.ndarray:
        due = t + 1e-9 >= self.next_sense
        if due.any():
            r = self.sense(xy, light)
            drop = due & (self.best >= 0.0) & (r < self.best * (1.0 - self.cfg.threshold))
            self.turn = np.where(drop, -self.turn, self.turn)
            self.best = np.where(drop, r, np.where(due, np.maximum(self.best, r), self.best))
            # one sensing per robot per physics step at most; late ones catch up in phase
            missed = np.floor((t - self.next_sense) / self.period) + 1.0
            self.next_sense = np.where(due, self.next_sense + missed * self.period, self.next_sense)
        rate = np.where(self.turn > 0, self.rates[:, 0], self.rates[:, 1])
        omega = self.turn * rate
        mid = self.heading + 0.5 * omega * dt
        speed = rate * self.r_pivot
        self.heading = np.mod(self.heading + omega * dt + math.pi, 2 * math.pi) - math.pi
        return speed[:, None] * np.stack([np.cos(mid), np.sin(mid)], -1)

    def get_state(self) -> dict:
        return {k: getattr(self, k).copy() for k in ("heading", "turn", "best", "next_sense", "rates")}

    def set_state(self, st: dict) -> None:
        for k, v in st.items():
            setattr(self, k, v.copy())

    def set_heading(self, heading: np.ndarray) -> None:
        self.heading = np.asarray(heading, dtype=float).copy()
        self.best = np.full(self.n, -1.0)


MODELS = {"direct": DirectModel, "phototaxis": PhototaxisModel}


def make_model(cfg: RobotsConfig, n: int, rng: np.random.Generator):
    return MODELS[cfg.model](cfg, n, rng)
