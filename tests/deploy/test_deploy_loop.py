"""The one loop: twin and recorded footage through tracker, controller,
SafeLight and a backend; observers; failures that leave the light dark."""
import math

import numpy as np
import pytest

from arena.config import config_from_dict, load_config
from arena.messages import LightCommand
from deploy.demo import baseline_for, twin_light, twin_plant
from deploy.loop import Loop, NoPlant, Observer, TrackerPerception, TruthPerception
from sim.world import Twin


def _cfg():
    return config_from_dict({"name": "loop", "table": {"width": 0.8, "height": 0.6},
                             "robots": {"count": 6, "spawn_x": -0.2, "spawn_y": 0.0, "spawn_spread": 0.05},
                             "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": 0.0, "y": 0.0}],
                             "light": {"radius": 0.1, "motion": "target", "max_speed": 0.05,
                                       "x": -0.2, "y": 0.0},
                             "sim": {"action_period": 0.2, "seed": 1},
                             "goal": {"part": 0, "x": 0.2, "y": 0.0}})


class _Record(Observer):
    def __init__(self):
        self.ticks, self.events, self.ended = [], [], None

    def on_tick(self, tick):
        self.ticks.append(tick)

    def on_event(self, t, kind, text):
        self.events.append(kind)

    def on_end(self, result):
        self.ended = result


class _Fixed:
    """Aims the light at one point, counting up its sequence number."""

    def __init__(self, x, y, fail_after=None):
        self.x, self.y, self.seq, self.fail_after = x, y, 0, fail_after

    def decide(self, state):
        self.seq += 1
        if self.fail_after is not None and self.seq > self.fail_after:
            raise RuntimeError("controller broke")
        return LightCommand(state.stamp, self.seq, self.x, self.y, 1.0, 0.1)


def test_twin_loop_moves_the_light_through_the_safety_filter_and_ends_dark():
    cfg = _cfg()
    twin = Twin(cfg, seed=1)
    light = twin_light(cfg, twin)
    rec = _Record()
    # Far outside the table: the filter clamps the target onto the bound.
    loop = Loop(TruthPerception(twin), _Fixed(5.0, 0.0), light, plant=twin_plant(cfg, twin, light),
                clock=lambda: twin.time, observers=[rec], strict=True)
    result = loop.run(max_steps=40)
    assert result.reason == "max_steps" and result.steps == 40 == len(rec.ticks)
    assert [t.index for t in rec.ticks] == list(range(40))
    assert all(t.verdict == "fresh" for t in rec.ticks)
    assert rec.ticks[-1].status.clamped and rec.ticks[-1].status.state == "armed"
    # The light travelled towards the clamped target, never faster than the twin allows.
    x = [t.truth.light.x for t in rec.ticks]
    assert x[-1] > x[0] + 0.1
    assert max(np.diff(x)) <= cfg.light.max_speed * cfg.sim.action_period + 1e-9
    assert twin.light.state.target_x <= cfg.table.width / 2
    # Whatever ends the run, the light is dark afterwards.
    assert result.light.state == "safe" and twin.light.state.intensity == 0.0
    assert rec.events[0] == "start" and rec.events[-1] == "end" and rec.ended is result


def test_a_failing_controller_leaves_the_light_dark_within_the_watchdog_time():
    cfg = _cfg()
    twin = Twin(cfg, seed=1)
    light = twin_light(cfg, twin)
    rec = _Record()
    loop = Loop(TruthPerception(twin), _Fixed(0.1, 0.1, fail_after=5), light, plant=twin_plant(cfg, twin, light),
                clock=lambda: twin.time, observers=[rec], strict=False)
    loop.run(max_steps=10)
    states = [t.status.state for t in rec.ticks]
    assert states[:5] == ["armed"] * 5
    assert rec.ticks[5].command is None and loop.errors == 5 and "error" in rec.events
    timeout = 0.3  # [light_driver.watchdog] timeout_ms default
    dark = [t for t in rec.ticks[5:] if t.status.state == "safe"]
    assert dark and dark[0].t - rec.ticks[4].t <= timeout + cfg.sim.action_period


def test_strict_loop_raises_and_still_goes_dark():
    cfg = _cfg()
    twin = Twin(cfg, seed=1)
    light = twin_light(cfg, twin)
    loop = Loop(TruthPerception(twin), _Fixed(0.1, 0.1, fail_after=2), light, plant=twin_plant(cfg, twin, light),
                clock=lambda: twin.time, strict=True)
    with pytest.raises(RuntimeError, match="controller broke"):
        loop.run(max_steps=10)
    assert light.status().state == "safe" and twin.light.state.intensity == 0.0


def test_demo_config_pushes_with_the_baseline_on_the_loop():
    cfg = load_config(__import__("deploy.commands.demo", fromlist=["x"]).DEFAULT_CONFIG)
    twin = Twin(cfg, seed=cfg.sim.seed)
    light = twin_light(cfg, twin)
    ctrl = baseline_for(cfg)
    start = twin.part_pose(cfg.goal.part)
    loop = Loop(TruthPerception(twin), ctrl, light, plant=twin_plant(cfg, twin, light), clock=lambda: twin.time,
                strict=True)
    loop.run(time_limit=60.0)
    end = twin.part_pose(cfg.goal.part)
    goal = np.array([cfg.goal.x, cfg.goal.y])
    # A minute of arena time: gathered and already pushing towards the goal.
    assert np.linalg.norm(goal - end[:2]) < np.linalg.norm(goal - start[:2]) - 0.01
    assert math.isclose(twin.time, 60.0, abs_tol=cfg.sim.action_period)


