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
ZENOH_MODES = ("peer", "client", "router")
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1", "[::1]")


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
class CommandsConfig:
    """Who may command the light and which commands count (``[light_driver.commands]``)."""
    # Freshness by the receiver's clock: a stamp older than max_age_ms or more
    # than max_lead_ms ahead is refused and counted.
    max_age_ms: float = 500.0
    max_lead_ms: float = 100.0
    # A sequence number more than this above the last accepted one from the
    # same source is refused while the dead-man holds.
    max_seq_jump: int = 1000
    # Commands per second from one source; the rest are dropped before the ring.
    max_rate_hz: float = 200.0
    # Names that may command the light / reset an e-stop; empty = any name.
    sources: tuple[str, ...] = ()
    operators: tuple[str, ...] = ()
    # Older or out-of-window numbers from the commanding source within one
    # second that mark two publishers under one name: the light goes dark.
    conflict_limit: int = 5
    # Commands decided on a stale state never light; after this long with only
    # such commands the light goes safe (and parks when safe_mode = "park").
    stale_timeout_ms: float = 1000.0


@dataclass(frozen=True)
class NodeConfig:
    tick_hz: float = 200.0
    status_hz: float = 20.0
    heartbeat_hz: float = 5.0
    # A separate output guard process blacks the output out when the node
    # itself is killed or frozen for longer than guard_timeout_ms.
    guard: bool = True
    guard_timeout_ms: float = 200.0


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
class ZenohAccess:
    """Roles the enforcing node (the light node) grants by authenticated name:
    a user name (user/password) or a certificate's common name (mutual TLS)."""
    enabled: bool = False
    controllers: tuple[str, ...] = ("controller",)
    operators: tuple[str, ...] = ("operator",)
    observers: tuple[str, ...] = ()
    # May steer the controller (console/control): start, pause, stop, jog, select.
    consoles: tuple[str, ...] = ("console",)


@dataclass(frozen=True)
class ZenohConfig:
    mode: str = "peer"
    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    multicast_scouting: bool = False
    # Endpoints other than loopback are refused unless this is true.
    allow_remote: bool = False
    # A zenoh configuration file (JSON5) read first; the keys here go on top.
    config: str | None = None
    # User/password authentication: the name this node presents and a file
    # holding its password; users_file lists "user:password" lines it accepts.
    user: str | None = None
    password_file: str | None = None
    users_file: str | None = None
    # Mutual TLS: the CA that signs every node's certificate, and this node's own.
    tls_ca: str | None = None
    tls_cert: str | None = None
    tls_key: str | None = None
    access: ZenohAccess = field(default_factory=ZenohAccess)


@dataclass(frozen=True)
class LightDriverConfig:
    backend: str
    safety: SafetyConfig
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    commands: CommandsConfig = field(default_factory=CommandsConfig)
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


def _names(s: Section, name: str) -> tuple[str, ...]:
    v = s._get(name, [])
    if not isinstance(v, list) or not all(isinstance(x, str) and 0 < len(x) <= 256 for x in v):
        raise s.error(name, f"must be a list of names, e.g. [\"controller\"], got {v!r}")
    return tuple(v)


def _commands(s: Section) -> CommandsConfig:
    d = CommandsConfig()
    r = CommandsConfig(
        max_age_ms=s.float("max_age_ms", d.max_age_ms, min=1.0, max=3.6e6),
        max_lead_ms=s.float("max_lead_ms", d.max_lead_ms, min=0.0, max=3.6e6),
        max_seq_jump=s.int("max_seq_jump", d.max_seq_jump, min=1, max=2**31),
        max_rate_hz=s.float("max_rate_hz", d.max_rate_hz, min=1.0, max=100000.0),
        sources=_names(s, "sources"),
        operators=_names(s, "operators"),
        conflict_limit=s.int("conflict_limit", d.conflict_limit, min=1, max=10000),
        stale_timeout_ms=s.float("stale_timeout_ms", d.stale_timeout_ms, min=0.0, max=3.6e6),
    )
    s.finish()
    return r


