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


MAX_FILE_BYTES = 16 * 1024 * 1024


def _real(v) -> bool:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    return abs(v) <= 1e300 if isinstance(v, int) else math.isfinite(v)


def _numbers_only(v, depth: int = 0) -> bool:
    """Nested lists holding only finite numbers (no strings, booleans or objects)."""
    if isinstance(v, list):
        return depth < 3 and all(_numbers_only(x, depth + 1) for x in v)
    return _real(v)


def _short(v) -> str:
    text = repr(v) if not (isinstance(v, int) and abs(v) > 10**20) else "a huge integer"
    return text if len(text) <= 60 else text[:57] + "..."


def _check_field(file, key, v, spec):
    if spec == "number" or spec == "int":
        if not _real(v):
            raise CalibrationFileError(file, f"must be a finite number, got {_short(v)}", key)
        if spec == "int" and (not float(v).is_integer() or not 0 < v <= 100000):
            raise CalibrationFileError(file, f"must be a positive whole number (at most 100000), got {_short(v)}", key)
        return
    if not _numbers_only(v):
        raise CalibrationFileError(file, "must be an array of finite numbers", key)
    try:
        a = np.asarray(v, dtype=float)
    except (TypeError, ValueError, OverflowError):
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
        with open(path, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except FileNotFoundError:
        raise CalibrationFileError(file, "no such file") from None
    except OSError as e:
        raise CalibrationFileError(file, f"cannot read ({e})") from None
    return parse_document(data, file, kind)


def parse_document(data: bytes, file: str = "<calibration>", kind: str | None = None) -> dict:
    """Validate the bytes of a calibration file; raises only ``CalibrationFileError``.

    Every field is checked for shape, finite values and a plausible range, and
    the model is built and exercised (a round trip through it) before it is
    accepted, so a file that loads also works when used.
    """
    if len(data) > MAX_FILE_BYTES:
        raise CalibrationFileError(file, f"larger than a calibration file can be ({MAX_FILE_BYTES} bytes)")
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise CalibrationFileError(file, f"not UTF-8 text (byte {e.start})") from None
    except json.JSONDecodeError as e:
        raise CalibrationFileError(file, f"not valid JSON ({e})") from None
    except RecursionError:
        raise CalibrationFileError(file, "not valid JSON (nested too deep)") from None
    except ValueError as e:  # an integer of more than 4300 digits
        raise CalibrationFileError(file, f"not valid JSON ({str(e)[:80]})") from None
    if not isinstance(doc, dict):
        raise CalibrationFileError(file, "must be a JSON object")
    if not isinstance(doc.get("kind"), (str, type(None))):
        raise CalibrationFileError(file, f"must be a string, got {_short(doc.get('kind'))}", "kind")
    k = doc.get("kind")
    if k not in KINDS:
        raise CalibrationFileError(file, f"must be one of {', '.join(KINDS)}; got {k!r}", "kind")
    if kind is not None and k != kind:
        raise CalibrationFileError(file, f"is a {k} calibration, expected {kind}", "kind")
    if doc.get("version") != CALIB_VERSION:
        raise CalibrationFileError(file, f"version {_short(doc.get('version'))} not supported (this build reads {CALIB_VERSION})", "version")
    model = doc.get("model")
    if not isinstance(model, dict):
        raise CalibrationFileError(file, "missing or not an object", "model")
    extra = sorted(map(str, set(model) - set(KINDS[k][1]) - ({"lens"} if k == "camera" else set())))
    if extra:
        raise CalibrationFileError(file, f"unknown field; a {k} model has {', '.join(KINDS[k][1])}",
                                   f"model.{str(extra[0])[:40]}")
    for fname, spec in KINDS[k][1].items():
        if fname not in model:
            raise CalibrationFileError(file, "missing", f"model.{fname}")
        _check_field(file, f"model.{fname}", model[fname], spec)
    if k == "camera":
        _check_lens(file, model)
    if not isinstance(doc.get("residuals", {}), dict):
        raise CalibrationFileError(file, "must be an object", "residuals")
    if not isinstance(doc.get("extra", {}), dict):
        raise CalibrationFileError(file, "must be an object", "extra")
    _check_model(file, k, doc["model"])
    return doc


def _bad(file, key, text):
    return CalibrationFileError(file, text, f"model.{key}")


def _within(file, m, key, lo, hi, nonzero=False):
    v = float(m[key])
    if not lo <= v <= hi or (nonzero and abs(v) < 1e-6):
        raise _bad(file, key, f"must be within [{lo}, {hi}]{' and not 0' if nonzero else ''}, got {v}")


def _round_trip(file, kind, model):
    """Use the model once, as the code will, and check it maps back onto itself."""
    with np.errstate(all="ignore"):
        try:
            if kind == "camera":
                # a point in front of the lens, slightly off axis: to pixels and back to its ray
                ray = np.array([0.05, -0.03, 1.0])
                p = model.center + model.R.T @ ray
                px = model.project(p[None])
                n = model.undistort(px)
                ok = bool(np.all(np.isfinite(px)) and np.allclose(n[0], ray[:2], atol=1e-4))
            elif kind == "table":
                xy = np.array([[0.0, 0.0]])
                ok = np.allclose(model.to_table(model.to_pixels(xy)), xy, atol=1e-6)
            elif kind == "projector":
                c = np.array([[model.width / 2, model.height / 2]])
                ok = np.allclose(model.to_projector(model.to_table(c)), c, atol=1e-3)
                ok = ok and math.isfinite(model.pixels_per_metre(tuple(model.to_table(c)[0]))) and \
                    model.pixels_per_metre(tuple(model.to_table(c)[0])) > 0
            else:  # lamp: straight down, and a spot off-centre, aimed at and back
                ok = True
                for dp, dt in ((0.0, 0.0), (30.0, 20.0)):
                    pan, tilt = model.pan_offset_deg + dp / model.pan_scale, model.tilt_offset_deg + dt / model.tilt_scale
                    xy = np.asarray(model.spot(pan, tilt), float).reshape(-1)
                    if not np.all(np.isfinite(xy)):
                        continue  # that beam misses the table: not an error in itself
                    p2, t2 = model.aim(xy.reshape(1, 2))
                    back = np.asarray(model.spot(float(np.ravel(p2)[0]), float(np.ravel(t2)[0])), float).reshape(-1)
                    ok = ok and bool(np.allclose(back, xy, atol=1e-6))
        except (np.linalg.LinAlgError, ValueError, ZeroDivisionError, FloatingPointError, OverflowError,
                cv2_error()) as e:
            raise CalibrationFileError(file, f"the model does not work ({type(e).__name__}: {e})", "model") from None
    if not ok:
        raise CalibrationFileError(file, "the model does not map back onto itself (round trip failed)", "model")


def cv2_error():
    try:
        import cv2
        return cv2.error
    except ImportError:  # pragma: no cover
        return ArithmeticError


def _check_model(file, kind, m):
    """Ranges a working calibration lies in, then a round trip through the model."""
    if kind in ("table", "projector"):
        H = np.asarray(m["H"], float)
        with np.errstate(all="ignore"):
            singular = not abs(np.linalg.det(H)) >= 1e-12 or not np.linalg.cond(H) <= 1e12
        if singular:
            raise _bad(file, "H", "is singular (not a homography)")
        # Table (metres) -> image: the table's centre must map to a finite
        # point, with the image's horizon at least half a metre away from it.
        with np.errstate(all="ignore"):
            T = H if kind == "projector" else np.linalg.inv(H)
            w0, reach = abs(T[2, 2]), abs(T[2, 0]) + abs(T[2, 1])
            far = np.all(np.isfinite(T[:2, 2] / T[2, 2])) if w0 > 0 else False
        if not (w0 > 0 and far and w0 >= 0.5 * reach):
            raise _bad(file, "H", "puts the table's centre at or near the horizon (not a view of the table)")
    if kind == "table":
        _within(file, m, "z", -10.0, 10.0)
    if kind == "camera":
        K = np.asarray(m["K"], float)
        if not (0 < K[0, 0] <= 1e6 and 0 < K[1, 1] <= 1e6) or not np.allclose(K[2], (0, 0, 1)) or K[1, 0] != 0:
            raise _bad(file, "K", "must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with 0 < fx, fy <= 1e6")
        if not (-m["width"] <= K[0, 2] <= 2 * m["width"] and -m["height"] <= K[1, 2] <= 2 * m["height"]):
            raise _bad(file, "K", "principal point far outside the image")
        dist = np.asarray(m["dist"], float)
        if len(dist) not in (4, 5, 8, 12, 14) or np.any(np.abs(dist) > 1e4):
            raise _bad(file, "dist", "must hold 4, 5, 8, 12 or 14 coefficients (OpenCV order), each within +-1e4")
        if np.linalg.norm(m["tvec"]) > 1000.0 or np.linalg.norm(m["rvec"]) > 100.0:
            raise _bad(file, "tvec", "camera pose out of range (|tvec| <= 1000 m, |rvec| <= 100)")
    if kind == "lamp":
        if np.any(np.abs(np.asarray(m["position"], float)) > 100.0):
            raise _bad(file, "position", "must lie within 100 m of the table centre")
        if float(m["position"][2]) < 0.1:
            raise _bad(file, "position", f"the lamp must hang at least 0.1 m above the table, got z = {m['position'][2]}")
        for key in ("yaw", "pitch", "roll"):
            _within(file, m, key, -10.0, 10.0)
        for key in ("pan_offset_deg", "tilt_offset_deg"):
            _within(file, m, key, -720.0, 720.0)
        for key in ("pan_scale", "tilt_scale"):
            _within(file, m, key, -10.0, 10.0, nonzero=True)
            if abs(float(m[key])) < 0.1:
                raise _bad(file, key, f"must be at least 0.1 in size, got {m[key]}")
        _within(file, m, "pan_range_deg", 1.0, 720.0)
        _within(file, m, "tilt_range_deg", 1.0, 360.0)
    try:
        model = KINDS[kind][0].from_dict(m)
    except (TypeError, ValueError) as e:
        raise CalibrationFileError(file, f"cannot build the model ({e})", "model") from None
    _round_trip(file, kind, model)


def load(path: str | Path, kind: str | None = None):
    doc = load_document(path, kind)
    cls = KINDS[doc["kind"]][0]
    return cls.from_dict(doc["model"])