class _Sink:
    """Where a replayed light goes: the last target the backend was handed."""

    def __init__(self):
        self.shown = []

    def set_light_target(self, x, y, intensity=None, radius=None):
        self.shown.append((x, y, intensity, radius))


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    from deploy.vision_scenarios import Scenario, write_clip

    cfg = {"name": "clip", "table": {"width": 0.5, "height": 0.4},
           "robots": {"count": 8, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.15},
           "light": {"radius": 0.08, "x": 0.1, "y": -0.05, "profile": "gaussian"},
           "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": -0.15, "y": 0.1, "marker": 2}],
           "goal": {"part": 0, "x": 0.1, "y": 0.1},
           "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2}}
    return write_clip(Scenario("clip", cfg, frames=8), tmp_path_factory.mktemp("clip"), seed=3)


def test_the_whole_loop_runs_on_a_recorded_video(clip):
    import cv2

    from arena.light_config import light_driver_config
    from light_driver import open_light
    from vision import Pipeline
    from vision.sources import VideoFileSource

    video, ref, conf, truths = clip
    cfg = load_config(conf)
    pipe = Pipeline(cfg)
    pipe.learn_background([cv2.imread(str(ref))])
    source = VideoFileSource(video)
    sink = _Sink()
    now = [0.0]

    def clock():
        return now[0]

    perception = TrackerPerception(source, pipe)
    light = open_light(light_driver_config(cfg), "twin", sink=sink, clock=clock, stamp_clock=clock)
    rec = _Record()
    seen = []

    class _Frames(Observer):
        def on_frame(self, frame):
            # Before the tracker: it has not seen this frame yet.
            last = pipe.last_state
            seen.append((frame.seq, last is None or last.stamp < frame.stamp))

    class _Advance:
        def start(self):
            pass

        def advance(self):
            now[0] += 1.0 / source.fps

        def stop(self):
            pass

    loop = Loop(perception, baseline_for(cfg), light, plant=_Advance(), clock=clock, observers=[rec, _Frames()],
                strict=True)
    result = loop.run()
    assert result.reason == "end_of_stream" and result.steps == len(truths)
    assert seen == [(t.frame.seq, True) for t in rec.ticks]
    # The video's stamps are its own time, not the wall clock: no capture-based stages.
    assert set(rec.ticks[0].stages_ms()) == {"track", "controller", "light", "observers"}
    for tick, truth in zip(rec.ticks, truths):
        assert tick.state.n_robots == truth.n_robots
        assert tick.command.stamp == tick.frame.stamp == tick.state.stamp
        assert tick.verdict == "fresh"
    assert source.stats.frames == len(truths) and source.stats.corrupt == 0
    assert sink.shown and sink.shown[-1][2] == 0.0  # dark at the end
    assert isinstance(loop.plant, _Advance) and not isinstance(loop.plant, NoPlant)


def test_the_trackers_scenarios_run_on_the_loop_tracking_only():
    """``kbarena bench tracker``'s scenarios: the twin renders, the loop tracks
    (no controller, no light) and every frame is scored against the truth."""
    from deploy.vision_scenarios import Scenario, run_scenario

    cfg = {"name": "tiny", "table": {"width": 0.5, "height": 0.4},
           "robots": {"count": 6, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.1},
           "light": {"radius": 0.08, "x": 0.0, "y": 0.0, "profile": "gaussian"},
           "camera": {"width": 480, "height": 380, "px_per_mm": 0.9, "height_m": 1.2}}
    kept = []
    out = run_scenario(Scenario("tiny", cfg, frames=4), seed=2, keep=kept)
    assert out["frames"] == 4 and len(kept) == 4 and out["robot_frames"] == 24
    assert out["recall"] >= 0.9 and out["precision"] >= 0.9 and out["ms_per_frame"] > 0
    assert [f.seq for f, _, _ in kept] == [0, 1, 2, 3]


def test_a_ticks_stages_split_its_latency_from_the_capture():
    from deploy.loop import Tick
    from vision.sources import Frame

    t0 = 1.7e9
    wall = {"start": t0 + 0.001, "read": t0 + 0.012, "tracked": t0 + 0.100, "sensed": t0 + 0.101,
            "decided": t0 + 0.103, "commanded": t0 + 0.104, "observed": t0 + 0.110}
    tick = Tick(0, 0.0, None, None, None, None, Frame(np.zeros((2, 2), np.uint8), t0, 0), None, wall)
    st = tick.stages_ms()
    assert st.keys() == {"grab", "track", "controller", "light", "observers", "to_command", "to_backend"}
    assert st["grab"] == pytest.approx(12.0, abs=1e-3) and st["track"] == pytest.approx(88.0, abs=1e-3)
    assert st["controller"] == pytest.approx(2.0, abs=1e-3) and st["light"] == pytest.approx(1.0, abs=1e-3)
    assert st["observers"] == pytest.approx(6.0, abs=1e-3)
    assert st["to_command"] == pytest.approx(103.0, abs=1e-3) and st["to_backend"] == pytest.approx(104.0, abs=1e-3)
    # A state from another process: capture is the state's stamp.
    from arena.messages import ArenaState

    state = ArenaState(t0, 3, [0], [[0.0, 0.0]], [0.0])
    wall = {"start": t0 + 0.05, "received": t0 + 0.060, "taken": t0 + 0.061, "sensed": t0 + 0.063,
            "decided": t0 + 0.064, "commanded": t0 + 0.065}
    st = Tick(0, 0.0, state, None, None, None, None, None, wall).stages_ms()
    assert st["upstream"] == pytest.approx(60.0, abs=1e-3) and st["wake"] == pytest.approx(1.0, abs=1e-3)
    assert st["decode"] == pytest.approx(2.0, abs=1e-3) and st["to_command"] == pytest.approx(64.0, abs=1e-3)
