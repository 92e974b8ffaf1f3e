"""The camera's pose over the table, from ArUco markers at measured positions.

With the lens known, the pose follows from solvePnP on the marker centres, and
then the pixel <-> table map is exact at any height (table surface, robot tops).
A marker's centre is where its diagonals cross once the corners are
undistorted: that point is the image of the true centre under any perspective.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import cv2
import numpy as np

from arena.models import CameraModel, TableHomography

from .config import MarkerPosition, TableCalConfig
from .errors import CalibrationRefused
from .targets import to_gray


def aruco_detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    d = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    p = cv2.aruco.DetectorParameters()
    p.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    p.cornerRefinementWinSize = 3
    return cv2.aruco.ArucoDetector(d, p)


def detect_markers(image: np.ndarray, dictionary: str) -> dict[int, np.ndarray]:
    """Marker id -> its four corners (4, 2) in distorted pixels (OpenCV corner order)."""
    corners, ids, _ = aruco_detector(dictionary).detectMarkers(to_gray(image))
    if ids is None:
        return {}
    out: dict[int, np.ndarray] = {}
    for c, i in zip(corners, ids.ravel()):
        i = int(i)
        if i in out:  # a marker id seen twice is ambiguous: keep neither
            out[i] = None
        else:
            out[i] = c.reshape(4, 2).astype(float)
    return {k: v for k, v in out.items() if v is not None}


def centre_normalised(camera: CameraModel, corners: np.ndarray) -> np.ndarray:
    """Crossing of the diagonals of an undistorted quad, in normalised image coordinates."""
    q = camera.undistort(corners)
    h = np.column_stack([q, np.ones(4)])
    l1, l2 = np.cross(h[0], h[2]), np.cross(h[1], h[3])
    p = np.cross(l1, l2)
    return p[:2] / p[2]


def normalised_to_pixels(camera: CameraModel, n: np.ndarray) -> np.ndarray:
    return camera.distort(n)


@dataclass
class TableResult:
    camera: CameraModel                      # intrinsics + pose over the table
    residual_mm: dict[int, float]            # per marker, seen position vs measured
    rms_mm: float
    max_mm: float
    heights: dict[str, TableHomography]      # "table" (z=0) and "robot" (robot tops)
    seen: list[int] = field(default_factory=list)
    missing: list[int] = field(default_factory=list)
    unknown: list[int] = field(default_factory=list)
    marker_xy: dict[int, tuple[float, float]] = field(default_factory=dict)
    seen_xy: dict[int, tuple[float, float]] = field(default_factory=dict)

    def residuals(self) -> dict:
        return {"rms_mm": self.rms_mm, "max_mm": self.max_mm,
                "per_marker_mm": {str(k): v for k, v in sorted(self.residual_mm.items())},
                "markers_seen": self.seen, "markers_missing": self.missing}


def average_detections(frames: Sequence[dict[int, np.ndarray]]) -> dict[int, np.ndarray]:
    """Mean corners of each marker over the frames it was seen in (noise averages out)."""
    acc: dict[int, list] = {}
    for f in frames:
        for k, c in f.items():
            acc.setdefault(k, []).append(c)
    return {k: np.mean(v, axis=0) for k, v in acc.items()}


def calibrate_table(intrinsics: CameraModel, detections: dict[int, np.ndarray], markers: Sequence[MarkerPosition],
                    cfg: TableCalConfig = TableCalConfig(), robot_height: float = 0.034) -> TableResult:
    """Camera pose from detected marker corners (id -> (4, 2) px) and their measured table positions."""
    if len(markers) < 4:
        raise CalibrationRefused("table", f"the config lists {len(markers)} markers (calibration.table.markers); "
                                          "at least 4 are needed")
    known = {m.id: m for m in markers}
    seen = sorted(k for k in detections if k in known)
    missing = sorted(k for k in known if k not in detections)
    unknown = sorted(k for k in detections if k not in known)
    need = max(4, cfg.min_markers)
    if len(seen) < need:
        msg = (f"saw {len(seen)} of the {len(known)} configured markers"
               + (f" (ids {', '.join(map(str, seen))})" if seen else "")
               + f"; need at least {need}. Not seen: {', '.join(map(str, missing)) or 'none'}")
        if unknown:
            msg += f". Seen but not in the config: {', '.join(map(str, unknown))}"
        msg += f". Check that they are in view, lit, in focus and printed from {cfg.dictionary}"
        raise CalibrationRefused("table", msg)
    obj = np.array([[known[k].x, known[k].y, 0.0] for k in seen])
    nrm = np.array([centre_normalised(intrinsics, detections[k]) for k in seen])
    I3 = np.eye(3)
    ok, rvec, tvec = cv2.solvePnP(obj, nrm.reshape(-1, 1, 2), I3, None, flags=cv2.SOLVEPNP_IPPE if len(seen) >= 4 else 0)
    if not ok:
        raise CalibrationRefused("table", "solvePnP found no camera pose for the markers seen")
    rvec, tvec = cv2.solvePnPRefineLM(obj, nrm.reshape(-1, 1, 2), I3, None, rvec, tvec,
                                      (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-12))
    cam = intrinsics.with_pose(rvec.ravel(), tvec.ravel())
    if cam.center[2] <= 0:
        raise CalibrationRefused("table", "the pose puts the camera below the table: are the marker x/y "
                                          "positions in the table frame (x right, y up)?")
    seen_xy = cam.pixel_to_table(normalised_to_pixels(cam, nrm), z=0.0)
    err = np.linalg.norm(seen_xy - obj[:, :2], axis=1) * 1000.0
    res = {k: float(e) for k, e in zip(seen, err)}
    rms = float(np.sqrt(np.mean(err ** 2)))
    result = TableResult(cam, res, rms, float(err.max()),
                         {"table": cam.homography(0.0), "robot": cam.homography(robot_height)},
                         seen, missing, unknown,
                         {k: (known[k].x, known[k].y) for k in seen},
                         {k: (float(p[0]), float(p[1])) for k, p in zip(seen, seen_xy)})
    if result.max_mm > cfg.max_residual_mm:
        worst = sorted(res.items(), key=lambda kv: -kv[1])[:3]
        raise CalibrationRefused("table", f"residual {result.max_mm:.2f} mm exceeds {cfg.max_residual_mm:g} mm "
                                          "(calibration.table.max_residual_mm); worst markers: "
                                          + ", ".join(f"id {k} {v:.2f} mm" for k, v in worst)
                                          + ". Re-measure their positions, or check the intrinsics file", result)
    return result
