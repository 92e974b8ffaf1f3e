"""A twin table with known camera, projector and lamp, built from an arena config.

The truth is deliberately imperfect: the camera is tilted and shifted and has a
real lens distortion, the projector is keystoned, the lamp hangs off-centre,
turned and tipped, with zero offsets and gear scales that are not nominal.
Calibration against it can then be compared with what it should have found.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.models import CameraModel, LampModel, ProjectorMap
from sim.boards import CalibrationTwin, SensorModel, TableMarker

from .config import CalibrationConfig, MarkerPosition

# A lens a real 1/2" sensor with a 6-8 mm lens would have: barrel, slight decentring.
DEFAULT_DISTORTION = (-0.22, 0.07, 0.0009, -0.0006, -0.012)
# A wide-angle fisheye (equidistant-like, about 110 degrees across the diagonal) close over the table.
DEFAULT_FISHEYE = (0.03, -0.01, 0.004, -0.001)
FISHEYE_HEIGHT_M = 0.7


@dataclass(frozen=True)
class TwinTruth:
    camera: CameraModel
    projector: ProjectorMap
    lamp: LampModel


def twin_truth(cfg: ArenaConfig, ccfg: CalibrationConfig, *, width: int | None = None,
               height: int | None = None, seed: int = 0, lens: str = "pinhole") -> TwinTruth:
    """The twin's camera, projector and lamp.

    ``lens="fisheye"`` gives a wide-angle fisheye camera 0.7 m over the table
    (about 110 degrees across the image diagonal) instead of the ordinary
    lens at ``[camera] height_m``.
    """
    rng = np.random.default_rng(seed)
    tw, th = cfg.table.width, cfg.table.height
    w = width or cfg.camera.width
    h = height or cfg.camera.height
    if lens == "fisheye":
        hm = FISHEYE_HEIGHT_M
        # The table's long edge near the image edge: r = f * theta at the edge midpoint.
        f = 0.9 * min((w / 2) / np.arctan(tw / 2 / hm), (h / 2) / np.arctan(th / 2 / hm))
        base = CameraModel.overhead(tw, th, w, h, height_m=hm, px_per_m=f / hm)
        base = CameraModel(base.K, DEFAULT_FISHEYE, w, h, base.rvec, base.tvec, "fisheye")
    else:
        dist = cfg.camera.distortion if any(cfg.camera.distortion) else DEFAULT_DISTORTION
        dist = tuple(dist) + (0.0,) * (5 - len(dist)) if len(dist) < 5 else tuple(dist)
        base = CameraModel.overhead(tw, th, w, h, height_m=cfg.camera.height_m,
                                    px_per_m=0.9 * min(w / tw, h / th), dist=dist)
    # Tilt the camera a little about its own centre and move it off the table centre.
    tilt = np.radians(rng.uniform(-2.0, 2.0, 3))
    R = cv2.Rodrigues(tilt)[0] @ base.R
    centre = base.center + np.array([rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02), 0.0])
    camera = base.with_pose(cv2.Rodrigues(R)[0].ravel(), -R @ centre)

    pw, ph = ccfg.projector.width, ccfg.projector.height
    src = np.array([[-tw / 2, -th / 2], [tw / 2, -th / 2], [tw / 2, th / 2], [-tw / 2, th / 2]]) * 1.05
    dst = np.array([[0, ph - 1], [pw - 1, ph - 1], [pw - 1, 0], [0, 0]], float)
    dst += rng.uniform(-0.04, 0.04, (4, 2)) * [pw, ph]
    projector = ProjectorMap(cv2.getPerspectiveTransform(src.astype(np.float32), dst.astype(np.float32)), pw, ph)

    lamp = LampModel(position=np.array([rng.uniform(-0.15, 0.15), rng.uniform(-0.1, 0.1), rng.uniform(1.7, 2.1)]),
                     yaw=float(rng.uniform(-0.6, 0.6)), pitch=float(rng.uniform(-0.05, 0.05)),
                     roll=float(rng.uniform(-0.05, 0.05)),
                     pan_offset_deg=270.0 + float(rng.uniform(-4, 4)), tilt_offset_deg=135.0 + float(rng.uniform(-3, 3)),
                     pan_scale=1.0 + float(rng.uniform(-0.02, 0.02)), tilt_scale=1.0 + float(rng.uniform(-0.02, 0.02)))
    return TwinTruth(camera, projector, lamp)


def make_twin(truth: TwinTruth, cfg: ArenaConfig, *, sensor: SensorModel | None = None, seed: int = 0,
              supersample: int = 2, lamp_works: bool = True) -> CalibrationTwin:
    return CalibrationTwin(truth.camera, cfg.table.width, cfg.table.height, projector=truth.projector,
                           lamp=truth.lamp, sensor=sensor or SensorModel(), seed=seed, supersample=supersample,
                           lamp_works=lamp_works)


def lay_markers(twin: CalibrationTwin, markers: tuple[MarkerPosition, ...], ccfg: CalibrationConfig,
                z: float = 0.0) -> None:
    twin.lay_markers([TableMarker(m.id, m.x, m.y) for m in markers], ccfg.table.marker_size,
                     ccfg.table.dictionary, z)
