"""Which calibration files an arena uses, how old they are, how well they fit.

Read for the console's calibration page. A file that cannot be read is listed
with the reason, not skipped: an operator needs to see that too.
"""
from __future__ import annotations

import datetime as _dt
import json
from pathlib import Path

from arena.config import ArenaConfig
from arena.light_config import light_driver_config

MAX_BYTES = 4 * 1024 * 1024


def _in_use(cfg: ArenaConfig) -> list[tuple[str, Path]]:
    base = Path(cfg.file).resolve().parent if cfg.file else Path.cwd()
    out: list[tuple[str, Path]] = []
    if cfg.camera.calibration:
        p = Path(cfg.camera.calibration)
        out.append(("camera", p if p.is_absolute() else base / p))
    ld = light_driver_config(cfg)
    for use, value in (("projector", ld.projector.map), ("lamp (DMX)", ld.dmx.lamp), ("lamp (CAN)", ld.can.lamp)):
        if value:
            out.append((use, Path(value)))
    section = cfg.raw.get("calibration", {}) if isinstance(cfg.raw, dict) else {}
    folder = Path(str(section.get("output_dir", "calibration") if isinstance(section, dict) else "calibration"))
    folder = folder if folder.is_absolute() else base / folder
    known = {p.resolve() for _, p in out}
    if folder.is_dir():
        for p in sorted(folder.glob("*.json")):
            if p.resolve() not in known:
                out.append(("in the calibration folder", p))
    return out


def _age(created: str | None) -> float | None:
    if not created:
        return None
    try:
        t = _dt.datetime.fromisoformat(created)
    except ValueError:
        return None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.timezone.utc)
    return round((_dt.datetime.now(_dt.timezone.utc) - t).total_seconds() / 86400.0, 2)


def calibration_files(cfg: ArenaConfig) -> list[dict]:
    """One entry per file: its use, path, kind, creation date and age in days,
    residuals, whether a PNG report sits beside it, or why it cannot be read."""
    out = []
    for use, path in _in_use(cfg):
        entry = {"use": use, "path": str(path), "exists": path.is_file(), "kind": None, "created": None,
                 "age_days": None, "residuals": {}, "problem": None, "report": None, "report_path": None}
        report = path.with_name(path.stem + "_report.png")
        if report.is_file():
            entry["report_path"] = str(report)
        if not entry["exists"]:
            entry["problem"] = "missing: run `kbarena calibrate` for it"
        else:
            try:
                if path.stat().st_size > MAX_BYTES:
                    raise ValueError(f"larger than {MAX_BYTES} bytes")
                doc = json.loads(path.read_text(encoding="utf-8"))
                if not isinstance(doc, dict):
                    raise ValueError("not a calibration file (no JSON object)")
                entry["kind"] = doc.get("kind")
                entry["created"] = doc.get("created")
                entry["age_days"] = _age(doc.get("created") if isinstance(doc.get("created"), str) else None)
                res = doc.get("residuals")
                entry["residuals"] = res if isinstance(res, dict) else {}
            except (OSError, UnicodeDecodeError, ValueError) as e:
                entry["problem"] = f"unreadable: {e}"
        out.append(entry)
    for i, e in enumerate(out):
        if e["report_path"]:
            e["report"] = f"/api/calibration/{i}/report.png"
    return out
