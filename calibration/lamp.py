"""Pan-tilt lamp geometry from a sweep: set angles, find the spot, fit LampModel.

Gauge: turning the lamp about its own pan axis and shifting the pan zero by the
same angle give the same beams, so ``pan_offset_deg`` stays at its nominal
value and the mount orientation (yaw, pitch, roll) takes up the difference.
Likewise a negative tilt scale with the lamp turned half a revolution is the
same lamp; fits are reported with a positive tilt scale.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Callable, Sequence

import cv2
import numpy as np
from scipy.optimize import least_squares

from arena.models import CameraModel, LampModel, _euler_zyx

from .config import LampCalConfig
from .errors import CalibrationRefused
from .targets import to_gray


@dataclass
class SpotObservation:
    pan: float
    tilt: float
    xy: np.ndarray | None       # table metres; None: no spot seen
    peak: float = 0.0           # grey levels above the dark frame
    reason: str = ""


def detect_spot(frame: np.ndarray, dark: np.ndarray, camera: CameraModel, *, min_contrast: float = 20.0,
                level: float = 0.5, min_area_px: int = 6) -> SpotObservation:
    """The lamp spot's centre on the table, or the reason there is none.

    The spot is the connected region above ``level`` x peak of the frame minus
    the dark frame; its centre is the brightness-weighted mean of its pixels
    placed on the table (not in the image, where perspective would bias it).
    A spot touching the image edge is cut off and therefore rejected.
    """
    d = cv2.GaussianBlur(to_gray(dark).astype(np.float32), (0, 0), 1.5)
    diff = to_gray(frame).astype(np.float32) - to_gray(dark).astype(np.float32)
    # Divided by the dark frame the spot no longer depends on what it falls on
    # (table edge, a marker, a stain): both frames carry the same reflectance.
    ref = float(np.median(d))
    flat = diff * (max(ref, 1.0) / np.maximum(d, max(0.25 * ref, 2.0)))
    smooth = cv2.GaussianBlur(flat, (0, 0), 1.5)
    peak = float(smooth.max())
    noise = float(1.4826 * np.median(np.abs(smooth - np.median(smooth)))) + 1e-6
    obs = SpotObservation(0.0, 0.0, None, peak)
    if peak < min_contrast or peak < 8.0 * noise:
        obs.reason = f"no spot (peak {peak:.0f} grey levels above dark)"
        return obs
    mask = (smooth >= level * peak).astype(np.uint8)
    _, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    yx = np.unravel_index(int(np.argmax(smooth)), smooth.shape)
    lab = labels[yx]
    x, y, w, h, area = stats[lab]
    if area < min_area_px:
        obs.reason = f"spot too small ({area} px)"
        return obs
    H, W = smooth.shape
    if x == 0 or y == 0 or x + w >= W or y + h >= H:
        obs.reason = "spot cut off by the image edge"
        return obs
    ys, xs = np.nonzero(labels == lab)
    wts = smooth[ys, xs] - level * peak
    xy = camera.pixel_to_table(np.column_stack([xs, ys]).astype(float), z=0.0)
    obs.xy = (xy * wts[:, None]).sum(0) / wts.sum()
    return obs


def sweep(set_pan_tilt: Callable[[float, float, bool], None], grab: Callable[[], np.ndarray], camera: CameraModel,
          pans: Sequence[float], tilts: Sequence[float], *, wait: Callable[[], None] = lambda: None,
          progress: Callable[[str], None] = lambda s: None) -> list[SpotObservation]:
    """Visit the grid in a serpentine (short moves), one dark frame first; leaves the lamp dark."""
    set_pan_tilt(float(pans[0]), float(tilts[0]), False)
    wait()
    dark = grab()
    out = []
    try:
        for j, t in enumerate(tilts):
            row = pans if j % 2 == 0 else list(reversed(pans))
            for p in row:
                set_pan_tilt(float(p), float(t), True)
                wait()
                o = detect_spot(grab(), dark, camera)
                o.pan, o.tilt = float(p), float(t)
                out.append(o)
                progress(f"pan {p:7.2f} tilt {t:7.2f}: " + (f"spot at ({o.xy[0]:+.3f}, {o.xy[1]:+.3f}) m"
                                                             if o.xy is not None else o.reason))
    finally:
        set_pan_tilt(float(pans[0]), float(tilts[0]), False)
    return out


@dataclass
class LampResult:
    lamp: LampModel
    rms_mm: float
    max_mm: float
    observations: list[SpotObservation] = field(repr=False)
    residual_xy: np.ndarray = field(repr=False)    # (N, 2) model - seen, metres, for the seen spots

    def residuals(self) -> dict:
        seen = [o for o in self.observations if o.xy is not None]
        return {"rms_mm": self.rms_mm, "max_mm": self.max_mm, "spots_seen": len(seen),
                "settings": len(self.observations)}


def _euler_from_R(R: np.ndarray) -> tuple[float, float, float]:
    pitch = float(np.arcsin(np.clip(-R[2, 0], -1, 1)))
    return float(np.arctan2(R[1, 0], R[0, 0])), pitch, float(np.arctan2(R[2, 1], R[2, 2]))


def _model(x, base: LampModel) -> LampModel:
    return replace(base, position=np.asarray(x[:3]), yaw=float(x[3]), pitch=float(x[4]), roll=float(x[5]),
                   tilt_offset_deg=float(x[6]), pan_scale=float(x[7]), tilt_scale=float(x[8]))


def fit_lamp(obs: Sequence[SpotObservation], cfg: LampCalConfig = LampCalConfig(),
             nominal: LampModel | None = None) -> LampResult:
    seen = [o for o in obs if o.xy is not None]
    if not seen:
        raise CalibrationRefused("lamp", f"the lamp showed no spot at any of the {len(obs)} pan/tilt settings. "
                                         "Check its power and link (DMX/CAN), the dimmer and shutter channels, "
                                         "and that calibration.lamp.pan/tilt point it at the table")
    if len(seen) < cfg.min_spots:
        raise CalibrationRefused("lamp", f"a spot was seen at {len(seen)} of {len(obs)} settings; need "
                                         f"{cfg.min_spots} (calibration.lamp.min_spots). Aim the sweep grid "
                                         "(calibration.lamp.pan/tilt) more at the table")
    base = nominal or LampModel(position=np.zeros(3))
    pan = np.array([o.pan for o in seen])
    tilt = np.array([o.tilt for o in seen])
    xy = np.array([o.xy for o in seen])

    def resid(x):
        s = _model(x, base).spot(pan, tilt)
        r = (s - xy).ravel()
        # A beam above the horizon misses the table: a large, smooth penalty.
        return np.where(np.isfinite(r), r, 10.0)

    centre = xy.mean(0)
    best = None
    for yaw0 in np.radians(np.arange(-180, 180, 45)):
        for h0 in (cfg.height_guess * 0.7, cfg.height_guess, cfg.height_guess * 1.4):
            x0 = np.array([centre[0], centre[1], h0, yaw0, 0.0, 0.0, base.tilt_offset_deg,
                           base.pan_scale, base.tilt_scale])
            lo = [-np.inf, -np.inf, 0.05, -np.inf, -np.pi / 2, -np.pi, -np.inf, -np.inf, -np.inf]
            hi = [np.inf, np.inf, np.inf, np.inf, np.pi / 2, np.pi, np.inf, np.inf, np.inf]
            try:
                r = least_squares(resid, x0, bounds=(lo, hi), x_scale="jac", loss="soft_l1", f_scale=0.01,
                                  max_nfev=400)
            except ValueError:
                continue
            if best is None or r.cost < best.cost:
                best = r
    r = least_squares(resid, best.x, x_scale="jac", method="lm", max_nfev=2000)
    lamp = _model(r.x, base)
    if lamp.tilt_scale < 0:
        R = lamp.R @ _euler_zyx(np.pi, 0.0, 0.0)
        y, p, ro = _euler_from_R(R)
        lamp = replace(lamp, yaw=y, pitch=p, roll=ro, tilt_scale=-lamp.tilt_scale)
    lamp = replace(lamp, yaw=float((lamp.yaw + np.pi) % (2 * np.pi) - np.pi))
    res = lamp.spot(pan, tilt) - xy
    err = np.linalg.norm(res, axis=1) * 1000.0
    out = LampResult(lamp, float(np.sqrt(np.mean(err ** 2))), float(np.max(err)), list(obs), res)
    if out.rms_mm > cfg.max_residual_mm:
        raise CalibrationRefused("lamp", f"residual {out.rms_mm:.1f} mm RMS exceeds {cfg.max_residual_mm:g} mm "
                                         "(calibration.lamp.max_residual_mm); the spot detections disagree with "
                                         "any pan-tilt geometry — check for reflections or a second light", out)
    return out
