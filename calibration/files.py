"""Where each calibration step writes, and reading back what a later step needs.

Files are arena.calibfile documents. The camera after ``calibrate camera``
holds intrinsics only (``extra.pose`` false); ``calibrate table`` writes it
again with the pose over the table and the maps at table and robot-top height.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from arena import calibfile
from arena.errors import CalibrationFileError
from arena.models import CameraModel, TableHomography

INTRINSICS = "camera_intrinsics.json"
CAMERA = "camera.json"
TABLE = "table.json"
PROJECTOR = "projector.json"
LAMP = "lamp.json"


def load_intrinsics(path: str | Path) -> CameraModel:
    return calibfile.load(path, "camera")


def load_posed_camera(path: str | Path) -> CameraModel:
    """A camera calibrated against the table; an intrinsics-only file is refused."""
    doc = calibfile.load_document(path, "camera")
    extra = doc.get("extra", {})
    if not isinstance(extra, dict) or extra.get("pose") is not True:
        raise CalibrationFileError(str(path), "holds intrinsics only (no pose over the table); "
                                              "run 'kbarena calibrate table' first", "extra.pose")
    return CameraModel.from_dict(doc["model"])


def load_heights(path: str | Path) -> dict[str, TableHomography]:
    """The pixel -> table maps at the heights a ``camera.json`` carries (``table``, ``robot``)."""
    doc = calibfile.load_document(path, "camera")
    heights = doc.get("extra", {}).get("heights") if isinstance(doc.get("extra"), dict) else None
    if not isinstance(heights, dict) or not heights:
        raise CalibrationFileError(str(path), "missing or empty", "extra.heights")
    out = {}
    for name, h in heights.items():
        key = f"extra.heights.{name}"
        if not isinstance(h, dict) or "H" not in h or "z" not in h:
            raise CalibrationFileError(str(path), "must be an object with H and z", key)
        calibfile._check_field(str(path), f"{key}.H", h["H"], (3, 3))
        calibfile._check_field(str(path), f"{key}.z", h["z"], "number")
        out[name] = TableHomography(np.array(h["H"]), float(h["z"]))
    return out


def posed_camera_extra(heights: dict[str, TableHomography], markers: dict) -> dict:
    return {"pose": True, "heights": {k: v.to_dict() for k, v in heights.items()}, "markers": markers}


def save_posed_camera(path, camera: CameraModel, heights: dict[str, TableHomography], residuals: dict,
                      markers: dict) -> Path:
    return calibfile.save(path, camera, residuals=residuals, extra=posed_camera_extra(heights, markers))
