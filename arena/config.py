"""Arena config files (TOML) and the validation toolkit every section uses.

Errors name the file, the dotted key and the allowed values, e.g.
``arena.toml, key 'robots.model': must be one of direct, phototaxis, firmware; got 'fast'``.
A part that owns a section of its own (``[light_driver]``, ``[render]`` …) reads
it from ``ArenaConfig.raw`` through :class:`Section`, so its errors look the same.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

from .errors import ConfigError
from .light_profile import PROFILES

_MISSING = object()

PART_SHAPES = ("square", "rect", "L", "T", "C")
ROBOT_MODELS = ("direct", "phototaxis", "firmware")
LIGHT_PROFILES = PROFILES
LIGHT_MOTIONS = ("step", "target")


def _finite(x) -> bool:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    if isinstance(x, int):
        return abs(x) <= 1e300
    return math.isfinite(x)


def _short(v) -> str:
    """A bad value for an error line, cut to a readable length."""
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) > 10**20:
        return "a huge integer"
    text = repr(v)
    return text if len(text) <= 80 else text[:77] + "..."


class Section:
    """Typed, named access to one TOML table; every key read is remembered so
    that unknown keys (usually typos) can be reported."""

    def __init__(self, data: Any, file: str | None, path: str = ""):
        if not isinstance(data, dict):
            raise ConfigError(file, path or None, f"must be a table, got {type(data).__name__}")
        self.data = data
        self.file = file
        self.path = path
        self._seen: set[str] = set()

    def key(self, name: str) -> str:
        return f"{self.path}.{name}" if self.path else name

    def error(self, name: str, message: str) -> ConfigError:
        return ConfigError(self.file, self.key(name), message)

    def has(self, name: str) -> bool:
        return name in self.data

    def _get(self, name, default):
        self._seen.add(name)
        if name in self.data:
            return self.data[name]
        if default is _MISSING:
            raise self.error(name, "is required")
        return default

    def float(self, name, default=_MISSING, *, min=None, max=None, min_exclusive=False) -> float:
        v = self._get(name, default)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.error(name, f"must be a number, got {_short(v)}")
        if isinstance(v, int) and abs(v) > 1e300:
            raise self.error(name, f"must be a finite number, got a {len(str(abs(v)))}-digit integer")
        v = float(v)
        if not math.isfinite(v):
            raise self.error(name, f"must be finite, got {v}")
        if min is not None and (v < min or (min_exclusive and v == min)):
            raise self.error(name, f"must be {'>' if min_exclusive else '>='} {min}, got {v}")
        if max is not None and v > max:
            raise self.error(name, f"must be <= {max}, got {v}")
        return v

    def int(self, name, default=_MISSING, *, min=None, max=None) -> int:
        v = self._get(name, default)
        if v is None:
            return v
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.error(name, f"must be a whole number, got {_short(v)}")
        if min is not None and v < min:
            raise self.error(name, f"must be >= {min}, got {v}")
        if max is not None and v > max:
            raise self.error(name, f"must be <= {max}, got {v}")
        return v

    def bool(self, name, default=_MISSING) -> bool:
        v = self._get(name, default)
        if not isinstance(v, bool):
            raise self.error(name, f"must be true or false, got {_short(v)}")
        return v

    def str(self, name, default=_MISSING) -> str:
        v = self._get(name, default)
        if v is not None and not isinstance(v, str):
            raise self.error(name, f"must be a string, got {_short(v)}")
        return v

    def choice(self, name, choices: Sequence[str], default=_MISSING) -> str:
        v = self._get(name, default)
        if v not in choices:
            raise self.error(name, f"must be one of {', '.join(choices)}; got {_short(v)}")
        return v

    def floats(self, name, default=_MISSING, *, length=None) -> tuple[float, ...]:
        v = self._get(name, default)
        if v is None:
            return v
        if not isinstance(v, (list, tuple)) or not all(_finite(x) for x in v):
            raise self.error(name, f"must be a list of finite numbers, got {_short(v)}")
        if length is not None and len(v) != length:
            raise self.error(name, f"must hold {length} numbers, got {len(v)}")
        return tuple(float(x) for x in v)

    def points(self, name, default=_MISSING) -> tuple[tuple[float, float], ...] | None:
        v = self._get(name, default)
        if v is None:
            return v
        if not isinstance(v, list) or not all(isinstance(p, list) and len(p) == 2 for p in v):
            raise self.error(name, "must be a list of [x, y] pairs")
        if not all(_finite(c) and abs(c) <= 1000.0 for p in v for c in p):
            raise self.error(name, f"every corner must be two finite numbers within +-1000 m, got {_short(v)}")
        pts = tuple((float(p[0]), float(p[1])) for p in v)
        for k, (a, b) in enumerate(zip(pts, pts[1:] + pts[:1])):
            if len(pts) > 1 and math.hypot(a[0] - b[0], a[1] - b[1]) < 1e-9:
                raise self.error(name, f"corner {(k + 1) % len(pts)} repeats corner {k}: every edge needs a length")
        if len(pts) >= 3:
            area = 0.5 * abs(sum(a[0] * b[1] - b[0] * a[1] for a, b in zip(pts, pts[1:] + pts[:1])))
            if not area > 1e-6:
                raise self.error(name, f"the polygon encloses no area ({area:.3g} m^2)")
        return pts

    def sub(self, name, required=False) -> "Section":
        self._seen.add(name)
        if name not in self.data:
            if required:
                raise self.error(name, "section is required")
            return Section({}, self.file, self.key(name))
        return Section(self.data[name], self.file, self.key(name))

    def subs(self, name) -> list["Section"]:
        """An array of tables, e.g. ``[[parts]]``."""
        self._seen.add(name)
        v = self.data.get(name, [])
        if not isinstance(v, list):
            raise self.error(name, "must be an array of tables ([[...]])")
        return [Section(x, self.file, f"{self.key(name)}[{i}]") for i, x in enumerate(v)]

    def finish(self, ignore: Sequence[str] = ()):
        """Reject keys nobody read: a typo must not be silently ignored."""
        unknown = sorted(set(self.data) - self._seen - set(ignore))
        if unknown:
            known = ", ".join(sorted(self._seen)) or "(none)"
            raise self.error(unknown[0], f"unknown key; known keys here: {known}")


@dataclass(frozen=True)
class TableConfig:
    width: float = 1.2
    height: float = 0.9
    # The region the light may be aimed at; the table rectangle if unset.
    bound: tuple[tuple[float, float], ...] | None = None

    @property
    def polygon(self) -> tuple[tuple[float, float], ...]:
        if self.bound:
            return self.bound
        w, h = self.width / 2, self.height / 2
        return ((-w, -h), (w, -h), (w, h), (-w, h))


@dataclass(frozen=True)
class RobotsConfig:
    count: int = 15
    model: str = "direct"
    radius: float = 0.0165
    mass: float = 0.0165
    max_speed: float = 0.01
    turn_rate_deg: float = 45.0
    # Model (a): robots outside the light radius stay put when true.
    light_radius_only: bool = False
    # Model (b): sensing and the phototaxis controller.
    sensing_hz: float = 10.0
    sensor_angle_deg: float = 90.0
    sensor_offset: float = 0.012
    sensor_noise: float = 0.02
    motor_variation: float = 0.1
    threshold: float = 0.05
    # Drive force of one robot (N): the cap on the joint that carries the
    # commanded velocity to the body, i.e. traction of the legs (ARGoS style).
    push_force: float = 0.03
    # Model (b): direction of the sensor's best response relative to the
    # heading, and how much the response falls with the angle to the light
    # (1 = the ARGoS kilobot model's (1 - angle/pi) factor, 0 = none).
    sensor_facing_deg: float = 0.0
    sensor_directionality: float = 1.0
    # Friction coefficient of robot-robot and robot-part contacts.
    contact_friction: float = 0.3
    # Colour of the robots' RGB LED as the camera sees it, floats in [0, 1].
    led_rgb: tuple[float, float, float] = (0.0, 1.0, 0.0)
    # Where robots start: a disc around (spawn_x, spawn_y).
    spawn_x: float = -0.3
    spawn_y: float = 0.0
    spawn_spread: float = 0.08


@dataclass(frozen=True)
class PartConfig:
    id: int
    shape: str
    width: float
    height: float
    thickness: float
    x: float
    y: float
    theta: float
    marker: int | None
    friction: float
    density: float
    # Friction coefficient where this part touches another part or a wall
    # (``friction`` is the one against the table).
    contact_friction: float = 0.3


@dataclass(frozen=True)
class LightConfig:
    radius: float = 0.2
    intensity: float = 1.0
    profile: str = "gaussian"
    motion: str = "step"
    max_step: float = 0.015
    max_speed: float = 0.05
    x: float = -0.3
    y: float = 0.0


@dataclass(frozen=True)
class CameraConfig:
    width: int = 1920
    height: int = 1080
    fps: float = 15.0
    # Mounting height of the lens above the table plane, and the resolution the
    # focal length is chosen for at the table plane.
    height_m: float = 1.5
    px_per_mm: float | None = None
    distortion: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)
    # A calibration file (arena.calibfile "camera") overrides the above.
    calibration: str | None = None


@dataclass(frozen=True)
class SimConfig:
    # The paper's physics step; measured against 0.02 and 0.05 s a pushed part
    # ends within a few mm, and 1000 robots only keep ~100x real time at 0.1 s.
    dt: float = 0.1
    action_period: float = 1.0
    seed: int = 0
    # Constraint-solver passes per physics step.
    iterations: int = 10


@dataclass(frozen=True)
class GoalConfig:
    part: int = 0
    x: float = 0.2
    y: float = 0.0
    theta: float = 0.0
    position_tolerance: float = 0.02
    angle_tolerance: float = math.radians(10.0)
    time_limit: float = 900.0


# Part sizes follow reference/paper-method.md: square 0.15, rect 0.10 x 0.30,
# L/T/C 0.14 x 0.21 built from bars.
_SHAPE_DEFAULTS = {
    "square": (0.15, 0.15, 0.15),
    "rect": (0.30, 0.10, 0.10),
    "L": (0.14, 0.21, 0.05),
    "T": (0.14, 0.21, 0.05),
    "C": (0.14, 0.21, 0.05),
}


@dataclass(frozen=True)
class ArenaConfig:
    name: str = "default"
    table: TableConfig = field(default_factory=TableConfig)
    robots: RobotsConfig = field(default_factory=RobotsConfig)
    parts: tuple[PartConfig, ...] = ()
    light: LightConfig = field(default_factory=LightConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    sim: SimConfig = field(default_factory=SimConfig)
    goal: GoalConfig = field(default_factory=GoalConfig)
    file: str | None = None
    raw: dict = field(default_factory=dict, compare=False, repr=False)

    def section(self, name: str) -> Section:
        """A part's own section, read with the same error reporting."""
        return Section(self.raw.get(name, {}), self.file, name)


