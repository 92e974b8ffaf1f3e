"""The twin demo on the one loop (:mod:`deploy.loop`): twin -> rendered frame
-> tracker -> controller -> ``SafeLight`` -> the twin's light.

Only where the state comes from (the twin's truth or the tracker on the twin's
rendered frames) and where the light command goes (the twin's light) differ
from the table. :func:`twin_light`, :func:`twin_plant` and :func:`twin_tracker`
are the twin's pieces of the loop, for any command that runs one.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from arena.config import ArenaConfig
from arena.geometry import at_goal, goal_errors
from arena.shapes import part_radius
from arena.light_config import light_driver_config
from controller.baseline import BaselineController, BaselineParams, Goal
from controller.movement import PolicyController, load_movement_policies
from arena.atomic import atomic_write
from light_driver import open_light
from sim.world import Twin

from .loop import Loop, Observer, Tick, TrackerPerception, TruthPerception, TwinPlant
from .video import OverlayVideo


@dataclass(frozen=True)
class DemoOptions:
    out_dir: Path
    seed: int | None = None
    video: bool = True
    video_width: int = 960
    # One video frame per this many seconds of arena time.
    frame_every: float = 2.0
    video_fps: float = 15.0
    quiet: bool = False
    # "tracker": the controller acts on what the tracker sees in the twin's
    # rendered frames; "truth": on the twin's ground truth.
    state: str = "tracker"
    # "baseline": the hand-coded gather-and-push controller; "policy": the
    # shipped AC-REPS movement policies (square, w = 0, 0.5, 1).
    controller: str = "baseline"
    # Record the run (frames, states, commands, light status, events, config)
    # into out_dir/run.mcap for Foxglove and ``kbarena replay``.
    record: bool = True
    # A live operator console (deploy.console.ConsoleSession), or None.
    console: object | None = None


def baseline_for(cfg: ArenaConfig) -> BaselineController:
    g = cfg.goal
    part = next(p for p in cfg.parts if p.id == g.part)
    params = BaselineParams(part_radius=part_radius(part), robot_radius=cfg.robots.radius,
                            light_radius=cfg.light.radius, intensity=cfg.light.intensity)
    goal = Goal(g.part, g.x, g.y, g.theta, g.position_tolerance, g.angle_tolerance)
    return BaselineController(goal, params, bound=cfg.table.polygon)


class _Progress:
    """One rewritten line on a terminal; a line every ``every`` seconds of arena time otherwise."""

    def __init__(self, quiet: bool, every: float = 60.0):
        self.quiet = quiet
        self.tty = sys.stderr.isatty()
        self.every = every
        self.next = 0.0

    def __call__(self, t: float, msg: str):
        if self.quiet:
            return
        if self.tty:
            sys.stderr.write("\r" + msg.ljust(78))
            sys.stderr.flush()
        elif t >= self.next:
            sys.stderr.write(msg + "\n")
            self.next += self.every

    def close(self):
        if self.tty and not self.quiet:
            sys.stderr.write("\n")


POLICY_DIR = Path(__file__).resolve().parent / "policies"
SHIPPED_POLICIES = ("square_w0.npz", "square_w05.npz", "square_w1.npz")
# The demo's set: the push and the turner, the turner alone within three
# position tolerances of the goal (with w = 0.5 in the set, its push frame on a
# small, swinging position error sent the swarm round the part, dragging it
# further off in heading: 13 of 20 seeds, against 18).
DEMO_POLICIES = ("square_w0.npz", "square_w1.npz")
DEMO_IN_PLACE = 3.0


def policy_controller_for(cfg: ArenaConfig, policy_dir: Path = POLICY_DIR) -> PolicyController:
    """The shipped policies (for the config's robot model) move the part on their own:
    their prior mean brings the swarm round the part, so no router is needed."""
    suffix = "_phototaxis" if cfg.robots.model == "phototaxis" else ""
    names = [n.replace(".npz", f"{suffix}.npz") for n in DEMO_POLICIES]
    movers = load_movement_policies([policy_dir / n for n in names])
    g = cfg.goal
    return PolicyController(movers, g.part, (g.x, g.y), g.theta, position_tolerance=g.position_tolerance,
                            angle_tolerance=g.angle_tolerance, decision_period=1.0,
                            radius=cfg.light.radius, intensity=cfg.light.intensity, in_place=DEMO_IN_PLACE)


def twin_light(cfg: ArenaConfig, twin):
    """``SafeLight`` around the twin backend, on the twin's clock: the twin's
    light obeys the same safety filter, limits and dead-man as the table's."""
    return open_light(light_driver_config(cfg), "twin", sink=twin, clock=lambda: twin.time,
                      stamp_clock=lambda: twin.time)


def twin_plant(cfg: ArenaConfig, twin, light) -> TwinPlant:
    """Physics for one ``sim.action_period`` per loop step; the light ticks every
    physics step when it travels (``motion = "target"``), once per command when
    each command is one capped jump (``"step"``)."""
    steps = max(1, int(round(cfg.sim.action_period / cfg.sim.dt)))
    return TwinPlant(twin, light, steps, tick_light="step" if cfg.light.motion == "target" else "command")


def twin_tracker(cfg: ArenaConfig, twin, camera, recorder=None):
    """The tracker on the twin's rendered frames, through a frame source (so
    corrupt, frozen and dropped frames are caught as on the table).

    The board is learned first from one frame with the lamp off, as at the
    table; returns the perception and that reference image. With a
    ``recorder`` (:class:`deploy.recorder.RunRecorder`) the reference and
    every frame are recorded as the tracker sees them."""
    from vision import Pipeline
    from vision.sources import CallableSource

    pipeline = Pipeline(cfg, camera.model)
    lx, ly = twin.light.state.x, twin.light.state.y
    twin.set_light_target(lx, ly, 0.0)
    twin.step(1)
    reference = camera.render(twin.scene())[0]
    if recorder is not None:
        reference = recorder.reference(reference, twin.time)
    pipeline.learn_background([reference])
    counter = [0]

    def grab():
        img, _ = camera.render(twin.scene())
        truth = twin.truth(seq=counter[0])
        counter[0] += 1
        return img, twin.time, truth

    source = CallableSource(grab, fps=1.0 / cfg.sim.action_period, name="twin")
    if recorder is not None:
        source = recorder.wrap(source)
    return TrackerPerception(source, pipeline), reference


class _DemoWatch(Observer):
    """Judges every step on the twin's truth (whatever the controller saw):
    goal errors, the trace, how well the tracker did, the progress line."""

    def __init__(self, cfg: ArenaConfig, controller_name: str, progress: "_Progress"):
        self.cfg = cfg
        self.name = controller_name
        self.progress = progress
        self.trace = []
        self.track_errors = []
        self.e_pos = self.e_rot = float("nan")
        self.pose = None
        self.phase = ""

    def at_goal(self) -> bool:
        g = self.cfg.goal
        return self.pose is not None and at_goal(self.pose, (g.x, g.y, g.theta), g.position_tolerance,
                                                 g.angle_tolerance)

    def on_tick(self, tick: Tick) -> None:
        g = self.cfg.goal
        truth = tick.truth
        part = truth.part(g.part)
        self.pose = part.pose
        e_xy, e_rot = goal_errors(part.pose, (g.x, g.y, g.theta))
        self.e_pos = float(np.hypot(*e_xy))
        self.e_rot = float(e_rot)
        if tick.frame is not None:
            self.track_errors.append(_tracking_error(tick.state, truth))
        cmd = tick.command
        self.trace.append((tick.t, part.x, part.y, part.theta, cmd.x, cmd.y))
        self.progress(tick.t, f"demo: t = {tick.t:5.0f} s  error {self.e_pos * 1000:4.0f} mm "
                              f"{math.degrees(self.e_rot):+5.1f} deg  [{self.phase}]")

    def lines(self, tick: Tick) -> list[str]:
        return [f"t = {tick.t:6.1f} s   {self.name}: {self.phase}",
                f"error {self.e_pos * 1000:5.0f} mm  {math.degrees(self.e_rot):+5.1f} deg"]


class _Phase(Observer):
    """The controller's phase (gather, approach, push ...) for the overlay and trace."""

    def __init__(self, ctrl, watch: _DemoWatch):
        self.ctrl, self.watch = ctrl, watch

    def on_tick(self, tick: Tick) -> None:
        self.watch.phase = getattr(self.ctrl, "phase", "policy")


class _PacedPlant:
    """The twin's physics, then the console's pacing (real time for a watcher)."""

    def __init__(self, plant, console, twin):
        self.plant, self.console, self.twin = plant, console, twin

    def start(self):
        self.plant.start()

    def advance(self):
        self.plant.advance()
        self.console.pace(self.twin.time)

    def stop(self):
        self.plant.stop()


def run_demo(cfg: ArenaConfig, opts: DemoOptions) -> dict:
    seed = cfg.sim.seed if opts.seed is None else opts.seed
    twin = Twin(cfg, seed=seed)
    light = twin_light(cfg, twin)
    console = opts.console
    if console is not None:
        console.attach_light(light)
        ctrl = console.steer({"baseline": lambda: baseline_for(cfg), "policy": lambda: policy_controller_for(cfg)},
                             opts.controller, radius=cfg.light.radius, intensity=cfg.light.intensity)
    else:
        ctrl = baseline_for(cfg) if opts.controller == "baseline" else policy_controller_for(cfg)
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    camera = None
    if opts.video or opts.state == "tracker" or console is not None:
        from sim.camera import SyntheticCamera

        camera = SyntheticCamera.from_config(cfg, seed=seed)
    recorder = None
    if opts.record:
        from .recorder import RunRecorder

        # The twin's frames are born raw and its clock waits for the loop: the
        # JPEG round trip in the loop's thread costs nothing and makes replay exact.
        recorder = RunRecorder(opts.out_dir / "run.mcap", cfg, camera=camera.model if camera is not None else None,
                               frames="jpeg", meta={"controller": opts.controller, "state": opts.state, "seed": seed,
                                     "source": "twin"})
    if opts.state == "tracker":
        perception, _ = twin_tracker(cfg, twin, camera, recorder)
    else:
        perception = TruthPerception(twin)
    progress = _Progress(opts.quiet)
    watch = _DemoWatch(cfg, opts.controller, progress)
    observers: list[Observer] = [_Phase(ctrl, watch), watch]
    video = None
    if opts.video:
        goal_pose = (cfg.goal.part, cfg.goal.x, cfg.goal.y, cfg.goal.theta)
        video = OverlayVideo(opts.out_dir / "demo.mp4", cfg, camera.model, goal_pose, width=opts.video_width,
                             fps=opts.video_fps, every=opts.frame_every, text=watch.lines,
                             render=lambda: camera.render(twin.scene())[0], hold=1.0,
                             end_text=lambda: "goal reached" if watch.at_goal() else "time limit")
        observers.append(video)
    if recorder is not None:
        observers.append(recorder)
    plant = twin_plant(cfg, twin, light)
    if console is not None:
        from .console.observer import ConsoleObserver

        g = cfg.goal
        observers.append(ConsoleObserver(console, info=lambda tick: {
            "goals": [{"part": g.part, "x": g.x, "y": g.y, "theta": g.theta}],
            "errors": {g.part: {"mm": round(watch.e_pos * 1000, 1), "deg": round(math.degrees(watch.e_rot), 1)}}},
            scene=twin.scene, render=lambda scene: camera.render(scene)[0]))
        plant = _PacedPlant(plant, console, twin)
    wall0 = time.perf_counter()
    loop = Loop(perception, ctrl, light, plant=plant, clock=lambda: twin.time, observers=observers, strict=True)
    # The time limit is judged after the step, as the truth is: a run that ends
    # on time still reports its last state.
    result = loop.run(until=lambda tick: watch.at_goal() or tick.t >= cfg.goal.time_limit
                      or (console is not None and console.stopped))
    success = watch.at_goal()
    progress.close()
    e_pos, e_rot = watch.e_pos, watch.e_rot
    report = {
        "success": success,
        "time_to_goal_s": round(twin.time, 2) if success else None,
        "sim_time_s": round(twin.time, 2),
        "final_position_error_mm": round(e_pos * 1000, 2),
        "final_heading_error_deg": round(math.degrees(e_rot), 2),
        "goal": {"part": cfg.goal.part, "x": cfg.goal.x, "y": cfg.goal.y, "theta_deg": math.degrees(cfg.goal.theta)},
        "robots": cfg.robots.count,
        "robot_model": cfg.robots.model,
        "seed": seed,
        "config": cfg.file,
        "video": "demo.mp4" if video is not None else None,
        "video_frames": video.frames if video is not None else 0,
        "recording": "run.mcap" if recorder is not None else None,
        "recording_dropped_frames": recorder.dropped if recorder is not None else None,
        "light_final_state": result.light.state if result.light is not None else None,
        "state_source": opts.state,
        "controller": opts.controller,
        "tracking": _summarise_tracking(watch.track_errors) if watch.track_errors else None,
        "frame_source": _source_stats(perception),
        "wall_time_s": round(time.perf_counter() - wall0, 2),
    }
    atomic_write(opts.out_dir / "report.json", json.dumps(report, indent=2))
    rows = "\n".join(",".join(f"{v:.5f}" for v in row) for row in watch.trace)
    atomic_write(opts.out_dir / "trace.csv", "time,part_x,part_y,part_theta,light_x,light_y\n" + rows + "\n")
    return report


def _source_stats(perception) -> dict | None:
    src = getattr(perception, "source", None)
    if src is None:
        return None
    st = src.stats
    return {"frames": st.frames, "corrupt": st.corrupt, "frozen": st.frozen, "dropped": st.dropped}


def _tracking_error(state, truth) -> dict:
    """How far what the tracker reported is from the truth, this frame."""
    out = {"robots_seen": int(state.n_robots), "robots": int(truth.n_robots)}
    if state.n_robots and truth.n_robots:
        d = np.linalg.norm(state.robot_xy[:, None, :] - truth.robot_xy[None, :, :], axis=2)
        out["robot_mm"] = float(np.median(d.min(axis=1)) * 1000)
    seen = {p.id: p for p in state.parts}
    for p in truth.parts:
        if p.id in seen:
            out["part_mm"] = float(math.hypot(seen[p.id].x - p.x, seen[p.id].y - p.y) * 1000)
    return out


def _summarise_tracking(errors: list[dict]) -> dict:
    def med(key):
        vals = [e[key] for e in errors if key in e]
        return round(float(np.median(vals)), 2) if vals else None
    return {"frames": len(errors), "median_robot_mm": med("robot_mm"), "median_part_mm": med("part_mm"),
            "mean_robots_seen": round(float(np.mean([e["robots_seen"] for e in errors])), 2),
            "frames_without_part": sum("part_mm" not in e for e in errors)}


def default_out_dir(root: Path = Path("runs")) -> Path:
    return root / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
