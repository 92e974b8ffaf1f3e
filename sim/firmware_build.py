"""Builds of the Kilobot program in ``firmware/``: for the host (the shared
library the twin's ``firmware`` robots run) and, where ``avr-gcc`` is
installed, for the robot's ATmega328P as an object file against the kilolib
API declarations in ``sim/firmware_host/`` (a syntax or type check: a lab's
flashable build links its own kilolib checkout, see firmware/README.md).

``python -m sim.firmware_build`` builds both (``make setup`` runs it); the twin
builds the host library on first use when it is missing. Both compile with
``-Wall -Wextra -Werror``: a warning fails the build.
"""
from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
from pathlib import Path

from arena.errors import ArenaError

ROOT = Path(__file__).resolve().parents[1]
FIRMWARE = ROOT / "firmware"
HOST = Path(__file__).resolve().parent / "firmware_host"
BUILD = HOST / "build"
PROGRAM = "phototaxis"

WARNINGS = ("-Wall", "-Wextra", "-Werror")
# main() renamed so the library never calls (or is confused with) the host's;
# hidden visibility so only the kb_* entry points are exported.
HOST_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-fvisibility=hidden", "-Dmain=kilobot_main") + WARNINGS
# kilolib's own flags for the ATmega328P at 8 MHz
AVR_FLAGS = ("-mmcu=atmega328p", "-DF_CPU=8000000", "-Os", "-std=gnu99", "-funsigned-char", "-funsigned-bitfields",
             "-fpack-struct", "-fshort-enums") + WARNINGS


class FirmwareBuildError(ArenaError):
    """The firmware did not compile (the compiler's messages follow)."""


def program_sources(program: str = PROGRAM) -> list[Path]:
    return [FIRMWARE / f"{program}.c"]


def host_sources(program: str = PROGRAM) -> list[Path]:
    return program_sources(program) + [HOST / "kilolib_host.c", HOST / f"{program}_glue.c"]


def _includes() -> list[str]:
    return [f"-I{HOST}", f"-I{FIRMWARE}"]


def _compiler() -> str:
    cc = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if not cc:
        raise FirmwareBuildError("no C compiler found (set CC, or install gcc): the twin's firmware robots need one")
    return cc


def _digest(cc: str, flags, sources) -> str:
    h = hashlib.sha256(" ".join([cc, *flags]).encode())
    headers = sorted(HOST.glob("*.h")) + sorted(FIRMWARE.glob("*.h"))
    for p in list(sources) + headers:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()[:12]


def _run(cmd: list[str], what: str) -> None:
    try:
        r = subprocess.run(cmd, capture_output=True, text=True)
    except OSError as e:
        raise FirmwareBuildError(f"{what}: cannot run {cmd[0]} ({e.strerror})") from None
    if r.returncode != 0:
        out = (r.stderr or r.stdout).strip()
        raise FirmwareBuildError(f"{what} failed ({' '.join(cmd)}):\n{out}")


def _check_sources(sources) -> None:
    missing = [str(p) for p in sources if not p.is_file()]
    if missing:
        raise FirmwareBuildError(f"firmware sources missing: {', '.join(missing)}")


def host_library(program: str = PROGRAM, build_dir: Path | None = None) -> Path:
    """The host build of ``program``: built if no library for these exact
    sources and flags exists yet. The name carries a digest of both, so a
    stale library is never loaded and concurrent builders do not collide.

    Parameters
    ----------
    program : str
        ``firmware/<program>.c`` with its glue ``sim/firmware_host/<program>_glue.c``.
    build_dir : Path, optional
        Where the library goes (default ``sim/firmware_host/build``).

    Returns
    -------
    Path
        The shared library.
    """
    sources = host_sources(program)
    _check_sources(sources)
    cc = _compiler()
    build_dir = BUILD if build_dir is None else Path(build_dir)
    out = build_dir / f"libkilobot_{program}_{_digest(cc, HOST_FLAGS, sources)}.so"
    if out.is_file():
        return out
    build_dir.mkdir(parents=True, exist_ok=True)
    tmp = out.with_suffix(f".so.tmp{os.getpid()}")
    try:
        _run([cc, *HOST_FLAGS, *_includes(), *map(str, sources), "-o", str(tmp)], f"host build of firmware/{program}.c")
        os.replace(tmp, out)
    finally:
        if tmp.exists():
            tmp.unlink()
    return out


def avr_compiler() -> str | None:
    return shutil.which("avr-gcc")


def avr_object(program: str = PROGRAM, build_dir: Path | None = None) -> Path:
    """``firmware/<program>.c`` compiled for the ATmega328P to an object file
    against the kilolib API declarations; needs ``avr-gcc``."""
    avr = avr_compiler()
    if avr is None:
        raise FirmwareBuildError("avr-gcc not found (Debian: apt-get install gcc-avr avr-libc)")
    sources = program_sources(program)
    _check_sources(sources)
    build_dir = BUILD if build_dir is None else Path(build_dir)
    build_dir.mkdir(parents=True, exist_ok=True)
    out = build_dir / f"{program}.avr.o"
    _run([avr, *AVR_FLAGS, *_includes(), "-c", str(sources[0]), "-o", str(out)], f"AVR build of firmware/{program}.c")
    return out


def main(argv=None) -> int:
    try:
        lib = host_library()
        print(f"firmware: host library {lib.relative_to(ROOT)}", file=sys.stderr)
        if avr_compiler():
            obj = avr_object()
            print(f"firmware: AVR object {obj.relative_to(ROOT)}", file=sys.stderr)
        else:
            print("firmware: avr-gcc not installed, AVR check skipped", file=sys.stderr)
    except FirmwareBuildError as e:
        print(f"firmware: {e}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