# Sections owned by parts other than arena/: read by them through section().
FOREIGN_SECTIONS = ("light_driver", "render", "vision", "controller", "calibration", "zenoh", "tracker",
                    "console", "ohc", "lab")


def _table(s: Section) -> TableConfig:
    t = TableConfig(
        width=s.float("width", TableConfig.width, min=0.1, max=20.0),
        height=s.float("height", TableConfig.height, min=0.1, max=20.0),
        bound=s.points("bound", None),
    )
    if t.bound is not None and len(t.bound) < 3:
        raise s.error("bound", "needs at least 3 corners")
    s.finish()
    return t


def _robots(s: Section) -> RobotsConfig:
    d = RobotsConfig()
    r = RobotsConfig(
        count=s.int("count", d.count, min=0, max=10000),
        model=s.choice("model", ROBOT_MODELS, d.model),
        radius=s.float("radius", d.radius, min=0.001, max=0.5),
        mass=s.float("mass", d.mass, min=1e-4, max=10.0),
        max_speed=s.float("max_speed", d.max_speed, min=0.0, max=1.0),
        turn_rate_deg=s.float("turn_rate_deg", d.turn_rate_deg, min=0.0, max=720.0),
        light_radius_only=s.bool("light_radius_only", d.light_radius_only),
        sensing_hz=s.float("sensing_hz", d.sensing_hz, min=0.1, max=1000.0),
        sensor_angle_deg=s.float("sensor_angle_deg", d.sensor_angle_deg, min=-180.0, max=180.0),
        sensor_offset=s.float("sensor_offset", d.sensor_offset, min=0.0, max=0.5),
        sensor_noise=s.float("sensor_noise", d.sensor_noise, min=0.0, max=1.0),
        motor_variation=s.float("motor_variation", d.motor_variation, min=0.0, max=0.9),
        threshold=s.float("threshold", d.threshold, min=0.0, max=1.0),
        push_force=s.float("push_force", d.push_force, min=0.0, max=100.0),
        sensor_facing_deg=s.float("sensor_facing_deg", d.sensor_facing_deg, min=-180.0, max=180.0),
        sensor_directionality=s.float("sensor_directionality", d.sensor_directionality, min=0.0, max=1.0),
        contact_friction=s.float("contact_friction", d.contact_friction, min=0.0, max=5.0),
        led_rgb=s.floats("led_rgb", d.led_rgb, length=3),
        spawn_x=s.float("spawn_x", d.spawn_x),
        spawn_y=s.float("spawn_y", d.spawn_y),
        spawn_spread=s.float("spawn_spread", d.spawn_spread, min=0.0),
    )
    if not all(0.0 <= c <= 1.0 for c in r.led_rgb):
        raise s.error("led_rgb", f"each channel must be within [0, 1], got {list(r.led_rgb)}")
    s.finish()
    return r


