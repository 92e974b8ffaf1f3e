"""Zenoh key expressions, one place for every topic name."""
from __future__ import annotations

import re
from dataclasses import dataclass

_NAME = re.compile(r"^[A-Za-z0-9_\-]+$")


@dataclass(frozen=True)
class Topics:
    arena: str = "default"

    def __post_init__(self):
        if not _NAME.match(self.arena):
            raise ValueError(f"arena name '{self.arena}' may only hold letters, digits, '_' and '-'")

    @property
    def root(self) -> str:
        return f"kbarena/{self.arena}"

    @property
    def state(self) -> str:
        return f"{self.root}/state"

    @property
    def light_cmd(self) -> str:
        return f"{self.root}/light/cmd"

    @property
    def light_output(self) -> str:
        return f"{self.root}/light/output"

    @property
    def light_status(self) -> str:
        return f"{self.root}/light/status"

    @property
    def estop(self) -> str:
        return f"{self.root}/estop"

    @property
    def camera_image(self) -> str:
        return f"{self.root}/camera/image"

    @property
    def events(self) -> str:
        return f"{self.root}/events"

    @property
    def console_control(self) -> str:
        """The console's start, pause, stop, jog and select, to the controller node."""
        return f"{self.root}/console/control"

    @property
    def controller_status(self) -> str:
        """The controller node's name, mode and phase, for the console."""
        return f"{self.root}/controller/status"

    def heartbeat(self, node: str) -> str:
        if not _NAME.match(node):
            raise ValueError(f"node name '{node}' may only hold letters, digits, '_' and '-'")
        return f"{self.root}/heartbeat/{node}"
