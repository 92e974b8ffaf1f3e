"""Logging for the lab commands and nodes: ``--log-level`` and ``--log-file``
on every one, through the standard ``logging`` module (stderr by default)."""
from __future__ import annotations

import logging
from pathlib import Path

LEVELS = ("debug", "info", "warning", "error")
FORMAT = "%(asctime)s %(levelname)s %(name)s: %(message)s"


def add_logging_args(p) -> None:
    p.add_argument("--log-level", choices=LEVELS, default="info", help="log messages from this level up")
    p.add_argument("--log-file", type=Path, default=None, help="append the log to this file instead of stderr")


def setup_logging(args) -> None:
    level = getattr(logging, str(getattr(args, "log_level", "info")).upper())
    path = getattr(args, "log_file", None)
    handler = logging.FileHandler(path) if path else logging.StreamHandler()
    handler.setFormatter(logging.Formatter(FORMAT))
    root = logging.getLogger("kbarena")
    for h in list(root.handlers):
        root.removeHandler(h)
    root.addHandler(handler)
    root.setLevel(level)