def _part(s: Section, index: int) -> PartConfig:
    shape = s.choice("shape", PART_SHAPES)
    dw, dh, dt = _SHAPE_DEFAULTS[shape]
    if s.has("size") and shape == "square":
        side = s.float("size", min=0.01, max=2.0)
        w = h = t = side
    else:
        w = s.float("width", dw, min=0.01, max=2.0)
        h = s.float("height", dh, min=0.01, max=2.0)
        t = s.float("thickness", dt if shape in ("L", "T", "C") else min(w, h), min=0.005, max=2.0)
        if shape == "square" and w != h:
            raise s.error("width", f"a square needs width == height (got {w} and {h}); use shape = \"rect\"")
    if shape in ("L", "T", "C") and (t >= w or t >= h):
        raise s.error("thickness", f"bar thickness {t} must be smaller than width {w} and height {h}")
    marker = s.int("marker", index, min=-1, max=999)
    p = PartConfig(
        id=s.int("id", index, min=0),
        shape=shape,
        width=w,
        height=h,
        thickness=t,
        x=s.float("x", 0.0),
        y=s.float("y", 0.0),
        theta=math.radians(s.float("theta_deg", 0.0)),
        marker=None if marker < 0 or not s.bool("marked", True) else marker,
        # Against the table: with density 2 (kg/m^2) a 0.15 m square needs the
        # push of ~5 robots (robots.push_force 0.03 N) to move.
        friction=s.float("friction", 0.3, min=0.0, max=5.0),
        density=s.float("density", 2.0, min=0.01, max=1000.0),
        contact_friction=s.float("contact_friction", 0.3, min=0.0, max=5.0),
    )
    s.finish()
    return p


