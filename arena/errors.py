"""Errors raised at the boundary: bad files, bad keys, bad messages.

Each one renders as a single line that names where the problem is, so the CLI
can print it and exit with status 2 without a traceback.
"""
from __future__ import annotations


class ArenaError(Exception):
    """Base of every user-facing error."""


class ConfigError(ArenaError, ValueError):
    def __init__(self, file: str | None, key: str | None, message: str):
        self.file = file
        self.key = key
        self.message = message
        where = ", ".join(p for p in (str(file) if file else None, f"key '{key}'" if key else None) if p)
        super().__init__(f"{where}: {message}" if where else message)


class MessageError(ArenaError, ValueError):
    def __init__(self, field: str, message: str, msg_type: str | None = None):
        self.field = field
        self.msg_type = msg_type
        prefix = f"{msg_type}." if msg_type else ""
        super().__init__(f"bad message field '{prefix}{field}': {message}")


class CalibrationFileError(ArenaError, ValueError):
    def __init__(self, file: str, message: str, key: str | None = None):
        self.file = file
        self.key = key
        where = f"{file}" + (f", key '{key}'" if key else "")
        super().__init__(f"{where}: {message}")
