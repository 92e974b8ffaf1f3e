"""Learned movement policies with routing between pushes, as in the paper:
the swarm is gathered and brought round to the part by the hand-coded router
(the baseline's gather and approach phases), and once it is in place the
learned policy for the wanted translation/rotation ratio moves the light.
A part that has arrived but is still off in heading gets the hand-coded
final turn (``BaselineController.final_turn``), whose pushes keep clear of
other parts: the policies were learned on a lone part.
"""
from __future__ import annotations

from dataclasses import dataclass

from arena.messages import ArenaState, LightCommand

from .baseline import BaselineController
from .movement import PolicyController


@dataclass
class RoutedPolicyController:
    router: BaselineController
    mover: PolicyController

    @property
    def phase(self) -> str:
        if self.router.phase == "push":
            return "final turn" if self.router.final_turn else "policy"
        return self.router.phase

    def reset(self) -> None:
        self.router.reset()
        self.mover.reset()

    def decide(self, state: ArenaState) -> LightCommand:
        cmd = self.router.decide(state)
        # A stale state gets the router's dark, stale-marked command.
        if state.stale or self.router.phase != "push" or self.router.final_turn:
            self.mover.restart()
            return cmd
        pushed = self.mover.decide(state)
        # One sequence for the light node, whichever of the two decided.
        self.router.seq += 1
        return LightCommand(pushed.stamp, self.router.seq, pushed.x, pushed.y, pushed.intensity, pushed.radius)
