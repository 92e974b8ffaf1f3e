"""What the synthetic camera puts into a frame besides the scene: the ``[render]`` section.

Every effect a real overhead camera shows can be turned down or off here, so a
test can start from a clean frame and add one nuisance at a time.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from arena.config import ArenaConfig, Section


PATTERNS = ("none", "specks", "stripes", "checker")


@dataclass(frozen=True)
class RenderOptions:
    # Board and room light (static, precomputed once per camera model).
    board_brightness: float = 0.78       # whiteboard reflectance x exposure, 1 = white level
    vignetting: float = 0.35             # relative darkening at the image corners
    illumination_gradient: float = 0.15  # brightness change across the table (peak to peak)
    illumination_direction_deg: float = 30.0
    glare: float = 0.25                  # a broad specular patch from the room lights
    clutter: bool = True                 # cables, tape, pens at the board edges
    # Soft shadows of robots and parts, thrown to one side by the room lights.
    shadows: bool = True
    shadow_strength: float = 0.35
    shadow_direction_deg: float = -50.0  # table-frame direction the shadows fall towards
    shadow_length: float = 0.25          # horizontal offset per metre of object height
    shadow_softness: float = 0.004       # metres (penumbra sigma)
    # Objects.
    robot_height: float = 0.034          # top of a Kilobot above the table
    part_height: float = 0.01            # top face of the parts above the table
    marked_parts: bool = True            # draw the ArUco markers of parts that have one
    marker_size: float = 0.0             # marker side in metres; 0 = fit to the part
    led_brightness: float = 1.0
    # Robots differ as real ones do: coin cells darker or brighter than the
    # board, LED brightness; led_mix of them show another LED colour than
    # the configured one, led_off none at all.
    robot_variation: bool = True
    led_mix: float = 0.5
    led_off: float = 0.05
    # A pattern projected onto the board (and the robots): none, specks, stripes, checker.
    pattern: str = "none"
    pattern_contrast: float = 0.3      # relative brightness swing of the pattern
    pattern_scale: float = 0.03        # metres: speck spacing, stripe or checker period
    # The light source.
    light_gain: float = 0.5              # relative brightening at the spot centre, intensity 1
    # Sensor and optics.
    blur: float = 0.6                    # optical blur sigma in pixels
    motion_blur: bool = True
    exposure: float = 0.01               # seconds; motion blur = velocity x exposure
    noise_sigma: float = 2.0             # grey levels
    jpeg_quality: int = 0                # 0 = no JPEG round trip
    distortion: bool = True              # false renders with the model's distortion zeroed
    # Quality knobs of the sprite renderer.
    headings: int = 32
    subpixel: int = 4
    # The board (taken from [table], not from [render]).
    table_width: float = 1.2
    table_height: float = 0.9

    @classmethod
    def from_section(cls, sec: Section, **overrides) -> "RenderOptions":
        """Read ``[render]``; an unknown key raises ConfigError naming it."""
        d = cls()
        unit = dict(min=0.0, max=1.0)
        o = dict(
            board_brightness=sec.float("board_brightness", d.board_brightness, min=0.05, max=1.0),
            vignetting=sec.float("vignetting", d.vignetting, **unit),
            illumination_gradient=sec.float("illumination_gradient", d.illumination_gradient, **unit),
            illumination_direction_deg=sec.float("illumination_direction_deg", d.illumination_direction_deg),
            glare=sec.float("glare", d.glare, **unit),
            clutter=sec.bool("clutter", d.clutter),
            shadows=sec.bool("shadows", d.shadows),
            shadow_strength=sec.float("shadow_strength", d.shadow_strength, **unit),
            shadow_direction_deg=sec.float("shadow_direction_deg", d.shadow_direction_deg),
            shadow_length=sec.float("shadow_length", d.shadow_length, min=0.0, max=3.0),
            shadow_softness=sec.float("shadow_softness", d.shadow_softness, min=0.0, max=0.05),
            robot_height=sec.float("robot_height", d.robot_height, min=0.0, max=0.5),
            part_height=sec.float("part_height", d.part_height, min=0.0, max=0.5),
            marked_parts=sec.bool("marked_parts", d.marked_parts),
            marker_size=sec.float("marker_size", d.marker_size, min=0.0, max=1.0),
            led_brightness=sec.float("led_brightness", d.led_brightness, min=0.0, max=4.0),
            robot_variation=sec.bool("robot_variation", d.robot_variation),
            led_mix=sec.float("led_mix", d.led_mix, **unit),
            led_off=sec.float("led_off", d.led_off, **unit),
            pattern=sec.choice("pattern", PATTERNS, d.pattern),
            pattern_contrast=sec.float("pattern_contrast", d.pattern_contrast, **unit),
            pattern_scale=sec.float("pattern_scale", d.pattern_scale, min=0.002, max=1.0),
            light_gain=sec.float("light_gain", d.light_gain, min=0.0, max=4.0),
            blur=sec.float("blur", d.blur, min=0.0, max=10.0),
            motion_blur=sec.bool("motion_blur", d.motion_blur),
            exposure=sec.float("exposure", d.exposure, min=0.0, max=1.0),
            noise_sigma=sec.float("noise_sigma", d.noise_sigma, min=0.0, max=50.0),
            jpeg_quality=sec.int("jpeg_quality", d.jpeg_quality, min=0, max=100),
            distortion=sec.bool("distortion", d.distortion),
            headings=sec.int("headings", d.headings, min=4, max=360),
            subpixel=sec.int("subpixel", d.subpixel, min=1, max=8),
        )
        sec.finish()
        o.update(overrides)
        return cls(**o)

    @classmethod
    def from_config(cls, cfg: ArenaConfig) -> "RenderOptions":
        return cls.from_section(cfg.section("render"), table_width=cfg.table.width, table_height=cfg.table.height)

    def replace(self, **kw) -> "RenderOptions":
        return replace(self, **kw)

    @property
    def shadow_dir(self) -> tuple[float, float]:
        a = math.radians(self.shadow_direction_deg)
        return math.cos(a), math.sin(a)

    @classmethod
    def clean(cls, **kw) -> "RenderOptions":
        """No nuisances: flat light, no shadows, clutter, blur or noise; every robot alike."""
        base = dict(vignetting=0.0, illumination_gradient=0.0, glare=0.0, clutter=False, shadows=False,
                    blur=0.0, motion_blur=False, noise_sigma=0.0, jpeg_quality=0, robot_variation=False)
        base.update(kw)
        return cls(**base)


RENDER_KEYS = tuple(f.name for f in fields(RenderOptions) if f.name not in ("table_width", "table_height"))
