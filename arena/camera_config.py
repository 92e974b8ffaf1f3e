"""The camera model of an arena config, defined once for the tracker, the
twin's synthetic camera and the recorder."""
from __future__ import annotations

from pathlib import Path

from .models import CameraModel


def camera_model_from_config(cfg) -> CameraModel:
    """The ``camera.calibration`` file when set (relative to the config's
    folder), else the nominal overhead camera of ``[camera]`` (resolution,
    mounting height in m, optional px per mm, distortion)."""
    c = cfg.camera
    if c.calibration:
        from . import calibfile

        path = Path(c.calibration)
        if cfg.file and not path.is_absolute():
            path = Path(cfg.file).parent / path
        return calibfile.load(path, "camera")
    return CameraModel.overhead(cfg.table.width, cfg.table.height, c.width, c.height, height_m=c.height_m,
                                px_per_m=None if c.px_per_mm is None else c.px_per_mm * 1000.0,
                                dist=c.distortion)
