"""Kilobots as pre-rendered sprites pasted into the frame.

A Kilobot seen from above, as real overhead footage shows it: a black round
PCB (33 mm) with a slightly lighter edge, three wire legs that may show at
the rim, a few components, a coin cell held by a metal clip -- the cell
usually darker than a white board, sometimes glossy and brighter -- and an
RGB LED near the rim whose glow spills past the edge. Robots differ: the
cell's brightness, the LED's colour and brightness, or the LED off
(:class:`RobotLooks`).

Sprites are rendered once per camera scale at 4x resolution for a set of
headings and sub-pixel phases and stored as uint8 ``mul`` / ``add`` planes,
so pasting one is ``roi = roi * mul / 255 + add * gain``: two saturating
OpenCV calls on a view of the frame. The body and the coin cell are separate
sprites, so each robot's cell gets its own brightness through ``gain``.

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

# Reflectances (BGR, board white = 1) and layout in metres, robot frame: x forward.
PCB = np.array([0.05, 0.055, 0.05])
PCB_EDGE = np.array([0.13, 0.14, 0.13])
BATTERY = np.array([0.60, 0.60, 0.62])   # a typical cell; each robot's is scaled (RobotLooks.battery)
CLIP = np.array([0.80, 0.80, 0.78])      # the holder's metal strap, relative to the cell
LEG = np.array([0.45, 0.45, 0.43])
BATTERY_R = 0.0100
BATTERY_C = (-0.0015, 0.0)
LEG_ANGLES = (math.radians(90), math.radians(-90), math.radians(180))
LED_OFFSET = 0.0125   # LED centre ahead of the robot centre
LED_HOUSING_R = 0.0018
LED_HOUSING = np.array([0.80, 0.82, 0.83])
PCB_TOP_HEIGHT_FRACTION = 0.85  # the PCB disc (casting the shadow) sits below the battery top
# Kilobot LED colours a swarm shows (RGB).
LED_PALETTE = np.array([[0, 1, 0], [1, 0, 0], [0, 0, 1], [1, 1, 1], [1, 0, 1], [0, 1, 1], [1, 1, 0]], float)


class RobotLooks:
    """Per-robot appearance, fixed by robot id and seed: the coin cell's
    brightness (reflectance; 0.35-0.75 for most, 1.0-1.4 for a glossy one),
    the LED's brightness and, for a share of the swarm, its colour (or off).

    ``variation = False`` gives every robot the same look (the configured
    LED colour, a mid-grey cell)."""

    def __init__(self, seed: int, variation: bool = True, led_mix: float = 0.5, led_off: float = 0.1):
        self.seed, self.variation, self.led_mix, self.led_off = int(seed), bool(variation), led_mix, led_off
        self._n = 0
        self._battery = np.zeros(0)
        self._led_gain = np.zeros(0)
        self._led_rgb = np.zeros((0, 3))
        self._own = np.zeros(0, bool)

    def _grow(self, n: int):
        if n <= self._n:
            return
        n = max(n, 2 * self._n, 64)
        rng = np.random.default_rng([self.seed, 7])
        glossy = rng.random(n) < 0.15
        self._battery = np.where(glossy, rng.uniform(1.0, 1.4, n), rng.uniform(0.35, 0.75, n))
        self._led_gain = rng.uniform(0.5, 1.6, n)
        u = rng.random(n)
        self._own = u >= self.led_mix + self.led_off
        self._led_rgb = LED_PALETTE[rng.integers(0, len(LED_PALETTE), n)]
        self._led_rgb[u < self.led_off] = 0.0
        self._n = n

    def battery(self, ids: np.ndarray) -> np.ndarray:
        """Coin-cell reflectance per robot (board white = 1)."""
        ids = np.asarray(ids, np.int64)
        if not self.variation or len(ids) == 0:
            return np.full(len(ids), float(BATTERY.mean()))
        self._grow(int(ids.max()) + 1)
        return self._battery[np.clip(ids, 0, None)]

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
    add: np.ndarray | None   # 255 * premultiplied colour (reflectance, or emission profiles)
    size: int
    centre: int              # sprite pixel holding the object centre at phase 0
    n_sub: int


def _disc(X, Y, cx, cy, r, aa):
    """Antialiased disc coverage from signed distance (aa = half-width of the edge)."""
    d = np.hypot(X - cx, Y - cy) - r
    return np.clip(0.5 - d / (2 * aa), 0, 1)


def _box(X, Y, cx, cy, hx, hy, aa):
    return np.clip(0.5 - (np.abs(X - cx) - hx) / (2 * aa), 0, 1) * np.clip(0.5 - (np.abs(Y - cy) - hy) / (2 * aa), 0, 1)


def _robot_layers(X, Y, radius, aa):
    """Premultiplied BGR + alpha of a Kilobot's body (no coin cell), robot frame coordinates (m)."""
    a_pcb = _disc(X, Y, 0, 0, radius, aa)
    rr = np.hypot(X, Y)
    col = PCB + (PCB_EDGE - PCB) * np.clip((rr - (radius - 0.0010)) / 0.0010, 0, 1)[..., None]
    col = col * np.ones(X.shape + (3,))
    # Components: two dark pin headers at the rear, small chips either side, pads.
    for cx, cy, hx, hy, c in ((-0.0135, 0.0035, 0.0012, 0.0022, 0.02), (-0.0135, -0.0035, 0.0012, 0.0022, 0.02),
                              (0.002, 0.0128, 0.0018, 0.0012, 0.20), (0.002, -0.0128, 0.0018, 0.0012, 0.20),
                              (0.0105, 0.0062, 0.0008, 0.0008, 0.40), (0.0105, -0.0062, 0.0008, 0.0008, 0.40),
                              (-0.006, 0.0125, 0.0006, 0.0009, 0.55), (-0.006, -0.0125, 0.0006, 0.0009, 0.55)):
        m = _box(X, Y, cx, cy, hx, hy, aa)[..., None]
        col = col * (1 - m) + c * m
    # Wire legs, bent out from under the PCB: short thin tips past the rim.
    a_leg = np.zeros(X.shape)
    for ang in LEG_ANGLES:
        ca, sa = math.cos(ang), math.sin(ang)
        along = X * ca + Y * sa
        across = -X * sa + Y * ca
        a_leg = np.maximum(a_leg, _box(along, across, radius - 0.0005, 0.0, 0.0015, 0.00035, aa))
    m = a_leg[..., None] * (1 - a_pcb[..., None] * 0.3)
    col = col * (1 - m) + LEG * m
    alpha = np.maximum(a_pcb, a_leg)
    return np.concatenate([col * alpha[..., None], alpha[..., None]], -1)


