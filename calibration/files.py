"""Where each calibration step writes, and reading back what a later step needs.

Files are arena.calibfile documents. The camera after ``calibrate camera``
holds intrinsics only (``extra.pose`` false); ``calibrate table`` writes it
again with the pose over the table and the maps at table and robot-top height.
A file a step replaces is kept first, as ``previous/NAME.<its date>.json``.
Each file records what it was made from (``extra.source``: the images, the
OpenCV version).
"""
from __future__ import annotations

import datetime as _dt
import json
import re
from pathlib import Path

import cv2
import numpy as np

from arena import calibfile
from arena.atomic import atomic_write, atomic_write_many
from arena.errors import CalibrationFileError
from arena.models import CameraModel, TableHomography

INTRINSICS = "camera_intrinsics.json"
CAMERA = "camera.json"
TABLE = "table.json"
PROJECTOR = "projector.json"
LAMP = "lamp.json"
PREVIOUS = "previous"

# What to run when a file a step needs is not there yet.
_MAKES = {INTRINSICS: "run `kbarena calibrate camera` first",
          CAMERA: "run `kbarena calibrate camera` first, then `kbarena calibrate table`"}


def _require(path: str | Path, name: str) -> None:
    if not Path(path).exists():
        raise CalibrationFileError(str(path), f"no such file; {_MAKES[name]}")


def source(images=None, folder=None, **more) -> dict:
    """``extra.source`` of a file: what it was measured from."""
    d = {"opencv": cv2.__version__}
    if folder is not None:
        d["folder"] = str(folder)
    if images is not None:
        d["images"] = [str(i) for i in images]
    d.update({k: v for k, v in more.items() if v is not None})
    return d


def _stamp(path: Path) -> str:
    try:
        created = json.loads(path.read_text()).get("created")
    except (OSError, ValueError, AttributeError):
        created = None
    if not isinstance(created, str):
        created = _dt.datetime.fromtimestamp(path.stat().st_mtime, _dt.timezone.utc).isoformat(timespec="seconds")
    return re.sub(r"[^0-9A-Za-z]+", "", created.split("+")[0])


def keep_previous(path: str | Path) -> Path | None:
    """Copy an existing ``path`` to ``previous/<stem>.<its date><suffix>`` beside it."""
    path = Path(path)
    if not path.exists():
        return None
    dest = path.parent / PREVIOUS / f"{path.stem}.{_stamp(path)}{path.suffix}"
    if not dest.exists():
        atomic_write(dest, path.read_bytes())
    return dest


def write(files: dict[Path, str]) -> list[Path]:
    """Write files that belong together in one step, each previous version kept first."""
    for p in files:
        keep_previous(p)
    return atomic_write_many(files)


def save(path: str | Path, model, residuals: dict | None = None, extra: dict | None = None) -> Path:
    """One calibration file (a calibfile document), the previous one kept."""
    return write({Path(path): calibfile.dumps(model, residuals, extra)})[0]


def load_intrinsics(path: str | Path) -> CameraModel:
    _require(path, INTRINSICS if Path(path).name == INTRINSICS else CAMERA)
    return calibfile.load(path, "camera")


def load_posed_camera(path: str | Path) -> CameraModel:
    """A camera calibrated against the table; an intrinsics-only file is refused."""
    _require(path, CAMERA)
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


def posed_camera_document(camera: CameraModel, heights: dict[str, TableHomography], residuals: dict,
                          markers: dict, src: dict | None = None) -> str:
    extra = {"pose": True, "heights": {k: v.to_dict() for k, v in heights.items()}, "markers": markers}
    if src:
        extra["source"] = src
    return calibfile.dumps(camera, residuals=residuals, extra=extra)


def save_posed_camera(path, camera: CameraModel, heights: dict[str, TableHomography], residuals: dict,
                      markers: dict, src: dict | None = None) -> Path:
    return write({Path(path): posed_camera_document(camera, heights, residuals, markers, src)})[0]
