"""The ``[vision]`` config section: frame source, detection and tracking knobs.

Every key is read through :class:`arena.config.Section`, so a typo or a bad
value is reported with the file, the dotted key and the allowed range.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from arena.camera_config import camera_model_from_config
from arena.config import ArenaConfig, Section
from arena.models import CameraModel

SOURCE_KINDS = ("camera", "video", "images", "callable")


@dataclass(frozen=True)
class SourceConfig:
    kind: str = "camera"
    device: int | str = 0
    path: str | None = None
    width: int | None = None
    height: int | None = None
    fps: float | None = None
    fourcc: str | None = "MJPG"
    exposure: float | None = None


@dataclass(frozen=True)
class RobotDetectConfig:
    # Height of a Kilobot's top above the table: its image centre is mapped
    # through the camera model on this plane, so parallax is exact.
    z: float = 0.034
    # Robot radius in camera pixels; None: from robots.radius and the camera model.
    radius_px: float | None = None
    # Candidates are found on an image halved until a robot's radius is about
    # this many pixels (never below it), edges are fitted on one halved until
    # the radius is about refine_radius_px: cost hardly depends on resolution.
    detect_radius_px: float = 5.0
    refine_radius_px: float = 8.0
    # Fraction of a robot's outline whose edge pixels must vote for its centre, 0..1.
    min_support: float = 0.35
    # How much darker the PCB ring must be than the board around it, 0..1.
    min_contrast: float = 0.25
    rays: int = 32
    led: bool = True
    led_min: float = 40.0
    led_offset: float = 0.85     # LED distance from the centre in robot radii (real robots: 0.84-0.92)
    # The image robots are found in: "grey" (luminance) or "max" (the
    # brightest channel, where only black things are dark: for footage with
    # coloured ink, overlays or saturated coloured light on the board).
    channel: str = "grey"
    # Robots already tracked are refitted where the tracker expects them and
    # the full search runs on a band of the image that sweeps it every
    # ``sweep_frames`` frames (plus windows around robots not confirmed in
    # place and lost ones); off: the whole image is searched every frame.
    # On by default: it keeps every robot of a packed cluster once found and
    # their identities, where the full search alone loses some (it centres
    # them a little better: dense rms 1.6 mm against 2.1).
    incremental: bool = True
    sweep_frames: int = 8


@dataclass(frozen=True)
class TrackConfig:
    gate: float = 0.025            # metres: largest jump a detection may make from its prediction
    confirm_hits: int = 2
    max_coast: int = 8             # frames a confirmed track is reported without detection
    lost_timeout: float = 10.0     # seconds a lost track waits to be recovered
    recover_gate: float = 0.05     # metres, around the last position of a lost track
    accel_noise: float = 0.05      # m/s^2, white-acceleration process noise
    meas_noise: float = 0.0007     # metres, detection noise (1 sigma)
    min_heading_speed: float = 0.002  # m/s: slower than this, motion gives no heading


@dataclass(frozen=True)
class PartDetectConfig:
    z: float = 0.01                      # height of the part tops carrying the markers
    full_search_every: int = 30          # frames between whole-image ArUco searches while a marker is missing
    contour: bool = True


@dataclass(frozen=True)
class LightDetectConfig:
    # Default: on when the config has a [light] section (a lamp or projector
    # the arena drives), off otherwise -- a plain video reports no light.
    enabled: bool = True
    min_excess: float = 0.05    # lamp gain above the board, relative, for a cell to count


@dataclass(frozen=True)
class BackgroundConfig:
    update_every: int = 5       # frames between running board updates (0: never)
    rate: float = 0.05          # blend factor of one update


@dataclass(frozen=True)
class VisionConfig:
    source: SourceConfig = field(default_factory=SourceConfig)
    robots: RobotDetectConfig = field(default_factory=RobotDetectConfig)
    track: TrackConfig = field(default_factory=TrackConfig)
    parts: PartDetectConfig = field(default_factory=PartDetectConfig)
    light: LightDetectConfig = field(default_factory=LightDetectConfig)
    background: BackgroundConfig = field(default_factory=BackgroundConfig)
    stale_after: float = 0.5     # seconds of capture-to-process latency before a state is stale


def _source(s: Section, cfg: ArenaConfig) -> SourceConfig:
    kind = s.choice("kind", SOURCE_KINDS, "camera")
    dev = s._get("device", 0)
    if isinstance(dev, bool) or not isinstance(dev, (int, str)) or (isinstance(dev, int) and dev < 0):
        raise s.error("device", f"must be a camera index (0, 1, ...) or a device path, got {dev!r}")
    path = s.str("path", None)
    if path is not None and cfg.file and not Path(path).is_absolute():
        path = str(Path(cfg.file).parent / path)
    fourcc = s.str("fourcc", "MJPG")
    if fourcc is not None and fourcc != "" and len(fourcc) != 4:
        raise s.error("fourcc", f"must be a 4-character code such as \"MJPG\" or \"\", got {fourcc!r}")
    r = SourceConfig(
        kind=kind, device=dev, path=path,
        width=s.int("width", cfg.camera.width, min=16, max=16384),
        height=s.int("height", cfg.camera.height, min=16, max=16384),
        fps=s.float("fps", cfg.camera.fps, min=0.1, max=10000.0),
        fourcc=fourcc or None,
        exposure=s.float("exposure", None),
    )
    if kind in ("video", "images") and not path:
        raise s.error("path", f"is required for source kind {kind!r}")
    s.finish()
    return r


def vision_config(cfg: ArenaConfig) -> VisionConfig:
    """Read and check ``[vision]`` of an arena config."""
    s = cfg.section("vision")
    d = RobotDetectConfig()
    rs = s.sub("robots")
    robots = RobotDetectConfig(
        z=rs.float("z", d.z, min=0.0, max=1.0),
        radius_px=rs.float("radius_px", None, min=0.5, max=2000.0),
        detect_radius_px=rs.float("detect_radius_px", d.detect_radius_px, min=3.0, max=100.0),
        refine_radius_px=rs.float("refine_radius_px", d.refine_radius_px, min=4.0, max=200.0),
        min_support=rs.float("min_support", d.min_support, min=0.05, max=1.0),
        min_contrast=rs.float("min_contrast", d.min_contrast, min=0.0, max=1.0),
        rays=rs.int("rays", d.rays, min=8, max=256),
        led=rs.bool("led", d.led),
        led_min=rs.float("led_min", d.led_min, min=0.0, max=255.0),
        led_offset=rs.float("led_offset", d.led_offset, min=0.0, max=1.0),
        channel=rs.choice("channel", ("grey", "max"), d.channel),
        incremental=rs.bool("incremental", d.incremental),
        sweep_frames=rs.int("sweep_frames", d.sweep_frames, min=1, max=1000),
    )
    rs.finish()
    t = TrackConfig()
    ts = s.sub("track")
    track = TrackConfig(
        gate=ts.float("gate", t.gate, min=0.0, min_exclusive=True, max=1.0),
        confirm_hits=ts.int("confirm_hits", t.confirm_hits, min=1, max=100),
        max_coast=ts.int("max_coast", t.max_coast, min=0, max=10000),
        lost_timeout=ts.float("lost_timeout", t.lost_timeout, min=0.0),
        recover_gate=ts.float("recover_gate", t.recover_gate, min=0.0, max=2.0),
        accel_noise=ts.float("accel_noise", t.accel_noise, min=0.0, min_exclusive=True),
        meas_noise=ts.float("meas_noise", t.meas_noise, min=0.0, min_exclusive=True),
        min_heading_speed=ts.float("min_heading_speed", t.min_heading_speed, min=0.0),
    )
    ts.finish()
    p = PartDetectConfig()
    ps = s.sub("parts")
    parts = PartDetectConfig(
        z=ps.float("z", p.z, min=0.0, max=1.0),
        full_search_every=ps.int("full_search_every", p.full_search_every, min=1),
        contour=ps.bool("contour", p.contour),
    )
    ps.finish()
    ls = s.sub("light")
    light = LightDetectConfig(enabled=ls.bool("enabled", "light" in cfg.raw),
                              min_excess=ls.float("min_excess", LightDetectConfig.min_excess, min=0.0, max=10.0))
    ls.finish()
    bs = s.sub("background")
    b = BackgroundConfig()
    background = BackgroundConfig(update_every=bs.int("update_every", b.update_every, min=0),
                                  rate=bs.float("rate", b.rate, min=0.0, max=1.0))
    bs.finish()
    r = VisionConfig(source=_source(s.sub("source"), cfg), robots=robots, track=track, parts=parts, light=light,
                     background=background,
                     stale_after=s.float("stale_after", VisionConfig.stale_after, min=0.0, min_exclusive=True))
    s.finish()
    return r


def camera_model(cfg: ArenaConfig) -> CameraModel:
    """The camera model the tracker maps pixels with (:func:`arena.camera_config.camera_model_from_config`)."""
    return camera_model_from_config(cfg)


