"""The ``[light_driver]`` section of an arena config: which backend moves the
light, its hardware settings, and the safety limits and dead-man in front of it.

    [light_driver]
    backend = "dmx"                 # projector | dmx | can | twin
    [light_driver.safety]           # bound defaults to the [table] polygon
    max_speed = 0.5                 # m/s on the table
    max_lamp_rate_deg = 180.0       # deg/s on each lamp axis
    intensity_rate = 4.0            # full scale per second, rising
    [light_driver.watchdog]
    timeout_ms = 300
    [light_driver.dmx]
    port = "/dev/ttyUSB0"
    [light_driver.dmx.fixture]      # 1-based channels within the fixture
    address = 1
    pan = 1
    pan_fine = 2
    ...

Relative file paths (calibrations, DBC) are taken from the config file's folder.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from .config import LIGHT_PROFILES, ArenaConfig, Section

BACKENDS = ("projector", "dmx", "can", "twin")
SAFE_MODES = ("dark", "park")
DMX_PROTOCOLS = ("enttec", "open")
PROJECTOR_PROFILES = LIGHT_PROFILES
FIXTURE_ROLES = ("pan", "pan_fine", "tilt", "tilt_fine", "speed", "dimmer", "shutter")
ZENOH_MODES = ("peer", "client")


@dataclass(frozen=True)
class SafetyConfig:
    bound: tuple[tuple[float, float], ...]
    max_speed: float = 0.5
    max_lamp_rate_deg: float = 180.0
    intensity_rate: float = 4.0
    max_intensity: float = 1.0
    min_radius: float = 0.01
    max_radius: float = 1.0


@dataclass(frozen=True)
class WatchdogConfig:
    timeout_ms: float = 300.0
    # After the dead-man fired, a stream whose counter starts again from a lower
    # value (the commanding process restarted) re-arms only after this many
    # increasing commands in a row.
    restart_confirm: int = 3
    safe_mode: str = "dark"
    park_pan_deg: float | None = None
    park_tilt_deg: float | None = None


@dataclass(frozen=True)
class NodeConfig:
    tick_hz: float = 200.0
    status_hz: float = 20.0
    heartbeat_hz: float = 5.0


@dataclass(frozen=True)
class ProjectorConfig:
    map: str | None = None
    display: int = 0
    fullscreen: bool = True
    headless: bool = False
    profile: str = "gaussian"
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)


@dataclass(frozen=True)
class FixtureConfig:
    address: int = 1
    channels: dict = field(default_factory=lambda: {"pan": 1, "pan_fine": 2, "tilt": 3, "tilt_fine": 4,
                                                     "speed": 5, "dimmer": 6, "shutter": 7})
    fixed: dict = field(default_factory=dict)  # 1-based fixture channel -> value
    shutter_open: int = 255
    shutter_closed: int = 0
    speed_value: int = 0
    pan_invert: bool = False
    tilt_invert: bool = False


@dataclass(frozen=True)
class DmxConfig:
    port: str = "/dev/ttyUSB0"
    protocol: str = "enttec"
    slots: int = 512
    fps: float = 40.0
    reconnect_s: float = 0.2
    lamp: str | None = None
    break_us: float = 100.0
    mab_us: float = 16.0
    fixture: FixtureConfig = field(default_factory=FixtureConfig)


@dataclass(frozen=True)
class CanConfig:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int | None = None
    node_id: int = 1
    dbc: str | None = None
    rate_hz: float = 50.0
    lamp_timeout_ms: float = 500.0
    reconnect_s: float = 0.5
    lamp: str | None = None
    options: dict = field(default_factory=dict)


@dataclass(frozen=True)
class ZenohConfig:
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False


@dataclass(frozen=True)
class LightDriverConfig:
    backend: str
    safety: SafetyConfig
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    node: NodeConfig = field(default_factory=NodeConfig)
    projector: ProjectorConfig = field(default_factory=ProjectorConfig)
    dmx: DmxConfig = field(default_factory=DmxConfig)
    can: CanConfig = field(default_factory=CanConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    arena: str = "default"
    file: str | None = None


def _path(s: Section, name: str, base: Path | None) -> str | None:
    v = s.str(name, None)
    if v is None:
        return None
    if not v:
        raise s.error(name, "must not be empty")
    p = Path(v).expanduser()
    if not p.is_absolute() and base is not None:
        p = base / p
    return str(p)


def _strings(s: Section, name: str) -> tuple[str, ...]:
    v = s._get(name, [])
    if not isinstance(v, list) or not all(isinstance(x, str) and x for x in v):
        raise s.error(name, f"must be a list of endpoint strings like \"tcp/127.0.0.1:7447\", got {v!r}")
    return tuple(v)


def _safety(s: Section, table_polygon) -> SafetyConfig:
    d = SafetyConfig(bound=())
    bound = s.points("bound", None)
    if bound is None:
        bound = tuple(table_polygon)
    if len(bound) < 3:
        raise s.error("bound", "needs at least 3 corners")
    r = SafetyConfig(
        bound=bound,
        max_speed=s.float("max_speed", d.max_speed, min=0.0, max=20.0, min_exclusive=True),
        max_lamp_rate_deg=s.float("max_lamp_rate_deg", d.max_lamp_rate_deg, min=0.0, max=2000.0, min_exclusive=True),
        intensity_rate=s.float("intensity_rate", d.intensity_rate, min=0.0, max=1000.0, min_exclusive=True),
        max_intensity=s.float("max_intensity", d.max_intensity, min=0.0, max=1.0),
        min_radius=s.float("min_radius", d.min_radius, min=0.0, max=5.0),
        max_radius=s.float("max_radius", d.max_radius, min=0.0, max=5.0, min_exclusive=True),
    )
    if r.min_radius > r.max_radius:
        raise s.error("min_radius", f"must be <= max_radius ({r.max_radius}), got {r.min_radius}")
    s.finish()
    return r


def _watchdog(s: Section) -> WatchdogConfig:
    d = WatchdogConfig()
    r = WatchdogConfig(
        timeout_ms=s.float("timeout_ms", d.timeout_ms, min=10.0, max=10000.0),
        restart_confirm=s.int("restart_confirm", d.restart_confirm, min=1, max=100),
        safe_mode=s.choice("safe_mode", SAFE_MODES, d.safe_mode),
        park_pan_deg=s.float("park_pan_deg", None, min=0.0, max=720.0),
        park_tilt_deg=s.float("park_tilt_deg", None, min=0.0, max=360.0),
    )
    if r.safe_mode == "park" and (r.park_pan_deg is None or r.park_tilt_deg is None):
        raise s.error("safe_mode", "\"park\" needs park_pan_deg and park_tilt_deg")
    s.finish()
    return r


def _node(s: Section) -> NodeConfig:
    d = NodeConfig()
    r = NodeConfig(
        tick_hz=s.float("tick_hz", d.tick_hz, min=10.0, max=2000.0),
        status_hz=s.float("status_hz", d.status_hz, min=0.5, max=500.0),
        heartbeat_hz=s.float("heartbeat_hz", d.heartbeat_hz, min=0.1, max=100.0),
    )
    s.finish()
    return r


def _projector(s: Section, base) -> ProjectorConfig:
    d = ProjectorConfig()
    color = s.floats("color", d.color, length=3)
    if any(c < 0 or c > 1 for c in color):
        raise s.error("color", f"each of r, g, b must be in [0, 1], got {list(color)}")
    r = ProjectorConfig(
        map=_path(s, "map", base),
        display=s.int("display", d.display, min=0, max=16),
        fullscreen=s.bool("fullscreen", d.fullscreen),
        headless=s.bool("headless", d.headless),
        profile=s.choice("profile", PROJECTOR_PROFILES, d.profile),
        color=color,
    )
    s.finish()
    return r


def _fixture(s: Section, slots: int) -> FixtureConfig:
    d = FixtureConfig()
    address = s.int("address", d.address, min=1, max=512)
    channels = {}
    for role in FIXTURE_ROLES:
        default = d.channels.get(role)
        ch = s.int(role, default, min=0, max=512)
        if ch:  # 0 switches a role off: the fixture has no such channel
            channels[role] = ch
    for need in ("pan", "tilt", "dimmer"):
        if need not in channels:
            raise s.error(need, "a pan-tilt fixture needs a pan, tilt and dimmer channel")
    fixed_sec = s.sub("fixed")
    fixed = {}
    for k in list(fixed_sec.data):
        if not k.isdigit() or not 1 <= int(k) <= 512:
            raise fixed_sec.error(k, "fixed channels are keyed by their 1-based fixture channel number, e.g. \"8\" = 0")
        fixed[int(k)] = fixed_sec.int(k, min=0, max=255)
    used = {}
    for role, ch in list(channels.items()) + [(f"fixed.{k}", k) for k in fixed]:
        if ch in used:
            raise s.error(role, f"channel {ch} is already used by '{used[ch]}'")
        used[ch] = role
        if address + ch - 1 > slots:
            raise s.error(role, f"channel {ch} at address {address} lands on slot {address + ch - 1}, beyond the {slots}-slot universe")
    r = FixtureConfig(
        address=address,
        channels=channels,
        fixed=fixed,
        shutter_open=s.int("shutter_open", d.shutter_open, min=0, max=255),
        shutter_closed=s.int("shutter_closed", d.shutter_closed, min=0, max=255),
        speed_value=s.int("speed_value", d.speed_value, min=0, max=255),
        pan_invert=s.bool("pan_invert", d.pan_invert),
        tilt_invert=s.bool("tilt_invert", d.tilt_invert),
    )
    s.finish()
    return r


def _dmx(s: Section, base) -> DmxConfig:
    d = DmxConfig()
    protocol = s.choice("protocol", DMX_PROTOCOLS, d.protocol)
    slots = s.int("slots", d.slots, min=24 if protocol == "enttec" else 1, max=512)
    r = DmxConfig(
        port=s.str("port", d.port),
        protocol=protocol,
        slots=slots,
        fps=s.float("fps", d.fps, min=1.0, max=44.0),
        reconnect_s=s.float("reconnect_s", d.reconnect_s, min=0.01, max=60.0),
        lamp=_path(s, "lamp", base),
        break_us=s.float("break_us", d.break_us, min=92.0, max=1355.0),
        mab_us=s.float("mab_us", d.mab_us, min=12.0, max=1355.0),
        fixture=_fixture(s.sub("fixture"), slots),
    )
    if not r.port:
        raise s.error("port", "must name a serial port, e.g. /dev/ttyUSB0")
    s.finish()
    return r


def _can(s: Section, base) -> CanConfig:
    d = CanConfig()
    opts = s.sub("options")
    options = dict(opts.data)
    for k, v in options.items():
        if not isinstance(v, (str, int, float, bool)):
            raise opts.error(k, f"python-can options must be strings, numbers or booleans, got {v!r}")
    r = CanConfig(
        interface=s.str("interface", d.interface),
        channel=s.str("channel", d.channel),
        bitrate=s.int("bitrate", None, min=10000, max=8000000),
        node_id=s.int("node_id", d.node_id, min=0, max=15),
        dbc=_path(s, "dbc", base),
        rate_hz=s.float("rate_hz", d.rate_hz, min=1.0, max=1000.0),
        lamp_timeout_ms=s.float("lamp_timeout_ms", d.lamp_timeout_ms, min=10.0, max=60000.0),
        reconnect_s=s.float("reconnect_s", d.reconnect_s, min=0.01, max=60.0),
        lamp=_path(s, "lamp", base),
        options=options,
    )
    if not r.interface:
        raise s.error("interface", "must name a python-can interface, e.g. socketcan, slcan, pcan, virtual")
    s.finish()
    return r


def _zenoh(s: Section) -> ZenohConfig:
    # [zenoh] is shared by every node: read only the keys a session needs.
    d = ZenohConfig()
    return ZenohConfig(
        mode=s.choice("mode", ZENOH_MODES, d.mode),
        connect=_strings(s, "connect"),
        listen=_strings(s, "listen"),
        multicast_scouting=s.bool("multicast_scouting", d.multicast_scouting),
    )


def light_driver_config(cfg: ArenaConfig) -> LightDriverConfig:
    """Parse ``[light_driver]`` (and the session keys of ``[zenoh]``) of a loaded arena config."""
    s = cfg.section("light_driver")
    base = Path(cfg.file).resolve().parent if cfg.file else None
    backend = s.choice("backend", BACKENDS, "twin")
    r = LightDriverConfig(
        backend=backend,
        safety=_safety(s.sub("safety"), cfg.table.polygon),
        watchdog=_watchdog(s.sub("watchdog")),
        node=_node(s.sub("node")),
        projector=_projector(s.sub("projector"), base),
        dmx=_dmx(s.sub("dmx"), base),
        can=_can(s.sub("can"), base),
        zenoh=_zenoh(cfg.section("zenoh")),
        arena=cfg.name,
        file=cfg.file,
    )
    s.finish()
    return r