def _light(s: Section) -> LightConfig:
    d = LightConfig()
    r = LightConfig(
        radius=s.float("radius", d.radius, min=0.0, max=5.0),
        intensity=s.float("intensity", d.intensity, min=0.0, max=1.0),
        profile=s.choice("profile", LIGHT_PROFILES, d.profile),
        motion=s.choice("motion", LIGHT_MOTIONS, d.motion),
        max_step=s.float("max_step", d.max_step, min=0.0, max=1.0),
        max_speed=s.float("max_speed", d.max_speed, min=0.0, max=10.0),
        x=s.float("x", d.x),
        y=s.float("y", d.y),
    )
    s.finish()
    return r


def _camera(s: Section) -> CameraConfig:
    d = CameraConfig()
    dist = s.floats("distortion", d.distortion)
    if len(dist) not in (4, 5, 8):
        raise s.error("distortion", f"needs 4, 5 or 8 coefficients (OpenCV order k1 k2 p1 p2 [k3 ...]), got {len(dist)}")
    r = CameraConfig(
        width=s.int("width", d.width, min=16, max=16384),
        height=s.int("height", d.height, min=16, max=16384),
        fps=s.float("fps", d.fps, min=0.1, max=10000.0),
        height_m=s.float("height_m", d.height_m, min=0.1, max=20.0),
        px_per_mm=s.float("px_per_mm", None, min=0.01, max=100.0),
        distortion=dist,
        calibration=s.str("calibration", None),
    )
    s.finish()
    return r


