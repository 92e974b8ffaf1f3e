"""Kilobots as pre-rendered sprites pasted into the frame.

A Kilobot seen from above, as real overhead footage shows it (measured on the
real images beside the repository): a black, glossy round PCB (33 mm) that a
camera sees at about a quarter of the board's brightness, with a lighter edge
and a few chips, pads and copper tabs in the band around the battery; three
wire legs whose tips may show at the rim; a coin cell in its holder filling
about 0.7 of the radius -- usually darker than a white board (0.25-0.75 of
it), sometimes glossy and brighter -- crossed by the metal clip, with a
specular spot from the room light; the RGB LED near the rim (0.88 of the
radius), whose light saturates the sensor over a few millimetres, white at
the core, and spills past the outline. Robots differ: the cell's brightness,
the clip's, the LED's colour and brightness, or the LED off
(:class:`RobotLooks`).

Sprites are rendered once per camera scale at 4x resolution for a set of
headings and sub-pixel phases and stored as uint8 ``mul`` / ``add`` planes,
so pasting one is ``roi = roi * mul / 255 + add * gain``: two saturating
OpenCV calls on a view of the frame. The body and the coin cell are separate
sprites, so each robot's cell gets its own brightness through ``gain``; the
clip and the specular spot belong to the body (their brightness is not the
cell's), and the cell sprite leaves them uncovered. ``add`` holds colour /
``ADD_SCALE``, so a highlight brighter than the board fits in uint8.

Pasting is a loop over robots on purpose: measured on 2048 px frames, two
in-place OpenCV calls per robot cost about 13 us, while a numpy gather /
composite / scatter over all robots at once costs about 70 us per robot
(fancy indexing and float temporaries dominate). The loop also composites
touching robots and overlapping shadows exactly, in order.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

# Reflectances (BGR, board white = 1) and layout in metres, robot frame: x forward, y left.
PCB = np.array([0.19, 0.21, 0.19])       # black solder mask, glossy: it reflects the room
PCB_EDGE = np.array([0.42, 0.44, 0.42])  # the board's cut edge and its silkscreen outline
PCB_SHEEN = 0.25                          # relative brightening of the PCB towards the room light
BATTERY = np.array([0.60, 0.60, 0.62])   # a typical cell; each robot's is scaled (RobotLooks.battery)
BATTERY_R = 0.0100                        # CR2032 coin cell
HOLDER_R = 0.0118                         # the holder's rim around it, lit like the cell
BATTERY_C = (-0.0005, 0.0)
CLIP = np.array([0.56, 0.57, 0.58])      # the holder's nickel strap across the cell, to both rims
CLIP_HALF_WIDTH = 0.0020
SPECULAR = 1.9                            # the room light's reflection on the cell, relative to the board
LIGHT_DIR = (-0.55, -0.83)                # image-frame direction (x right, y down) towards the room light
LEG = np.array([0.45, 0.45, 0.43])
LEG_ANGLES = (math.radians(90), math.radians(-90), math.radians(180))
# Parts in the band between holder and rim: (angle deg, centre radius m, tangential and radial
# half sizes m, BGR). Dark chips with tinned pads and tabs between them: at low resolution the
# band reads as dark segments with lighter gaps, as on real robots.
_CHIP, _PAD, _COPPER = (0.05, 0.05, 0.05), (0.50, 0.52, 0.52), (0.22, 0.32, 0.50)
COMPONENTS = ((35, 0.0141, 0.0016, 0.0011, _CHIP), (145, 0.0141, 0.0016, 0.0011, _CHIP),
              (215, 0.0140, 0.0013, 0.0011, _CHIP), (325, 0.0140, 0.0013, 0.0011, _CHIP),
              (62, 0.0142, 0.0009, 0.0019, _PAD), (118, 0.0142, 0.0009, 0.0019, _PAD),
              (250, 0.0143, 0.0008, 0.0017, _PAD), (290, 0.0143, 0.0008, 0.0017, _PAD),
              (168, 0.0143, 0.0010, 0.0008, _COPPER), (192, 0.0143, 0.0010, 0.0008, _COPPER))
LED_OFFSET = 0.0145   # LED centre ahead of the robot centre (0.88 of the radius, as on real robots)
LED_HOUSING_R = 0.0016
LED_HOUSING = np.array([0.80, 0.82, 0.83])
LED_CORE_SIGMA = 0.0020   # m: the saturating core; how far it saturates depends on the LED's brightness
LED_CORE_GAIN = 4.0       # core peak at brightness 1, relative to the white level
LED_HALO_SIGMA = 0.0038   # m: the coloured spill past the robot's edge
PCB_TOP_HEIGHT_FRACTION = 0.85  # the PCB disc (casting the shadow) sits below the battery top
ADD_SCALE = 2.0           # body and cell ``add`` planes hold colour / ADD_SCALE (highlights above 1)
# Kilobot LED colours a swarm shows (RGB).
LED_PALETTE = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1], [1, 1, 1], [1, 0, 1], [0, 1, 1], [1, 1, 0]], float)


class RobotLooks:
    """Per-robot appearance, fixed by robot id and seed: the coin cell's
    reflectance (0.25-0.75 for most, 1.0-1.4 for a glossy one), the clip's
    brightness, the LED's brightness (0.4-1.6) and, for a share ``led_mix``
    of the swarm, another LED colour than the one asked for, or (``led_off``)
    none at all.

    ``variation = False`` gives every robot the same look (the configured
    LED colour, a mid-grey cell)."""

    def __init__(self, seed: int, variation: bool = True, led_mix: float = 0.5, led_off: float = 0.1):
        self.seed, self.variation, self.led_mix, self.led_off = int(seed), bool(variation), led_mix, led_off
        self._n = 0
        self._battery = np.zeros(0)
        self._body = np.zeros(0)
        self._led_gain = np.zeros(0)
        self._led_rgb = np.zeros((0, 3))
        self._own = np.zeros(0, bool)

    def _grow(self, n: int):
        if n <= self._n:
            return
        n = max(n, 2 * self._n, 64)
        rng = np.random.default_rng([self.seed, 7])
        glossy = rng.random(n) < 0.15
        self._battery = np.where(glossy, rng.uniform(1.0, 1.4, n), rng.uniform(0.25, 0.75, n))
        # In steps of 0.1: the glow sprites are cached per colour, and a swarm shows a few brightnesses.
        self._led_gain = np.round(rng.uniform(0.4, 1.6, n), 1)
        u = rng.random(n)
        self._own = u >= self.led_mix + self.led_off
        self._led_rgb = LED_PALETTE[rng.integers(0, len(LED_PALETTE), n)]
        self._led_rgb[u < self.led_off] = 0.0
        # The body's brightness (the clip's tarnish, the PCB's gloss): a milder spread.
        self._body = rng.uniform(0.8, 1.2, n)
        self._n = n

    def battery(self, ids: np.ndarray) -> np.ndarray:
        """Coin-cell reflectance per robot (board white = 1)."""
        ids = np.asarray(ids, np.int64)
        if not self.variation or len(ids) == 0:
            return np.full(len(ids), float(BATTERY.mean()))
        self._grow(int(ids.max()) + 1)
        return self._battery[np.clip(ids, 0, None)]

    def body(self, ids: np.ndarray) -> np.ndarray:
        """Relative brightness of each robot's body (PCB, clip, parts); 1 without variation."""
        ids = np.asarray(ids, np.int64)
        if not self.variation or len(ids) == 0:
            return np.ones(len(ids))
        self._grow(int(ids.max()) + 1)
        return self._body[np.clip(ids, 0, None)]

    def led(self, ids: np.ndarray, rgb: np.ndarray) -> np.ndarray:
        """LED colour x brightness per robot (RGB, may exceed 1), from the
        twin's colours ``rgb`` (N, 3)."""
        ids = np.asarray(ids, np.int64)
        rgb = np.asarray(rgb, float).reshape(len(ids), 3)
        if not self.variation or len(ids) == 0:
            return rgb
        self._grow(int(ids.max()) + 1)
        i = np.clip(ids, 0, None)
        on = rgb.max(1, keepdims=True) > 0
        col = np.where(self._own[i, None], rgb, self._led_rgb[i] * on)
        return col * self._led_gain[i, None]


