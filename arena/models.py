"""Calibration models: camera, table homography, projector map, pan-tilt lamp.

All map between the table frame (metres) and a device's own coordinates. The
camera model is a full lens model with a pose, so the pixel of a point at any
height is exact: robot tops (~34 mm up) need no parallax sliders, just
``z=0.034``. Three lenses, as OpenCV models them:

- ``pinhole``: k1 k2 p1 p2 [k3] (``cv2.projectPoints``), for ordinary lenses;
- ``rational``: k1 k2 p1 p2 k3 k4 k5 k6, the same projection with a rational
  radial term, for wide-angle lenses that are still rectilinear;
- ``fisheye``: k1 k2 k3 k4 of the equidistant model (``cv2.fisheye``), for
  lenses whose field of view approaches or passes 120 degrees.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np


def _as_pts(a, dim):
    a = np.asarray(a, dtype=float)
    return a.reshape(-1, dim)


LENSES = ("pinhole", "rational", "fisheye")
# Coefficient counts each lens takes (OpenCV's own order).
LENS_COEFFS = {"pinhole": (4, 5), "rational": (8,), "fisheye": (4,)}
_UNDISTORT_CRIT = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-10)


def lens_of(lens: str | None, ncoeffs: int) -> str:
    """The lens a coefficient vector implies when none is named: 8 or more is rational."""
    if lens is not None:
        return lens
    return "rational" if ncoeffs >= 8 else "pinhole"


@dataclass(frozen=True, eq=False)
class CameraModel:
    """A camera: intrinsics ``K`` (px), distortion ``dist`` of lens ``lens``, and
    its pose (``rvec``, ``tvec``: table frame -> camera frame, metres)."""
    K: np.ndarray
    dist: np.ndarray
    width: int
    height: int
    rvec: np.ndarray  # table frame -> camera frame (Rodrigues)
    tvec: np.ndarray
    lens: str | None = None  # pinhole | rational | fisheye; None: from the coefficient count

    def __post_init__(self):
        object.__setattr__(self, "K", np.asarray(self.K, float).reshape(3, 3))
        d = np.zeros(5) if self.dist is None else np.asarray(self.dist, float).reshape(-1)
        lens = lens_of(self.lens, len(d))
        if lens not in LENSES:
            raise ValueError(f"lens must be one of {', '.join(LENSES)}, got {lens!r}")
        if lens == "rational" and len(d) < 8:
            d = np.concatenate([d, np.zeros(8 - len(d))])
        if len(d) not in LENS_COEFFS[lens] and not (lens == "rational" and len(d) in (12, 14)):
            raise ValueError(f"a {lens} lens takes {' or '.join(map(str, LENS_COEFFS[lens]))} distortion "
                             f"coefficients, got {len(d)}")
        object.__setattr__(self, "lens", lens)
        object.__setattr__(self, "dist", d)
        object.__setattr__(self, "rvec", np.asarray(self.rvec, float).reshape(3))
        object.__setattr__(self, "tvec", np.asarray(self.tvec, float).reshape(3))

    def with_pose(self, rvec, tvec) -> "CameraModel":
        """The same lens at another pose."""
        return CameraModel(self.K, self.dist, self.width, self.height, rvec, tvec, self.lens)

    def ideal(self) -> "CameraModel":
        """The same camera without lens distortion (a plain pinhole)."""
        return CameraModel(self.K, np.zeros(5), self.width, self.height, self.rvec, self.tvec, "pinhole")

    @property
    def R(self) -> np.ndarray:
        return cv2.Rodrigues(self.rvec)[0]

    @property
    def center(self) -> np.ndarray:
        """Camera centre in the table frame."""
        return -self.R.T @ self.tvec

    @classmethod
    def overhead(cls, table_w: float, table_h: float, width: int, height: int, *,
                 height_m: float = 1.5, px_per_m: float | None = None, dist=(0, 0, 0, 0, 0),
                 yaw: float = 0.0) -> "CameraModel":
        """A camera looking straight down at the table centre.

        Image x follows table x and image y follows -table y. Without
        ``px_per_m`` the focal length is chosen so the whole table fits with a
        small margin.
        """
        if px_per_m is None:
            px_per_m = 0.96 * min(width / table_w, height / table_h)
        f = px_per_m * height_m
        K = np.array([[f, 0, (width - 1) / 2], [0, f, (height - 1) / 2], [0, 0, 1.0]])
        # Camera z points down at the table (-table z), camera y along -table y.
        c, s = np.cos(yaw), np.sin(yaw)
        R = np.array([[c, s, 0], [s, -c, 0], [0, 0, -1.0]])
        t = -R @ np.array([0.0, 0.0, height_m])
        return cls(K, np.asarray(dist, float), width, height, cv2.Rodrigues(R)[0].ravel(), t)

    def _project(self, p: np.ndarray, rvec, tvec) -> np.ndarray:
        if len(p) == 0:
            return np.zeros((0, 2))
        if self.lens == "fisheye":
            px, _ = cv2.fisheye.projectPoints(p.reshape(-1, 1, 3), rvec, tvec, self.K, self.dist)
        else:
            px, _ = cv2.projectPoints(p.reshape(-1, 1, 3), rvec, tvec, self.K, self.dist)
        return px.reshape(-1, 2)

    def project(self, xyz) -> np.ndarray:
        """Table points (N, 3) or (N, 2) at z=0, metres -> distorted pixels (N, 2)."""
        p = np.asarray(xyz, dtype=float)
        if p.ndim == 1:
            p = p[None]
        if p.shape[-1] == 2:
            p = np.concatenate([p, np.zeros(p.shape[:-1] + (1,))], -1)
        return self._project(p.reshape(-1, 3), self.rvec, self.tvec)

    def project_camera(self, xyz) -> np.ndarray:
        """Points in the camera frame (N, 3), metres -> distorted pixels (N, 2)."""
        return self._project(_as_pts(xyz, 3), np.zeros(3), np.zeros(3))

    def distort(self, normalised) -> np.ndarray:
        """Normalised image coordinates (N, 2) -> distorted pixels (N, 2): the inverse of :meth:`undistort`."""
        n = _as_pts(normalised, 2)
        return self.project_camera(np.column_stack([n, np.ones(len(n))]))

    def undistort(self, px) -> np.ndarray:
        """Distorted pixels -> normalised image coordinates (N, 2)."""
        px = _as_pts(px, 2)
        if len(px) == 0:
            return px.copy()
        # The default criteria run 5 iterations only: too few near the corners
        # of a strongly distorted lens.
        if self.lens == "fisheye":
            return cv2.fisheye.undistortPoints(px.reshape(-1, 1, 2), self.K, self.dist,
                                               criteria=_UNDISTORT_CRIT).reshape(-1, 2)
        return cv2.undistortPoints(px.reshape(-1, 1, 2), self.K, self.dist, None, None, None,
                                   _UNDISTORT_CRIT).reshape(-1, 2)

    def pixel_to_table(self, px, z: float = 0.0) -> np.ndarray:
        """Distorted pixels -> table xy (N, 2) on the plane at height z."""
        n = self.undistort(px)
        rays_cam = np.concatenate([n, np.ones((len(n), 1))], 1)
        R = self.R
        rays = rays_cam @ R  # R.T @ ray for each row
        c = self.center
        s = (z - c[2]) / rays[:, 2]
        return c[None, :2] + s[:, None] * rays[:, :2]

    def metres_per_pixel(self, xy=(0.0, 0.0), z: float = 0.0) -> float:
        """Approximate scale at a table point, for sizes given in metres."""
        p = np.array([[xy[0], xy[1], z], [xy[0] + 0.01, xy[1], z]])
        px = self.project(p)
        return 0.01 / float(np.linalg.norm(px[1] - px[0]))

    def homography(self, z: float = 0.0) -> "TableHomography":
        """Undistorted pixel -> table map for the plane at height z."""
        R = self.R
        P = self.K @ np.column_stack([R[:, 0], R[:, 1], R[:, 2] * z + self.tvec])
        return TableHomography(np.linalg.inv(P) / np.linalg.inv(P)[2, 2], z)

    def to_dict(self) -> dict:
        return {"K": self.K.tolist(), "dist": self.dist.tolist(), "width": int(self.width),
                "height": int(self.height), "rvec": self.rvec.tolist(), "tvec": self.tvec.tolist(),
                "lens": self.lens}

    @classmethod
    def from_dict(cls, d: dict) -> "CameraModel":
        return cls(np.array(d["K"]), np.array(d["dist"]), int(d["width"]), int(d["height"]),
                   np.array(d["rvec"]), np.array(d["tvec"]), d.get("lens"))


def _apply_h(H, pts):
    pts = _as_pts(pts, 2)
    p = np.concatenate([pts, np.ones((len(pts), 1))], 1) @ np.asarray(H).T
    return p[:, :2] / p[:, 2:3]


@dataclass(frozen=True, eq=False)
class TableHomography:
    """Undistorted pixels -> table xy at one height z."""
    H: np.ndarray
    z: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "H", np.asarray(self.H, float).reshape(3, 3))

    def to_table(self, px) -> np.ndarray:
        return _apply_h(self.H, px)

    def to_pixels(self, xy) -> np.ndarray:
        return _apply_h(np.linalg.inv(self.H), xy)

    def to_dict(self) -> dict:
        return {"H": self.H.tolist(), "z": float(self.z)}

    @classmethod
    def from_dict(cls, d: dict) -> "TableHomography":
        return cls(np.array(d["H"]), float(d["z"]))


@dataclass(frozen=True, eq=False)
class ProjectorMap:
    """Table xy -> projector pixels, a homography because the table is a plane."""
    H: np.ndarray
    width: int
    height: int

    def __post_init__(self):
        object.__setattr__(self, "H", np.asarray(self.H, float).reshape(3, 3))

    @classmethod
    def fit_rectangle(cls, table_w, table_h, width, height) -> "ProjectorMap":
        """A projector whose image exactly covers the table rectangle (y up)."""
        sx = (width - 1) / table_w
        sy = (height - 1) / table_h
        H = np.array([[sx, 0.0, (width - 1) / 2], [0.0, -sy, (height - 1) / 2], [0.0, 0.0, 1.0]])
        return cls(H, width, height)

    def to_projector(self, xy) -> np.ndarray:
        return _apply_h(self.H, xy)

    def to_table(self, px) -> np.ndarray:
        return _apply_h(np.linalg.inv(self.H), px)

    def pixels_per_metre(self, xy=(0.0, 0.0)) -> float:
        p = self.to_projector(np.array([[xy[0], xy[1]], [xy[0] + 0.01, xy[1]], [xy[0], xy[1] + 0.01]]))
        return float(np.mean([np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[2] - p[0])]) / 0.01)

    def to_dict(self) -> dict:
        return {"H": self.H.tolist(), "width": int(self.width), "height": int(self.height)}

    @classmethod
    def from_dict(cls, d: dict) -> "ProjectorMap":
        return cls(np.array(d["H"]), int(d["width"]), int(d["height"]))


def _euler_zyx(yaw, pitch, roll) -> np.ndarray:
    cz, sz = np.cos(yaw), np.sin(yaw)
    cy, sy = np.cos(pitch), np.sin(pitch)
    cx, sx = np.cos(roll), np.sin(roll)
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1.0]])
    Ry = np.array([[cy, 0, sy], [0, 1.0, 0], [-sy, 0, cy]])
    Rx = np.array([[1.0, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


@dataclass(frozen=True, eq=False)
class LampModel:
    """A pan-tilt moving head above the table.

    In the lamp's own frame (mount orientation yaw/pitch/roll from the table
    frame) the beam at pan angle p and tilt angle t points along
    ``(sin t cos p, sin t sin p, -cos t)``: tilt 0 is straight down, pan turns
    about the lamp's vertical axis. The fixture's angles relate to p, t by
    ``p = pan_scale * (pan_deg - pan_offset_deg)`` (same for tilt), in degrees.
    """
    position: np.ndarray
    yaw: float = 0.0
    pitch: float = 0.0
    roll: float = 0.0
    pan_offset_deg: float = 270.0
    tilt_offset_deg: float = 135.0
    pan_scale: float = 1.0
    tilt_scale: float = 1.0
    pan_range_deg: float = 540.0
    tilt_range_deg: float = 270.0

    def __post_init__(self):
        object.__setattr__(self, "position", np.asarray(self.position, float).reshape(3))

    @property
    def R(self) -> np.ndarray:
        return _euler_zyx(self.yaw, self.pitch, self.roll)

    def beam(self, pan_deg, tilt_deg) -> np.ndarray:
        p = np.radians(self.pan_scale * (np.asarray(pan_deg, float) - self.pan_offset_deg))
        t = np.radians(self.tilt_scale * (np.asarray(tilt_deg, float) - self.tilt_offset_deg))
        d = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), -np.cos(t)], -1)
        return d @ self.R.T

    def spot(self, pan_deg, tilt_deg) -> np.ndarray:
        """Where the beam centre meets the table; NaN where it points above the horizon."""
        d = self.beam(pan_deg, tilt_deg)
        with np.errstate(divide="ignore", invalid="ignore"):
            s = -self.position[2] / d[..., 2]
        s = np.where(s > 0, s, np.nan)
        return self.position[:2] + s[..., None] * d[..., :2]

    def aim(self, xy) -> tuple[np.ndarray, np.ndarray]:
        """Table points -> fixture (pan_deg, tilt_deg).

        Branch: tilt angle t in [0, 90°) on the positive side, pan p in
        (-180°, 180°] about the pan offset; the fixture angles are then folded
        into the fixture's range. Directly below the lamp pan is undefined;
        there the pan angle p = 0 is returned.
        """
        xy = np.asarray(xy, dtype=float)
        shape = xy.shape[:-1]
        xy = xy.reshape(-1, 2)
        v = np.concatenate([xy - self.position[:2], np.full((len(xy), 1), -self.position[2])], 1)
        v = v @ self.R  # into the lamp frame
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        t = np.degrees(np.arccos(np.clip(-v[:, 2], -1.0, 1.0)))
        horiz = np.hypot(v[:, 0], v[:, 1])
        p = np.where(horiz > 1e-12, np.degrees(np.arctan2(v[:, 1], v[:, 0])), 0.0)
        pan, tilt = self._fold(p, t)
        return pan.reshape(shape), tilt.reshape(shape)

    def _fold(self, p, t):
        """Beam angles -> fixture angles inside the fixture's range.

        The same beam is reached at pan p + 360k and at (p + 180, -t). Preferred
        in this order: the primary solution, one turn less, one turn more, then
        the flipped tilt; where none is in range the primary one is returned
        (``in_range`` then says False).
        """
        cands = [(p + 360.0 * k + 180.0 * b, t * (1 - 2 * b)) for b in (0, 1) for k in (0, -1, 1)]
        pan0 = p / self.pan_scale + self.pan_offset_deg
        tilt0 = t / self.tilt_scale + self.tilt_offset_deg
        pan, tilt = pan0.copy(), tilt0.copy()
        done = self.in_range(pan0, tilt0)
        for cp, ct in cands[1:]:
            cpan = cp / self.pan_scale + self.pan_offset_deg
            ctilt = ct / self.tilt_scale + self.tilt_offset_deg
            take = ~done & self.in_range(cpan, ctilt)
            pan = np.where(take, cpan, pan)
            tilt = np.where(take, ctilt, tilt)
            done = done | take
        return pan, tilt

    def in_range(self, pan_deg, tilt_deg) -> np.ndarray:
        pan_deg, tilt_deg = np.asarray(pan_deg), np.asarray(tilt_deg)
        return (pan_deg >= 0) & (pan_deg <= self.pan_range_deg) & (tilt_deg >= 0) & (tilt_deg <= self.tilt_range_deg)

    def to_dict(self) -> dict:
        return {"position": self.position.tolist(), "yaw": self.yaw, "pitch": self.pitch, "roll": self.roll,
                "pan_offset_deg": self.pan_offset_deg, "tilt_offset_deg": self.tilt_offset_deg,
                "pan_scale": self.pan_scale, "tilt_scale": self.tilt_scale,
                "pan_range_deg": self.pan_range_deg, "tilt_range_deg": self.tilt_range_deg}

    @classmethod
    def from_dict(cls, d: dict) -> "LampModel":
        return cls(np.array(d["position"]), **{k: float(v) for k, v in d.items() if k != "position"})
