"""The console's start and pause reach the robots through the overhead
controller (an emulated OHC on a pty); an unplugged OHC is an event in the
console's log, and the loop keeps deciding."""
import numpy as np

from arena.messages import ArenaState, LightCommand
from deploy.console.hub import ConsoleHub
from deploy.console.steer import SteeredController
from light_driver.ohc import OhcConfig, OverheadController
from light_driver.ohc_agent import OhcAgent
from light_driver.ohc_protocol import RUN, WAKEUP
from sim.ohc_emulator import OhcEmulator


class Inner:
    def decide(self, state):
        return LightCommand(state.stamp, 1, 0.3, 0.2, 1.0, 0.2)


def _state(t=0.0):
    return ArenaState(stamp=t, seq=0, robot_ids=np.zeros(0, dtype=np.int64), robot_xy=np.zeros((0, 2)),
                      robot_heading=np.zeros(0), parts=(), light=None)


def test_console_start_and_pause_reach_the_robots(tmp_path):
    emu = OhcEmulator(link_path=str(tmp_path / "ttyOHC"))
    hub = ConsoleHub()
    agent = OhcAgent(OverheadController(emu.path, OhcConfig(port=emu.path, hold_s=0.02)),
                     report=lambda line: hub.event(line, "arena"))
    try:
        ctrl = SteeredController(hub, {"a": Inner}, "a", wait_for_start=True, robots=agent.submit)
        hub.control("start", "op")
        ctrl.decide(_state(0.0))
        assert agent.wait_idle() and emu.wait_for(2)
        hub.control("pause", "op")
        ctrl.decide(_state(0.1))
        assert agent.wait_idle() and emu.wait_for(4)
        assert emu.messages() == [RUN, WAKEUP] and ctrl.mode == "paused"
        emu.vanish()
        hub.control("start", "op")
        c = ctrl.decide(_state(0.2))
        assert agent.wait_idle()
        assert c.intensity == 1.0 and ctrl.mode == "running"          # the loop carried on
        texts = [e["text"] for e in hub.events]
        assert any(t.startswith("robots: run not sent: OHC on ") for t in texts)
        assert agent.sent == ["run", "pause"] and len(agent.errors) == 1
    finally:
        agent.close()
        emu.close()