def _sim(s: Section) -> SimConfig:
    r = SimConfig(
        dt=s.float("dt", SimConfig.dt, min=1e-4, max=1.0, min_exclusive=True),
        action_period=s.float("action_period", SimConfig.action_period, min=1e-3, max=60.0),
        seed=s.int("seed", SimConfig.seed, min=0),
        iterations=s.int("iterations", SimConfig.iterations, min=1, max=100),
    )
    s.finish()
    if r.action_period < r.dt:
        raise s.error("action_period", f"must be >= sim.dt ({r.dt}), got {r.action_period}")
    return r


def _goal(s: Section) -> GoalConfig:
    d = GoalConfig()
    r = GoalConfig(
        part=s.int("part", d.part, min=0),
        x=s.float("x", d.x),
        y=s.float("y", d.y),
        theta=math.radians(s.float("theta_deg", math.degrees(d.theta))),
        position_tolerance=s.float("position_tolerance", d.position_tolerance, min=0.0),
        angle_tolerance=math.radians(s.float("angle_tolerance_deg", math.degrees(d.angle_tolerance), min=0.0)),
        time_limit=s.float("time_limit", d.time_limit, min=0.0),
    )
    s.finish()
    return r


def config_from_dict(data: dict, file: str | None = None) -> ArenaConfig:
    root = Section(data, file)
    name = root.str("name", "default")
    if not name.replace("_", "").replace("-", "").isalnum():
        raise root.error("name", f"may only hold letters, digits, '_' and '-'; got {name!r}")
    parts = tuple(_part(p, i) for i, p in enumerate(root.subs("parts")))
    ids = [p.id for p in parts]
    if len(set(ids)) != len(ids):
        raise root.error("parts", f"part ids must be unique, got {ids}")
    markers = [p.marker for p in parts if p.marker is not None]
    if len(set(markers)) != len(markers):
        raise root.error("parts", f"marker ids must be unique, got {markers}")
    cfg = ArenaConfig(
        name=name,
        table=_table(root.sub("table")),
        robots=_robots(root.sub("robots")),
        parts=parts,
        light=_light(root.sub("light")),
        camera=_camera(root.sub("camera")),
        sim=_sim(root.sub("sim")),
        goal=_goal(root.sub("goal")),
        file=file,
        raw=data,
    )
    root.finish(ignore=FOREIGN_SECTIONS)
    if parts and cfg.goal.part not in ids:
        raise ConfigError(file, "goal.part", f"no part with id {cfg.goal.part}; parts are {ids}")
    return cfg


MAX_CONFIG_BYTES = 4 * 1024 * 1024


def parse_config_bytes(data: bytes, file: str | None = None) -> dict:
    """TOML bytes -> dict, raising only ``ConfigError`` naming ``file``.

    Parameters
    ----------
    data : bytes
        The file's content; must be UTF-8 and at most ``MAX_CONFIG_BYTES``.
    file : str, optional
        The name errors give.
    """
    if len(data) > MAX_CONFIG_BYTES:
        raise ConfigError(file, None, f"{len(data)} bytes is larger than a config can be ({MAX_CONFIG_BYTES})")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise ConfigError(file, None, f"not UTF-8 text (byte {e.start}: 0x{data[e.start]:02x})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(file, None, f"not valid TOML: {e}") from None
    except RecursionError:
        raise ConfigError(file, None, "not valid TOML: nested too deep") from None
    except (ValueError, OverflowError) as e:  # e.g. an integer of more than 4300 digits
        raise ConfigError(file, None, f"not valid TOML: {str(e)[:80]}") from None


def load_config(path: str | Path) -> ArenaConfig:
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read(MAX_CONFIG_BYTES + 1)
    except FileNotFoundError:
        raise ConfigError(str(path), None, "no such file") from None
    except IsADirectoryError:
        raise ConfigError(str(path), None, "is a folder, not a config file") from None
    except OSError as e:
        raise ConfigError(str(path), None, f"cannot read ({e.strerror})") from None
    return config_from_dict(parse_config_bytes(data, str(path)), str(path))
