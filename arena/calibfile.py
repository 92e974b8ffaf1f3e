"""Versioned JSON calibration files.

``{"kind": "camera", "version": 1, "created": "...", "residuals": {...}, "model": {...}}``.
Loading checks kind, version and every model field, and names what is wrong.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from .atomic import atomic_write
from .errors import CalibrationFileError
from .models import LENS_COEFFS, LENSES, CameraModel, LampModel, ProjectorMap, TableHomography, lens_of

CALIB_VERSION = 1

# kind -> (class, {field: shape or "number"})
KINDS: dict[str, tuple[type, dict[str, Any]]] = {
    "camera": (CameraModel, {"K": (3, 3), "dist": (-1,), "width": "int", "height": "int", "rvec": (3,), "tvec": (3,)}),
    "table": (TableHomography, {"H": (3, 3), "z": "number"}),
    "projector": (ProjectorMap, {"H": (3, 3), "width": "int", "height": "int"}),
    "lamp": (LampModel, {"position": (3,), "yaw": "number", "pitch": "number", "roll": "number",
                         "pan_offset_deg": "number", "tilt_offset_deg": "number", "pan_scale": "number",
                         "tilt_scale": "number", "pan_range_deg": "number", "tilt_range_deg": "number"}),
}


def _kind_of(model) -> str:
    for k, (cls, _) in KINDS.items():
        if isinstance(model, cls):
            return k
    raise TypeError(f"not a calibration model: {type(model)!r}")


def save(path: str | Path, model, residuals: dict | None = None, extra: dict | None = None) -> Path:
    """Write one model; a table calibration may carry several heights in ``extra``."""
    return atomic_write(Path(path), dumps(model, residuals, extra))


def dumps(model, residuals: dict | None = None, extra: dict | None = None) -> str:
    """The document :func:`save` writes, as text (for writing several files as one)."""
    doc = {
        "kind": _kind_of(model),
        "version": CALIB_VERSION,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "residuals": residuals or {},
        "model": model.to_dict(),
    }
    if extra:
        doc["extra"] = extra
    return json.dumps(doc, indent=2, allow_nan=False)


def _check_field(file, key, v, spec):
    if spec == "number" or spec == "int":
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise CalibrationFileError(file, f"must be a finite number, got {v!r}", key)
        if spec == "int" and (not float(v).is_integer() or v <= 0):
            raise CalibrationFileError(file, f"must be a positive whole number, got {v!r}", key)
        return
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError):
        raise CalibrationFileError(file, "must be an array of numbers", key) from None
    if len(spec) != a.ndim or any(s not in (-1, n) for s, n in zip(spec, a.shape)):
        want = "x".join("N" if s == -1 else str(s) for s in spec)
        raise CalibrationFileError(file, f"must have shape {want}, got {'x'.join(map(str, a.shape))}", key)
    if not np.all(np.isfinite(a)):
        raise CalibrationFileError(file, "holds a non-finite number", key)


def _check_lens(file, model: dict) -> None:
    """``model.lens`` (optional: older files are pinhole or, with 8 coefficients, rational) and its coefficient count."""
    lens = model.get("lens")
    if lens is not None and lens not in LENSES:
        raise CalibrationFileError(file, f"must be one of {', '.join(LENSES)}; got {lens!r}", "model.lens")
    lens = lens_of(lens, len(model["dist"]))
    n = len(model["dist"])
    if n not in LENS_COEFFS[lens] and not (lens == "rational" and n in (12, 14)):
        raise CalibrationFileError(file, f"a {lens} lens takes {' or '.join(map(str, LENS_COEFFS[lens]))} "
                                         f"coefficients, got {n}", "model.dist")


def load_document(path: str | Path, kind: str | None = None) -> dict:
    """The whole validated document (model still as a dict)."""
    file = str(path)
    try:
        doc = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise CalibrationFileError(file, "no such file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise CalibrationFileError(file, f"cannot read ({e})") from None
    except json.JSONDecodeError as e:
        raise CalibrationFileError(file, f"not valid JSON ({e})") from None
    if not isinstance(doc, dict):
        raise CalibrationFileError(file, "must be a JSON object")
    k = doc.get("kind")
    if k not in KINDS:
        raise CalibrationFileError(file, f"must be one of {', '.join(KINDS)}; got {k!r}", "kind")
    if kind is not None and k != kind:
        raise CalibrationFileError(file, f"is a {k} calibration, expected {kind}", "kind")
    if doc.get("version") != CALIB_VERSION:
        raise CalibrationFileError(file, f"version {doc.get('version')!r} not supported (this build reads {CALIB_VERSION})", "version")
    model = doc.get("model")
    if not isinstance(model, dict):
        raise CalibrationFileError(file, "missing or not an object", "model")
    for fname, spec in KINDS[k][1].items():
        if fname not in model:
            raise CalibrationFileError(file, "missing", f"model.{fname}")
        _check_field(file, f"model.{fname}", model[fname], spec)
    if k == "camera":
        _check_lens(file, model)
    if not isinstance(doc.get("residuals", {}), dict):
        raise CalibrationFileError(file, "must be an object", "residuals")
    return doc


def load(path: str | Path, kind: str | None = None):
    doc = load_document(path, kind)
    cls = KINDS[doc["kind"]][0]
    return cls.from_dict(doc["model"])
