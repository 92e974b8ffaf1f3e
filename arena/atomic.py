"""One way to write a file: a crash, a kill or a full disk leaves either the old
file or the new one in place, never half of either.

Every file the project writes (calibrations, policies, reports, plans, configs)
goes through here. The data goes to a temporary file in the same folder, is
flushed to disk, and only then renamed over the target; the folder is synced so
the rename itself survives a power cut.
"""
from __future__ import annotations

import contextlib
import os
import tempfile
from pathlib import Path
from typing import IO, Iterator

__all__ = ["atomic_write", "atomic_write_many", "atomic_open"]


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # some filesystems do not open folders; the rename still happened
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _temp_beside(path: Path) -> tuple[int, Path]:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    return fd, Path(tmp)


def _write_temp(path: Path, data: bytes | str, mode: int) -> Path:
    fd, tmp = _temp_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data.encode("utf-8") if isinstance(data, str) else data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return tmp


def atomic_write(path: str | os.PathLike, data: bytes | str, *, mode: int = 0o644) -> Path:
    """Replace ``path`` with ``data`` (str is written as UTF-8) in one step.

    Returns
    -------
    Path
        The path written.
    """
    path = Path(path)
    tmp = _write_temp(path, data, mode)
    try:
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def atomic_write_many(files: dict[str | os.PathLike, bytes | str], *, mode: int = 0o644) -> list[Path]:
    """Write several files that belong together (a camera and its table pose).

    Every file's data is on disk before the first rename, so a kill while
    writing the data leaves all the old files; only a kill between the renames
    (microseconds) can leave a mix.
    """
    temps: list[tuple[Path, Path]] = []
    try:
        for p, data in files.items():
            p = Path(p)
            temps.append((_write_temp(p, data, mode), p))
    except BaseException:
        for tmp, _ in temps:
            tmp.unlink(missing_ok=True)
        raise
    for tmp, p in temps:
        os.replace(tmp, p)
    for folder in {p.parent for _, p in temps}:
        _fsync_dir(folder)
    return [p for _, p in temps]


@contextlib.contextmanager
def atomic_open(path: str | os.PathLike, *, mode: int = 0o644) -> Iterator[IO[bytes]]:
    """A binary file object whose content replaces ``path`` when the block ends
    without an exception; on an exception the target is left untouched.

    For writers that stream (``np.savez_compressed``, image encoders).
    """
    path = Path(path)
    fd, tmp = _temp_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
