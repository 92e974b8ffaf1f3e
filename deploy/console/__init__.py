"""The operator console: a web page served from the running loop.

``ConsoleHub`` is what the loop talks to (publish a snapshot per step, take the
operator's controls); ``ConsoleServer`` serves the page and its WebSockets on
its own thread. Nothing a viewer does can slow the loop: frames are dropped,
never queued.
"""
from .hub import ACTIONS, Control, ConsoleHub, Snapshot
from .server import ConsoleConfig, ConsoleServer

__all__ = ["ACTIONS", "Control", "ConsoleHub", "Snapshot", "ConsoleConfig", "ConsoleServer"]
