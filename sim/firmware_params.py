"""The Kilobot program's parameters, read from the one place they are set:
the ``#define`` lines of ``firmware/phototaxis.h`` (and kilolib's clock rate,
``TICKS_PER_SEC``). The twin's ``firmware`` robots and the Python
``phototaxis`` model configured *as the firmware* both take them from here.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

from arena.config import RobotsConfig
from arena.errors import ArenaError

from .firmware_build import FIRMWARE, HOST

_DEFINE = re.compile(r"^\s*#\s*define\s+(\w+)\s+\(?\s*(-?\d+)\s*\)?\s*(?:/\*.*)?$")


class FirmwareParamError(ArenaError):
    pass


def read_defines(path: Path) -> dict[str, int]:
    """Every ``#define NAME <integer>`` of a header."""
    try:
        text = Path(path).read_text()
    except OSError as e:
        raise FirmwareParamError(f"{path}: cannot read ({e.strerror})") from None
    out = {}
    for line in text.splitlines():
        m = _DEFINE.match(line)
        if m:
            out[m.group(1)] = int(m.group(2))
    return out


@dataclass(frozen=True)
class FirmwareParams:
    sense_ticks: int        # a reading on every sense_ticks-th kilo_ticks value
    drop_permille: int      # reverse when a reading falls this far below the best
    ticks_per_sec: int      # kilo_ticks rate
    led: tuple[int, int, int]

    @property
    def tick_s(self) -> float:
        """Seconds between kilo_ticks."""
        return 1.0 / self.ticks_per_sec

    @property
    def sensing_hz(self) -> float:
        return self.ticks_per_sec / self.sense_ticks

    @property
    def threshold(self) -> float:
        """The relative drop that reverses the pivot (robots.threshold)."""
        return self.drop_permille / 1000.0

    def robot_config(self, cfg: RobotsConfig) -> RobotsConfig:
        """``cfg`` with the sensing rate and threshold of the firmware: the
        Python ``phototaxis`` model under it runs the firmware's rule."""
        return replace(cfg, sensing_hz=self.sensing_hz, threshold=self.threshold)


def _need(defs: dict, name: str, file: Path, lo: int, hi: int) -> int:
    if name not in defs:
        raise FirmwareParamError(f"{file}: no '#define {name} <integer>'")
    v = defs[name]
    if not lo <= v <= hi:
        raise FirmwareParamError(f"{file}: {name} must be within [{lo}, {hi}], got {v}")
    return v


@lru_cache(maxsize=None)
def firmware_params(program: str = "phototaxis") -> FirmwareParams:
    head = FIRMWARE / f"{program}.h"
    lib = HOST / "kilolib.h"
    d = read_defines(head)
    k = read_defines(lib)
    p = program.upper()
    return FirmwareParams(
        sense_ticks=_need(d, f"{p}_SENSE_TICKS", head, 1, 255),
        drop_permille=_need(d, f"{p}_DROP_PERMILLE", head, 0, 999),
        ticks_per_sec=_need(k, "TICKS_PER_SEC", lib, 1, 1000),
        led=tuple(_need(d, f"{p}_LED_{c}", head, 0, 3) for c in "RGB"),
    )
