"""Boards written on one line, as on the command line.

    chessboard:9x6:25mm                        9 x 6 inner corners, 25 mm squares
    charuco:5x7:40mm:20mm:DICT_6X6_250         5 x 7 squares, 40 mm squares, 20 mm markers
    charuco:5x7:40mm:20mm:DICT_6X6_250:legacy  the same in OpenCV's pre-4.6 layout

Lengths take a unit (mm, cm or m). The same board as a ``[calibration.board]``
section is :func:`toml_lines`.
"""
from __future__ import annotations

import re
from dataclasses import replace

from arena.errors import ConfigError

from .config import ARUCO_DICTIONARIES, BoardConfig

_UNITS = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
_FORMS = ("chessboard:COLSxROWS:SQUARE (inner corners, e.g. chessboard:9x6:25mm) or "
          "charuco:COLSxROWS:SQUARE:MARKER[:DICT][:legacy] (squares, e.g. charuco:5x7:40mm:20mm:DICT_6X6_250)")


def _bad(spec: str, why: str) -> ConfigError:
    return ConfigError(None, "--board", f"{why} in {spec!r}; write {_FORMS}")


def _length(spec: str, v: str, what: str) -> float:
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+)\s*(mm|cm|m)\s*", v)
    if not m:
        raise _bad(spec, f"the {what} {v!r} needs a unit (mm, cm or m)")
    x = float(m.group(1)) * _UNITS[m.group(2)]
    if not 0.001 <= x <= 1.0:
        raise _bad(spec, f"the {what} {v!r} must be from 1 mm to 1 m")
    return x


def parse_board(spec: str, base: BoardConfig | None = None) -> BoardConfig:
    """A ``--board`` spec -> BoardConfig.

    Parameters
    ----------
    spec : e.g. ``chessboard:9x6:25mm`` or ``charuco:5x7:40mm:20mm:DICT_6X6_250[:legacy]``
    base : the board whose other fields are kept (the config's)

    Returns
    -------
    BoardConfig
        Lengths in metres. A bad spec raises ConfigError naming the part that is wrong.
    """
    parts = [p.strip() for p in spec.split(":")]
    kind = parts[0].lower()
    if kind not in ("chessboard", "charuco"):
        raise _bad(spec, f"the board type {parts[0]!r} is neither chessboard nor charuco")
    want = (3, 3) if kind == "chessboard" else (4, 6)
    if not want[0] <= len(parts) <= want[1]:
        raise _bad(spec, f"{len(parts)} fields")
    m = re.fullmatch(r"(\d+)\s*[xX]\s*(\d+)", parts[1])
    if not m:
        raise _bad(spec, f"the grid {parts[1]!r} is not COLSxROWS")
    cols, rows = int(m.group(1)), int(m.group(2))
    if not (2 <= cols <= 100 and 2 <= rows <= 100):
        raise _bad(spec, f"the grid {parts[1]!r} must be 2 to 100 each way")
    if cols == rows:
        raise _bad(spec, f"the grid {parts[1]!r} is square; a board needs cols != rows so its orientation is unambiguous")
    square = _length(spec, parts[2], "square size")
    b = replace(base or BoardConfig(), type=kind, cols=cols, rows=rows, square=square)
    if kind == "charuco":
        marker = _length(spec, parts[3], "marker size")
        if marker >= square:
            raise _bad(spec, f"the marker ({parts[3]}) must be smaller than the square ({parts[2]})")
        dictionary, legacy = "DICT_4X4_50", False
        for extra in parts[4:]:
            if extra.lower() == "legacy":
                legacy = True
            elif extra.upper() in ARUCO_DICTIONARIES:
                dictionary = extra.upper()
            else:
                raise _bad(spec, f"{extra!r} is neither an ArUco dictionary (e.g. DICT_6X6_250) nor 'legacy'")
        b = replace(b, marker=marker, dictionary=dictionary, legacy=legacy)
    return b


def _mm(x: float) -> str:
    return f"{x * 1000:.10g}mm"


def format_board(b: BoardConfig) -> str:
    """BoardConfig -> its one-line spec (the inverse of :func:`parse_board`)."""
    if b.type == "chessboard":
        return f"chessboard:{b.cols}x{b.rows}:{_mm(b.square)}"
    return f"charuco:{b.cols}x{b.rows}:{_mm(b.square)}:{_mm(b.marker)}:{b.dictionary}" + (":legacy" if b.legacy else "")


def describe_board(b: BoardConfig) -> str:
    """In words, for messages: what a user should see printed."""
    if b.type == "chessboard":
        return (f"chessboard {format_board(b)} ({b.cols}x{b.rows} inner corners, i.e. {b.cols + 1}x{b.rows + 1} "
                f"squares of {b.square * 1000:g} mm)")
    return (f"ChArUco board {format_board(b)} ({b.cols}x{b.rows} squares of {b.square * 1000:g} mm, "
            f"{b.marker * 1000:g} mm {b.dictionary} markers{', legacy layout' if b.legacy else ''})")


def toml_lines(b: BoardConfig) -> str:
    """The ``[calibration.board]`` section that describes the board."""
    lines = ["[calibration.board]", f'type = "{b.type}"', f"cols = {b.cols}", f"rows = {b.rows}",
             f"square = {b.square:.10g}                  # m"]
    if b.type == "charuco":
        lines += [f"marker = {b.marker:.10g}                  # m", f'dictionary = "{b.dictionary}"',
                  f"legacy = {'true' if b.legacy else 'false'}"]
    return "\n".join(lines) + "\n"