def _node(s: Section) -> NodeConfig:
    d = NodeConfig()
    r = NodeConfig(
        tick_hz=s.float("tick_hz", d.tick_hz, min=10.0, max=2000.0),
        status_hz=s.float("status_hz", d.status_hz, min=0.5, max=500.0),
        heartbeat_hz=s.float("heartbeat_hz", d.heartbeat_hz, min=0.1, max=100.0),
        guard=s.bool("guard", d.guard),
        guard_timeout_ms=s.float("guard_timeout_ms", d.guard_timeout_ms, min=20.0, max=10000.0),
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


def endpoint_host(endpoint: str) -> str | None:
    """The host of a zenoh endpoint such as ``tcp/127.0.0.1:7447`` or ``tls/[::1]:7447#iface=lo``."""
    if "/" not in endpoint:
        return None
    rest = endpoint.split("/", 1)[1].split("#", 1)[0].split("?", 1)[0]
    if rest.startswith("["):
        return rest[:rest.find("]") + 1] if "]" in rest else None
    return rest.rsplit(":", 1)[0] if ":" in rest else rest


def _zenoh(s: Section, base: Path | None = None) -> ZenohConfig:
    # [zenoh] is shared by every node: read only the keys a session needs.
    d = ZenohConfig()
    allow_remote = s.bool("allow_remote", d.allow_remote)
    eps = {}
    for key in ("connect", "listen"):
        eps[key] = _strings(s, key)
        for e in eps[key]:
            if endpoint_host(e) is None:
                raise s.error(key, f"{e!r} is not a zenoh endpoint like \"tcp/127.0.0.1:7447\"")
            if not allow_remote and endpoint_host(e) not in LOOPBACK_HOSTS:
                raise s.error(key, f"{e!r} is not a loopback address; set zenoh.allow_remote = true for a lab "
                                   "network (with TLS and/or user/password and access control, see deploy/zenoh/)")
    a = s.sub("access")
    da = ZenohAccess()
    access = ZenohAccess(
        enabled=a.bool("enabled", da.enabled),
        controllers=_names(a, "controllers") if a.has("controllers") else da.controllers,
        operators=_names(a, "operators") if a.has("operators") else da.operators,
        observers=_names(a, "observers"),
        consoles=_names(a, "consoles") if a.has("consoles") else da.consoles,
    )
    a.finish()
    r = ZenohConfig(
        mode=s.choice("mode", ZENOH_MODES, d.mode),
        connect=eps["connect"],
        listen=eps["listen"],
        multicast_scouting=s.bool("multicast_scouting", d.multicast_scouting),
        allow_remote=allow_remote,
        config=_path(s, "config", base),
        user=s.str("user", None),
        password_file=_path(s, "password_file", base),
        users_file=_path(s, "users_file", base),
        tls_ca=_path(s, "tls_ca", base),
        tls_cert=_path(s, "tls_cert", base),
        tls_key=_path(s, "tls_key", base),
        access=access,
    )
    if (r.user is None) != (r.password_file is None):
        raise s.error("user" if r.user is None else "password_file", "user and password_file go together")
    if (r.tls_cert is None) != (r.tls_key is None):
        raise s.error("tls_cert" if r.tls_cert is None else "tls_key", "tls_cert and tls_key go together")
    if r.tls_cert is not None and r.tls_ca is None:
        raise s.error("tls_ca", "mutual TLS needs the CA certificate that signs every node")
    if r.multicast_scouting and not allow_remote:
        raise s.error("multicast_scouting", "scouting reaches the whole network; it needs zenoh.allow_remote = true")
    return r


def light_driver_config(cfg: ArenaConfig) -> LightDriverConfig:
    """Parse ``[light_driver]`` (and the session keys of ``[zenoh]``) of a loaded arena config."""
    s = cfg.section("light_driver")
    base = Path(cfg.file).resolve().parent if cfg.file else None
    backend = s.choice("backend", BACKENDS, "twin")
    r = LightDriverConfig(
        backend=backend,
        safety=_safety(s.sub("safety"), cfg.table.polygon),
        watchdog=_watchdog(s.sub("watchdog")),
        commands=_commands(s.sub("commands")),
        node=_node(s.sub("node")),
        projector=_projector(s.sub("projector"), base),
        dmx=_dmx(s.sub("dmx"), base),
        can=_can(s.sub("can"), base),
        zenoh=_zenoh(cfg.section("zenoh"), base),
        arena=cfg.name,
        file=cfg.file,
    )
    s.finish()
    return r
