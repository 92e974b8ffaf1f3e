"""Replay of a recorded run: the tracker and the controller run again, on the
one loop, over the frames the run recorded (or over any camera stand-in), and
the states and commands they produce are compared with the recorded ones.

With the recorded config (attached to the run), the recorded camera model and
the recorded lamp-off reference frames, a run recorded by
:class:`deploy.recorder.RunRecorder` replays to the same states and commands,
bit for bit: the tracker and the controllers are deterministic functions of
the frames and their capture times.
"""
from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from arena.config import load_config
from arena.errors import ConfigError
from arena.light_config import light_driver_config

from .loop import FrameClock, Loop, NoPlant, Observer, Tick, TrackerPerception
from .runfile import McapFrameSource, RunFile


class _Sink:
    """The replayed light goes nowhere: the twin backend hands its targets here."""

    def __init__(self):
        self.last = None

    def set_light_target(self, x, y, intensity=None, radius=None):
        self.last = (x, y, intensity, radius)


class _Collect(Observer):
    def __init__(self):
        self.states, self.commands = [], []

    def on_tick(self, tick: Tick) -> None:
        self.states.append(tick.state)
        if tick.command is not None:
            self.commands.append(tick.command)


@dataclass
class ReplayResult:
    frames: int
    states: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    recorded_states: list = field(default_factory=list)
    recorded_commands: list = field(default_factory=list)
    truncated: bool = False
    # Frames the run recorded as JPEGs encoded after the tracker saw the raw
    # pixels (see deploy.recorder): when non-zero, a replay comes close, not bit for bit.
    frames_encoded_after: int | None = None

    def first_difference(self) -> str | None:
        for what, mine, theirs in (("state", self.states, self.recorded_states),
                                   ("command", self.commands, self.recorded_commands)):
            for i, (a, b) in enumerate(zip(mine, theirs)):
                if a != b:
                    return f"{what} {i} (seq {getattr(a, 'seq', '?')}) differs"
            if len(mine) != len(theirs):
                return f"{len(mine)} {what}s replayed, {len(theirs)} recorded"
        return None

    def summary(self) -> dict:
        def same(a, b):
            return sum(x == y for x, y in zip(a, b))

        return {"frames": self.frames, "states": len(self.states), "recorded_states": len(self.recorded_states),
                "states_identical": same(self.states, self.recorded_states),
                "commands": len(self.commands), "recorded_commands": len(self.recorded_commands),
                "commands_identical": same(self.commands, self.recorded_commands),
                "identical": self.first_difference() is None, "first_difference": self.first_difference(),
                "recording_truncated": self.truncated,
                "frames_encoded_after": self.frames_encoded_after,
                "exact_frames": None if self.frames_encoded_after is None else self.frames_encoded_after == 0}


def replay(path, *, config=None, camera: str | None = None, controller: str | None = None,
           observers=(), workdir=None) -> ReplayResult:
    """Run tracker and controller again over a recorded run.

    Parameters
    ----------
    path : path
        The ``run.mcap``.
    config : path, optional
        An arena config instead of the recorded one.
    camera : str, optional
        A video file (image folder, device, other run) in place of the recorded
        frames; nothing is compared then.
    controller : str, optional
        A controller name instead of the recorded one.
    observers : sequence of Observer
        E.g. a :class:`deploy.recorder.RunRecorder` for a recording of the replay.
    workdir : path, optional
        Where the recorded config and calibrations are unpacked (default: a
        temporary folder).
    """
    from light_driver import open_light
    from vision import Pipeline
    from vision.config import camera_model

    from .camera import open_camera
    from .controllers import make_controller

    run = RunFile(path)
    meta = run.metadata.get("run", {})
    with tempfile.TemporaryDirectory(prefix="kbarena-replay-") as tmp:
        if config is not None:
            cfg = load_config(config)
        else:
            cfg_path = run.extract(Path(workdir or tmp) / "recorded")
            if cfg_path is None:
                raise ConfigError(str(run.path), None, "records no config; give one with --config")
            cfg = load_config(cfg_path)
        name = controller or meta.get("controller")
        if not name:
            raise ConfigError(str(run.path), None, "records no controller name; give one with --controller")
        ctrl = make_controller(name, cfg)
        cam = run.camera_model() if config is None else None
        pipeline = Pipeline(cfg, cam or camera_model(cfg))
        refs = run.references()
        if refs:
            pipeline.learn_background(refs)
        source = McapFrameSource(run) if camera is None else open_camera(cfg, camera)
        clock = FrameClock()
        sink = _Sink()
        light = open_light(light_driver_config(cfg), "twin", sink=sink, clock=clock, stamp_clock=clock)
        got = _Collect()
        loop = Loop(TrackerPerception(source, pipeline, clock=clock), ctrl, light, plant=NoPlant(), clock=clock,
                    observers=[got, *observers], strict=True)
        loop.run()
    result = ReplayResult(frames=source.stats.frames, states=got.states, commands=got.commands)
    if camera is None:
        for topic, _, msg in run.messages(["/arena/state", "/light/command"]):
            (result.recorded_states if topic == "/arena/state" else result.recorded_commands).append(msg)
    result.truncated = run.truncated
    rec = run.metadata.get("frame_record")
    if rec is not None and camera is None:
        result.frames_encoded_after = int(rec.get("encoded_after", 0))
    return result
