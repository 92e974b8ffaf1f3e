"""Why a calibration refuses to produce a file."""
from __future__ import annotations

from arena.errors import ArenaError


class CalibrationRefused(ArenaError):
    """The data cannot give a trustworthy calibration; the message says what to fix.

    ``result`` carries the rejected fit when there is one, so a report can still
    show what went wrong.
    """

    def __init__(self, step: str, message: str, result=None):
        self.step = step
        self.result = result
        super().__init__(f"{step} calibration refused: {message}")