def _battery_layers(X, Y, aa):
    """Premultiplied BGR + alpha of the coin cell and its clip, reflectance
    about 1 (scaled per robot when pasted)."""
    bx, by = BATTERY_C
    mb = _disc(X, Y, bx, by, BATTERY_R, aa)
    # Room light: brighter towards one side, a darker rim, a small specular spot.
    shade = 0.9 + 0.2 * np.clip(((X - bx) * 0.6 - (Y - by) * 0.8) / BATTERY_R, -1, 1)
    rim = np.clip((np.hypot(X - bx, Y - by) - (BATTERY_R - 0.0012)) / 0.0012, 0, 1)
    spec = 0.5 * np.exp(-((X - bx - 0.002) ** 2 + (Y - by + 0.0025) ** 2) / (2 * 0.0011 ** 2))
    v = shade * (1 - 0.45 * rim) + spec
    col = np.repeat(v[..., None], 3, -1) * np.array([0.97, 1.0, 1.02])
    # The holder's strap across the cell.
    ms = (_box(X, Y, bx + 0.001, by, BATTERY_R * 0.9, 0.0017, aa) * mb)[..., None]
    col = col * (1 - ms) + CLIP * ms
    return np.concatenate([col * mb[..., None], mb[..., None]], -1)


def _bank(render_hi, size, n_sub, headings, blur_px, channels):
    """Render ``render_hi(X, Y, angle)`` on a 4x grid per heading; cut sub-pixel phases by slicing."""
    ss = n_sub * max(1, math.ceil(4 / n_sub))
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
                      hi - lo, bank.centre - lo, bank.n_sub)


def _oriented_bank(scales_px_per_m, size, n_head, n_sub, blur_px, layers):
    heads = 2 * np.pi * np.arange(n_head) / n_head
    banks = []
    for s in scales_px_per_m:
        def render(X, Y, ang, s=s):
            # Image heading angle ang (x right, y down): robot forward along it, left at ang - 90 deg.
            ca, sa = math.cos(ang), math.sin(ang)
            fx = (X * ca + Y * sa) / s
            lx = (X * sa - Y * ca) / s
            return layers(fx, lx, 0.5 / (4 * s))
        b, c = _bank(render, size, n_sub, heads, blur_px, 4)
        banks.append(b)
    full = np.stack(banks)  # (n_scale, n_head, sy, sx, size, size, 4)
    mul = _u8(np.repeat(1.0 - full[..., 3:4], 3, -1))
    return _cropped(SpriteBank(mul, _u8(full[..., :3]), size, c, n_sub))


def build_robot_sprites(scales_px_per_m, radius, n_head, n_sub, blur_px) -> SpriteBank:
    """Body sprites (PCB, components, legs) for every scale x heading x phase."""
    size = int(math.ceil(2 * (radius + 0.0015) * max(scales_px_per_m) + 6 * blur_px + 4)) | 1
    return _oriented_bank(scales_px_per_m, size, n_head, n_sub, blur_px,
                          lambda X, Y, aa: _robot_layers(X, Y, radius, aa))


def build_battery_sprites(scales_px_per_m, radius, n_head, n_sub, blur_px) -> SpriteBank:
    """Coin-cell sprites (reflectance about 1, so a robot's own is its paste
    gain) for every scale x heading x phase."""
    size = int(math.ceil(2 * radius * max(scales_px_per_m) + 6 * blur_px + 4)) | 1
    return _oriented_bank(scales_px_per_m, size, n_head, n_sub, blur_px, _battery_layers)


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
    on the same footprint; the glow is coloured per robot when pasted.
    """
    s = scale_px_per_m
    halo_m = 0.0035
    size = int(math.ceil(2 * 2.6 * halo_m * s + 4 * blur_px + 3)) | 1

    def render(X, Y, ang):
        a = _disc(X, Y, 0, 0, LED_HOUSING_R * s, 0.3)
        r2 = (X * X + Y * Y) / (s * s)
        core = np.exp(-r2 / (2 * (0.0011 ** 2)))
        halo = np.exp(-r2 / (2 * (halo_m ** 2)))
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
