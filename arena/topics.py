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

    def heartbeat(self, node: str) -> str:
        if not _NAME.match(node):
            raise ValueError(f"node name '{node}' may only hold letters, digits, '_' and '-'")
        return f"{self.root}/heartbeat/{node}"