@dataclass
class SpriteBank:
    """Sprites of one kind: uint8 planes (n_scale, n_head, n_sub, n_sub, S, S, C)."""
    mul: np.ndarray | None   # 255 * (1 - coverage), per channel
    add: np.ndarray | None   # 255 * premultiplied colour / add_scale (reflectance, or emission profiles)
    size: int
    centre: int              # sprite pixel holding the object centre at phase 0
    n_sub: int
    add_scale: float = 1.0   # paste with gain x add_scale


def _disc(X, Y, cx, cy, r, aa):
    """Antialiased disc coverage from signed distance (aa = half-width of the edge)."""
    d = np.hypot(X - cx, Y - cy) - r
    return np.clip(0.5 - d / (2 * aa), 0, 1)


def _box(X, Y, cx, cy, hx, hy, aa):
    return np.clip(0.5 - (np.abs(X - cx) - hx) / (2 * aa), 0, 1) * np.clip(0.5 - (np.abs(Y - cy) - hy) / (2 * aa), 0, 1)


def _strap(X, Y, radius, aa):
    """The clip's coverage: across the cell to solder tabs near both rims, a little ahead of the centre."""
    return _box(X, Y, BATTERY_C[0] + 0.0008, BATTERY_C[1], CLIP_HALF_WIDTH, radius - 0.0022, aa)


