"""Calibration results written into the arena config, comments and layout kept.

Each step sets the key the rest of the arena reads its file from:

| step      | key                                   |
|-----------|---------------------------------------|
| camera    | ``[calibration.board]`` (the board used), when given with ``--board`` |
| table     | ``[camera] calibration``              |
| projector | ``[light_driver.projector] map``      |
| lamp      | ``[light_driver.dmx] lamp`` or ``[light_driver.can] lamp`` (the configured backend) |

Paths are written relative to the config's folder. The config as it was is
kept as ``previous/<name>.<date>.toml`` beside it.
"""
from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path

import tomlkit
from tomlkit.exceptions import TOMLKitError

from arena.atomic import atomic_write
from arena.errors import ConfigError

from .config import BoardConfig


def _load(path: Path):
    try:
        return tomlkit.parse(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), None, "no such config file (--update-config)") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(str(path), None, f"cannot read ({e})") from None
    except TOMLKitError as e:
        raise ConfigError(str(path), None, f"not valid TOML ({e})") from None


def _table(doc, dotted: str):
    """The (sub)table at ``a.b.c``, created when missing."""
    t = doc
    for part in dotted.split("."):
        if part not in t:
            t[part] = tomlkit.table()
        t = t[part]
        if not isinstance(t, (dict,)):
            raise ConfigError(None, dotted, "is not a table in the config")
    return t


def _relative(config: Path, file: Path) -> str:
    try:
        return Path(os.path.relpath(file.resolve(), config.resolve().parent)).as_posix()
    except ValueError:  # another drive
        return file.resolve().as_posix()


def _save(config: Path, doc) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%dT%H%M%S")
    atomic_write(config.parent / "previous" / f"{config.stem}.{stamp}{config.suffix}", config.read_bytes())
    return atomic_write(config, tomlkit.dumps(doc))


def set_file(config: str | Path, section: str, key: str, file: str | Path) -> str:
    """Point ``[section] key`` at ``file``; returns the line written, e.g. ``[camera] calibration = "cal/camera.json"``."""
    config = Path(config)
    doc = _load(config)
    rel = _relative(config, Path(file))
    _table(doc, section)[key] = rel
    _save(config, doc)
    return f'[{section}] {key} = "{rel}"'


def lamp_section(config: str | Path) -> str:
    """The backend section a lamp calibration belongs in: the configured dmx or can backend (dmx when neither)."""
    doc = _load(Path(config))
    backend = doc.get("light_driver", {}).get("backend", "dmx")
    return f"light_driver.{backend if backend in ('dmx', 'can') else 'dmx'}"


def set_board(config: str | Path, board: BoardConfig) -> str:
    """Write ``[calibration.board]`` for ``board`` (keys not describing the board are left alone)."""
    config = Path(config)
    doc = _load(config)
    t = _table(doc, "calibration.board")
    t["type"] = board.type
    t["cols"] = board.cols
    t["rows"] = board.rows
    t["square"] = board.square
    for k in ("marker", "dictionary", "legacy"):
        if board.type == "charuco":
            t[k] = getattr(board, k)
        elif k in t:
            del t[k]
    _save(config, doc)
    from .boardspec import format_board

    return f"[calibration.board] = {format_board(board)}"
