"""The ``[lab]`` section of an arena config: how ``kbarena run`` and the nodes
run the loop on the table.

    [lab]
    controller = "baseline"          # any name deploy.controllers knows
    record = true                    # runs/<timestamp>/run.mcap
    runs = "runs"                    # folder for the recordings (relative: to the working folder)
    frames = "jpeg_async"            # jpeg_async | jpeg | raw (see deploy.recorder)
    max_calibration_age_days = 90    # kbarena check fails on older calibration files
    lost_input_s = 0.5               # a node says it lost its input after this long
    live = false                     # serve the loop to Foxglove over WebSocket
    live_host = "127.0.0.1"          # loopback unless configured
    live_port = 8765
"""
from __future__ import annotations

from dataclasses import dataclass

from .recorder import FRAME_MODES


@dataclass(frozen=True)
class LabConfig:
    controller: str = "baseline"
    record: bool = True
    runs: str = "runs"
    frames: str = "jpeg_async"
    max_calibration_age_days: float = 90.0
    lost_input_s: float = 0.5
    live: bool = False
    live_host: str = "127.0.0.1"
    live_port: int = 8765


def lab_config(cfg) -> LabConfig:
    from .controllers import controller_names

    s = cfg.section("lab")
    d = LabConfig()
    out = LabConfig(
        controller=s.choice("controller", controller_names(), d.controller),
        record=s.bool("record", d.record),
        runs=s.str("runs", d.runs),
        frames=s.choice("frames", FRAME_MODES, d.frames),
        max_calibration_age_days=s.float("max_calibration_age_days", d.max_calibration_age_days, min=0.0),
        lost_input_s=s.float("lost_input_s", d.lost_input_s, min=0.01),
        live=s.bool("live", d.live),
        live_host=s.str("live_host", d.live_host),
        live_port=s.int("live_port", d.live_port, min=0, max=65535),
    )
    s.finish()
    return out