def _specular(X, Y, IX, IY, aa):
    """The room light's reflection on the cell's face: fixed in the image (IX, IY),
    a little towards the light, on the cell only (X, Y robot frame); metres."""
    lx, ly = LIGHT_DIR
    d2 = (IX - 0.0022 * lx) ** 2 + (IY - 0.0022 * ly) ** 2
    return 0.9 * np.exp(-d2 / (2 * 0.0010 ** 2)) * _disc(X, Y, BATTERY_C[0], BATTERY_C[1], BATTERY_R, aa)


def _towards_light(IX, IY, r):
    """-1..1 across a disc of radius r: how far a point lies towards the room light."""
    return np.clip((IX * LIGHT_DIR[0] + IY * LIGHT_DIR[1]) / r, -1, 1)


def _robot_layers(X, Y, radius, aa):
    """Premultiplied BGR + alpha of a Kilobot's body in the robot frame (X, Y in
    metres): PCB, parts, legs and clip (the cell is its own sprite; the room
    light's sheen and highlight are added per heading by :func:`_body_light`)."""
    a_pcb = _disc(X, Y, 0, 0, radius, aa)
    rr = np.hypot(X, Y)
    col = PCB + (PCB_EDGE - PCB) * np.clip((rr - (radius - 0.0010)) / 0.0008, 0, 1)[..., None]
    # Pin headers at the rear, chips, pads and copper tabs in the band around the holder.
    parts = [((-0.0135, 0.0035), (0.0012, 0.0020), 0.0, _CHIP), ((-0.0135, -0.0035), (0.0012, 0.0020), 0.0, _CHIP)]
    for ang, rad, hl, hw, c in COMPONENTS:
        a = math.radians(ang)
        parts.append(((rad * math.cos(a), rad * math.sin(a)), (hw, hl), a, c))
    for (cx, cy), (hx, hy), a, c in parts:
        ca, sa = math.cos(a), math.sin(a)
        m = _box((X - cx) * ca + (Y - cy) * sa, -(X - cx) * sa + (Y - cy) * ca, 0.0, 0.0, hx, hy, aa)[..., None]
        col = col * (1 - m) + np.array(c) * m
    # Wire legs, bent out from under the PCB: short thin tips past the rim.
    a_leg = np.zeros(X.shape)
    for ang in LEG_ANGLES:
        ca, sa = math.cos(ang), math.sin(ang)
        along = X * ca + Y * sa
        across = -X * sa + Y * ca
        a_leg = np.maximum(a_leg, _box(along, across, radius - 0.0005, 0.0, 0.0015, 0.00035, aa))
    m = a_leg[..., None] * (1 - a_pcb[..., None] * 0.3)
    col = col * (1 - m) + LEG * m
    # Under the cell a typical cell's grey, so the edges of what shows through it (clip,
    # highlight) do not fringe dark; then the clip, with a brighter ridge along it.
    a_cell = _disc(X, Y, BATTERY_C[0], BATTERY_C[1], HOLDER_R, aa)[..., None]
    col = col * (1 - a_cell) + BATTERY * a_cell
    ridge = 1 + 0.10 * np.exp(-((X - BATTERY_C[0] - 0.0008) / (0.5 * CLIP_HALF_WIDTH)) ** 2)
    ms = _strap(X, Y, radius, aa)[..., None]
    col = col * (1 - ms) + (CLIP * ridge[..., None]) * ms
    # The LED's diffuser (its glow is added after the light, see build_led_sprites).
    m = _disc(X, Y, LED_OFFSET, 0.0, LED_HOUSING_R, aa)[..., None]
    col = col * (1 - m) + LED_HOUSING * m
    alpha = np.maximum(a_pcb, a_leg)
    return np.concatenate([col * alpha[..., None], alpha[..., None]], -1)


def _body_light(img, X, Y, IX, IY, radius, aa):
    """The room light on a body sprite (premultiplied BGRA, in place): the
    PCB's sheen towards the light and the specular spot on the cell."""
    img[..., :3] *= (1 + PCB_SHEEN * _towards_light(IX, IY, radius))[..., None]
    w = _specular(X, Y, IX, IY, aa)[..., None]
    img[..., :3] = img[..., :3] * (1 - w) + SPECULAR * w * img[..., 3:4]
    return img


def _battery_layers(X, Y, radius, aa):
    """Premultiplied BGR + alpha of the coin cell and its holder's rim in the
    robot frame, reflectance about 1 (scaled per robot when pasted); clear
    where the clip shows through."""
    bx, by = BATTERY_C
    a_cell = _disc(X, Y, bx, by, HOLDER_R, aa)
    # The cell's crimped edge and the holder's rim a little darker.
    rc = np.hypot(X - bx, Y - by)
    edge = np.clip((rc - (BATTERY_R - 0.0010)) / 0.0010, 0, 1) * (rc < BATTERY_R + 0.0003)
    v = (1 - 0.25 * edge) * np.where(rc > BATTERY_R, 0.85, 1.0)
    col = v[..., None] * np.array([0.96, 1.0, 1.0])
    alpha = a_cell * (1 - _strap(X, Y, radius, aa))
    return np.concatenate([col * alpha[..., None], alpha[..., None]], -1)


def _battery_light(img, X, Y, IX, IY, radius, aa):
    """The room light on a cell sprite (in place): brighter towards the light,
    and clear where the body's specular spot shows through."""
    img[..., :3] *= (1 + 0.12 * _towards_light(IX, IY, BATTERY_R))[..., None]
    img *= 1 - _specular(X, Y, IX, IY, aa)[..., None]
    return img


def _supersampling(n_sub):
    """Hi-res samples per pixel: at least 4, a multiple of the sub-pixel phases."""
    return n_sub * max(1, math.ceil(4 / n_sub))


def _bank(render_hi, size, n_sub, headings, blur_px, channels):
    """Render ``render_hi(X, Y, angle)`` on a 4x grid per heading; cut sub-pixel phases by slicing."""
    ss = _supersampling(n_sub)
    c = size // 2
    M = size * ss + 2 * ss
    mc = c * ss + (ss - 1) / 2 + ss  # hi-res pixel of the sprite centre at phase 0
    g = (np.arange(M) - mc) / ss      # low-res pixel units
    X, Y = np.meshgrid(g, g)
    out = np.empty((len(headings), n_sub, n_sub, size, size, channels), np.float32)
    for hi, ang in enumerate(headings):
        img = render_hi(X, Y, ang).astype(np.float32)
        if blur_px > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur_px * ss)
        for sy in range(n_sub):
            for sx in range(n_sub):
                oy, ox = ss - sy * (ss // n_sub), ss - sx * (ss // n_sub)
                cut = np.ascontiguousarray(img[oy:oy + size * ss, ox:ox + size * ss])
                small = cv2.resize(cut, (size, size), interpolation=cv2.INTER_AREA)
                out[hi, sy, sx] = small.reshape(size, size, channels)
    return out, c


def _u8(x):
    return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)


def _cropped(bank: SpriteBank) -> SpriteBank:
    """Drop border rows/columns that change no pixel in any variant (after rounding to uint8)."""
    used = np.zeros((bank.size, bank.size), bool)
    if bank.mul is not None:
        used |= (bank.mul < 255).reshape(-1, bank.size, bank.size, 3).any(axis=(0, 3))
    if bank.add is not None:
        used |= (bank.add > 0).reshape(-1, bank.size, bank.size, 3).any(axis=(0, 3))
    rows, cols = np.flatnonzero(used.any(1)), np.flatnonzero(used.any(0))
    if len(rows) == 0:
        return bank
    lo = int(min(rows[0], cols[0]))
    hi = int(max(rows[-1], cols[-1])) + 1
    sl = (Ellipsis, slice(lo, hi), slice(lo, hi), slice(None))
    return SpriteBank(None if bank.mul is None else np.ascontiguousarray(bank.mul[sl]),
                      None if bank.add is None else np.ascontiguousarray(bank.add[sl]),
                      hi - lo, bank.centre - lo, bank.n_sub, bank.add_scale)


def _oriented_bank(scales_px_per_m, size, n_head, n_sub, blur_px, layers, light, extent, add_scale=1.0):
    """Sprites of a robot-frame drawing for every scale x heading x phase.

    ``layers(X, Y, aa)`` (robot frame, metres, within ``extent`` of the centre)
    is drawn once per scale on the 4x grid and turned to each heading by
    resampling; ``light(img, X, Y, IX, IY, aa)`` then adds what stays fixed in
    the image (the room light), with (IX, IY) in the image frame."""
    heads = 2 * np.pi * np.arange(n_head) / n_head
    ss = _supersampling(n_sub)
    banks = []
    for s in scales_px_per_m:
        step = 1.0 / (ss * s)
        n = 2 * int(math.ceil(extent / step)) + 5
        g = (np.arange(n) - (n - 1) / 2) * step
        base = np.ascontiguousarray(layers(*np.meshgrid(g, g), 0.5 * step), np.float32)

        def render(X, Y, ang, s=s, base=base, g0=g[0], step=step):
            # Image heading angle ang (x right, y down): robot forward along it, left at ang - 90 deg.
            ca, sa = math.cos(ang), math.sin(ang)
            fx = (X * ca + Y * sa) / s
            lx = (X * sa - Y * ca) / s
            img = cv2.remap(base, ((fx - g0) / step).astype(np.float32), ((lx - g0) / step).astype(np.float32),
                            cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
            return light(img, fx, lx, X / s, Y / s, 0.5 * step)
        b, c = _bank(render, size, n_sub, heads, blur_px, 4)
        banks.append(b)
    full = np.stack(banks)  # (n_scale, n_head, sy, sx, size, size, 4)
    mul = _u8(np.repeat(1.0 - full[..., 3:4], 3, -1))
    return _cropped(SpriteBank(mul, _u8(full[..., :3] / add_scale), size, c, n_sub, add_scale))


def build_robot_sprites(scales_px_per_m, radius, n_head, n_sub, blur_px) -> SpriteBank:
    """Body sprites (PCB, parts, legs, clip, specular spot) for every scale x heading x phase."""
    size = int(math.ceil(2 * (radius + 0.0015) * max(scales_px_per_m) + 6 * blur_px + 4)) | 1
    return _oriented_bank(scales_px_per_m, size, n_head, n_sub, blur_px,
                          lambda X, Y, aa: _robot_layers(X, Y, radius, aa),
                          lambda img, X, Y, IX, IY, aa: _body_light(img, X, Y, IX, IY, radius, aa),
                          radius + 0.0012, ADD_SCALE)


def build_battery_sprites(scales_px_per_m, radius, n_head, n_sub, blur_px) -> SpriteBank:
    """Coin-cell sprites (reflectance about 1, so a robot's own is its paste
    gain) for every scale x heading x phase."""
    size = int(math.ceil(2 * HOLDER_R * max(scales_px_per_m) + 6 * blur_px + 4)) | 1
    return _oriented_bank(scales_px_per_m, size, n_head, n_sub, blur_px,
                          lambda X, Y, aa: _battery_layers(X, Y, radius, aa),
                          lambda img, X, Y, IX, IY, aa: _battery_light(img, X, Y, IX, IY, radius, aa),
                          HOLDER_R + 0.0005, ADD_SCALE)


def build_shadow_sprites(scales_px_per_m, radius, softness_m, strength, n_sub, blur_px) -> SpriteBank:
    """Soft disc shadows (multiplicative only) per scale x phase."""
    big = max(scales_px_per_m)
    soft_px = softness_m * big
    size = int(math.ceil(2 * radius * big + 6 * math.hypot(soft_px, blur_px) + 4)) | 1
    banks = []
    for s in scales_px_per_m:
        sig = math.hypot(softness_m * s, blur_px)

        def render(X, Y, ang, s=s):
            return _disc(X, Y, 0, 0, radius * s, 0.3)[..., None]
        b, c = _bank(render, size, n_sub, [0.0], sig, 1)
        banks.append(b)
    full = np.stack(banks)
    return _cropped(SpriteBank(_u8(np.repeat(1.0 - strength * full, 3, -1)), None, size, c, n_sub))


def build_led_sprites(scale_px_per_m, n_sub, blur_px) -> tuple[SpriteBank, np.ndarray]:
    """LED diffuser housing (reflective sprite) and its glow profiles.

    Returns the housing bank and glow (n_sub, n_sub, S, S, 2) float32 [core, halo]
    on the same footprint; the glow is coloured per robot when pasted. (The
    body sprites draw the housing themselves; the bank places the glow.)
    """
    s = scale_px_per_m
    size = int(math.ceil(2 * 2.6 * LED_HALO_SIGMA * s + 4 * blur_px + 3)) | 1

    def render(X, Y, ang):
        a = _disc(X, Y, 0, 0, LED_HOUSING_R * s, 0.3)
        r2 = (X * X + Y * Y) / (s * s)
        core = np.exp(-r2 / (2 * LED_CORE_SIGMA ** 2))
        halo = np.exp(-r2 / (2 * LED_HALO_SIGMA ** 2))
        return np.stack([a * LED_HOUSING[0], a * LED_HOUSING[1], a * LED_HOUSING[2], a, core, halo], -1)

    b, c = _bank(render, size, n_sub, [0.0], blur_px, 6)
    b = b[None]
    bank = SpriteBank(_u8(np.repeat(1.0 - b[..., 3:4], 3, -1)), _u8(b[..., :3]), size, c, n_sub)
    return bank, np.ascontiguousarray(b[0, 0, ..., 4:6])


def placement(px: np.ndarray, sprites: SpriteBank) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Pixel positions (N, 2) -> paste corners (x, y) and sub-pixel phases (sx, sy)."""
    n = sprites.n_sub
    q = np.rint(np.nan_to_num(px) * n).astype(np.int64)
    base = np.floor_divide(q, n)
    phase = q - base * n
    return base[:, 0] - sprites.centre, base[:, 1] - sprites.centre, phase[:, 0], phase[:, 1]


def paste(img: np.ndarray, x: int, y: int, mul: np.ndarray | None, add: np.ndarray | None, gain: float = 1.0):
    """``img = img * mul / 255 + add * gain / 255`` over the sprite at corner (x, y), clipped to the image."""
    S = (mul if mul is not None else add).shape[0]
    H, W = img.shape[:2]
    x0, y0 = max(x, 0), max(y, 0)
    x1, y1 = min(x + S, W), min(y + S, H)
    if x1 <= x0 or y1 <= y0:
        return
    roi = img[y0:y1, x0:x1]
    if x0 != x or y0 != y or x1 != x + S or y1 != y + S:
        sl = (slice(y0 - y, y1 - y), slice(x0 - x, x1 - x))
        mul = None if mul is None else mul[sl]
        add = None if add is None else add[sl]
    if mul is not None:
        cv2.multiply(roi, mul, dst=roi, scale=1.0 / 255.0)
    if add is not None:
        cv2.addWeighted(roi, 1.0, add, gain / 255.0, 0.0, dst=roi)
