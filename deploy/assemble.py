"""An assembly plan run on the twin, on the one loop (:mod:`deploy.loop`):
twin -> state -> assembly controller -> ``SafeLight`` -> the twin's light.

The twin's pieces of the loop are the demo's (:func:`deploy.demo.twin_light`,
``twin_plant``, ``twin_tracker``): the state is the tracker's on the twin's
rendered frames or the twin's truth, and success is judged on the truth:
every part within its tolerance of its last waypoint.
"""
from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from arena.atomic import atomic_write
from arena.config import ArenaConfig
from arena.geometry import wrap_angle
from arena.shapes import outline_on_table
from controller.assembly import AssemblyController, AssemblyParams
from controller.movement import PolicyController, load_movement_policies
from controller.plan import AssemblyPlan
from controller.routed import RoutedPolicyController
from sim.world import Twin

from .demo import (POLICY_DIR, SHIPPED_POLICIES, _Progress, _summarise_tracking, _tracking_error, twin_light,
                   twin_plant, twin_tracker)
from .loop import Loop, Observer, Tick, TruthPerception
from .overlay import YELLOW
from .video import OverlayVideo

PLAN_DIR = Path(__file__).resolve().parent / "plans"
# The assembly controller's settings per robot model (``AssemblyParams``):
# - ``coast_time``: how long (s) a part slides on at its speed once its push
#   stops. Measured on the twin, a square pushed by phototaxis robots at
#   3-8 mm/s goes on by 7-15 mm in the next 5 s (with the light sent to the
#   swarm's median, the quickest stop tried); by direct robots 2-6 mm.
# - ``release`` (whether the light leaves a stopped push at once): phototaxis
#   robots left with the light over the part push it on; direct robots stop
#   as soon as the light moves back, and with the release the first push of
#   c-and-t took 373-494 s instead of 175-178 s (seeds 0-2).
# - ``release_on_arrival``: with direct robots the light leaves a part that
#   has arrived at once. Left to crawl back, it drew them on and they shoved
#   the square 3-4 cm past its place (four-squares seed 0 failed at the time
#   limit; with it, 1128 s; seed 1 of c-and-t 527 s instead of 713 s).
# The other ways of keeping a push from carrying its part on into its
# neighbours (release_within, stop_margin, defer_refused, press_fallback) are
# not on: with direct robots the release near the goal slowed c-and-t again
# (seed 1: 1108 s) and lost l-and-l seed 1.
MODEL_PARAMS: dict[str, dict] = {"direct": {"release": False, "release_on_arrival": True},
                                 "phototaxis": {"coast_time": 2.0}}
GREY = (150, 150, 150)


@dataclass(frozen=True)
class AssembleOptions:
    out_dir: Path
    seed: int | None = None
    model: str | None = None          # robots.model override: "direct" | "phototaxis"
    pusher: str | None = None         # "hand" | "learned"; None: the plan's
    state: str = "tracker"            # "tracker" | "truth"
    video: bool = True
    video_width: int = 960
    frame_every: float = 4.0          # s of arena time per video frame
    video_fps: float = 15.0
    quiet: bool = False
    trace: bool = True
    # A live operator console (deploy.console.session.ConsoleSession), or None.
    console: object | None = None


def arena_for_plan(base: ArenaConfig, plan: AssemblyPlan, model: str | None = None) -> ArenaConfig:
    """The base arena with the plan's parts, the swarm and light at the plan's start."""
    sx, sy = plan.swarm_xy
    robots = dataclasses.replace(base.robots, spawn_x=sx, spawn_y=sy, model=model or base.robots.model)
    light = dataclasses.replace(base.light, x=sx, y=sy)
    goal = dataclasses.replace(base.goal, part=plan.parts[0].id, time_limit=plan.time_limit)
    return dataclasses.replace(base, parts=plan.parts, robots=robots, light=light, goal=goal)


def policy_files(model: str, policy_dir: Path = POLICY_DIR) -> list[Path]:
    """The shipped movement policies for ``model``: each ``w``'s policy
    trained with that robot model where there is one, the ``direct`` one
    otherwise."""
    out = []
    for name in SHIPPED_POLICIES:
        own = policy_dir / name.replace(".npz", f"_{model}.npz")
        out.append(own if model != "direct" and own.exists() else policy_dir / name)
    return out


def assembly_controller(cfg: ArenaConfig, plan: AssemblyPlan, pusher: str = "hand",
                        policy_dir: Path = POLICY_DIR) -> AssemblyController:
    learned = None
    if pusher == "learned":
        movers = load_movement_policies(policy_files(cfg.robots.model, policy_dir))

        def learned(w, router):
            mover = PolicyController(movers, w.part, (w.x, w.y), w.theta, position_tolerance=w.position_tolerance,
                                     angle_tolerance=w.angle_tolerance, decision_period=1.0,
                                     radius=cfg.light.radius, intensity=cfg.light.intensity)
            return RoutedPolicyController(router, mover)
    model = cfg.robots.model
    params = AssemblyParams(**MODEL_PARAMS.get(model, {}))
    return AssemblyController(plan, (cfg.table.width, cfg.table.height), robot_radius=cfg.robots.radius,
                              light_radius=cfg.light.radius, intensity=cfg.light.intensity,
                              bound=cfg.table.polygon, learned=learned, params=params)


def part_errors(plan: AssemblyPlan, poses: dict[int, np.ndarray]) -> dict[int, tuple[float, float]]:
    """Per part: distance (m) and heading error (rad) from its last waypoint."""
    out = {}
    for pid, w in plan.final_waypoints().items():
        q = poses[pid]
        out[pid] = (math.hypot(w.x - q[0], w.y - q[1]), float(wrap_angle(w.theta - q[2])))
    return out


def assembled(plan: AssemblyPlan, errors: dict[int, tuple[float, float]]) -> bool:
    final = plan.final_waypoints()
    return all(errors[p][0] <= final[p].position_tolerance and abs(errors[p][1]) <= final[p].angle_tolerance
               for p in final)


def _plan_layer(cam, plan: AssemblyPlan, ctrl: AssemblyController):
    """``OverlayVideo.decorate``: every part's place in grey, the waypoints,
    and the A* path the light is leading the swarm along, in yellow."""
    parts = {p.id: p for p in plan.parts}

    def draw(img, scale):
        def poly(xy, colour, thick, closed=True):
            px = cam.project(np.c_[xy, np.zeros(len(xy))]) * scale
            cv2.polylines(img, [np.round(px * 16).astype(np.int32)], closed, colour, thick, cv2.LINE_AA, shift=4)
        for pid, w in plan.final_waypoints().items():
            poly(outline_on_table(parts[pid], w.pose), GREY, 1)
        for w in plan.waypoints:
            c = np.round(cam.project([[w.x, w.y, 0.0]])[0] * scale).astype(int)
            cv2.drawMarker(img, tuple(int(v) for v in c), GREY, cv2.MARKER_TILTED_CROSS, 10, 1, cv2.LINE_AA)
        path = ctrl.path()
        if path is not None and len(path) > 1:
            poly(np.asarray(path), YELLOW, 1, closed=False)
    return draw


class _AssemblyWatch(Observer):
    """Judges every step on the twin's truth: each part's error from its place,
    the trace, how well the tracker did, the progress line."""

    def __init__(self, plan: AssemblyPlan, ctrl: AssemblyController, progress, trace: bool):
        self.plan, self.ctrl, self.progress, self.keep = plan, ctrl, progress, trace
        self.ids = [p.id for p in plan.parts]
        self.errors: dict[int, tuple[float, float]] = {}
        self.trace: list[list] = []
        self.track_errors: list[dict] = []

    def assembled(self) -> bool:
        return bool(self.errors) and assembled(self.plan, self.errors)

    def on_tick(self, tick: Tick) -> None:
        poses = {p.id: p.pose for p in tick.truth.parts}
        self.errors = part_errors(self.plan, poses)
        if tick.frame is not None:
            self.track_errors.append(_tracking_error(tick.state, tick.truth))
        cmd = tick.command
        if self.keep and cmd is not None:
            self.trace.append([tick.t, cmd.x, cmd.y, self.ctrl.k] + [float(v) for pid in self.ids for v in poses[pid]])
        worst = max(e[0] for e in self.errors.values())
        self.progress(tick.t, f"assemble: t = {tick.t:5.0f} s  {self.ctrl.phase}  worst part {worst * 1000:4.0f} mm")


def _console_info(plan: AssemblyPlan, ctrl: AssemblyController, watch: _AssemblyWatch) -> dict:
    """The plan's waypoints (the current one marked), the A* path and each part's error, for the console."""
    now = ctrl.waypoint
    path = ctrl.path()
    finals = list(plan.final_waypoints().values())
    goals = [{"part": w.part, "x": w.x, "y": w.y, "theta": w.theta, "current": w == now} for w in finals]
    if now is not None and now not in finals:
        goals.append({"part": now.part, "x": now.x, "y": now.y, "theta": now.theta, "current": True})
    return {"goals": goals,
            "path": [] if path is None else [[float(p[0]), float(p[1])] for p in path],
            "errors": {pid: {"mm": round(e[0] * 1000, 1), "deg": round(math.degrees(e[1]), 1)}
                       for pid, e in watch.errors.items()}}


def run_assembly(base: ArenaConfig, plan: AssemblyPlan, opts: AssembleOptions) -> dict:
    """Run ``plan`` on the twin on the one loop; writes report.json, trace.csv
    and assemble.mp4 into ``opts.out_dir`` and returns the report."""
    cfg = arena_for_plan(base, plan, opts.model)
    seed = cfg.sim.seed if opts.seed is None else opts.seed
    pusher = opts.pusher or plan.pusher
    twin = Twin(cfg, seed=seed)
    ctrl = assembly_controller(cfg, plan, pusher)
    light = twin_light(cfg, twin)
    console = opts.console
    steered = ctrl
    if console is not None:
        console.use_config(cfg)
        console.attach_light(light)
        steered = console.steer({pusher: lambda: ctrl}, pusher, radius=cfg.light.radius,
                                intensity=cfg.light.intensity)
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    camera = None
    if opts.video or opts.state == "tracker" or console is not None:
        from sim.camera import SyntheticCamera

        camera = SyntheticCamera.from_config(cfg, seed=seed)
    perception = twin_tracker(cfg, twin, camera)[0] if opts.state == "tracker" else TruthPerception(twin)
    progress = _Progress(opts.quiet)
    watch = _AssemblyWatch(plan, ctrl, progress, opts.trace)
    observers: list[Observer] = [watch]
    video = None
    if opts.video:
        def goal():
            w = ctrl.waypoint
            return None if w is None else (w.part, w.x, w.y, w.theta)

        video = OverlayVideo(opts.out_dir / "assemble.mp4", cfg, camera.model, goal, width=opts.video_width,
                             fps=opts.video_fps, every=opts.frame_every,
                             text=lambda tick: [f"t = {tick.t:6.1f} s   {plan.name} ({pusher}, {cfg.robots.model})",
                                                ctrl.phase],
                             render=lambda: camera.render(twin.scene())[0], hold=1.0,
                             end_text=lambda: "assembled" if watch.assembled() else "not assembled",
                             decorate=_plan_layer(camera.model, plan, ctrl))
        observers.append(video)
    plant = twin_plant(cfg, twin, light)
    if console is not None:
        from .console.observer import ConsoleObserver
        from .demo import _PacedPlant

        observers.append(ConsoleObserver(console, info=lambda tick: _console_info(plan, ctrl, watch),
                                         scene=twin.scene, render=lambda scene: camera.render(scene)[0]))
        plant = _PacedPlant(plant, console, twin)
    wall0 = time.perf_counter()
    loop = Loop(perception, steered, light, plant=plant, clock=lambda: twin.time,
                observers=observers, strict=True)
    result = loop.run(until=lambda tick: ctrl.done or tick.t >= plan.time_limit
                      or (console is not None and console.stopped))
    progress.close()
    success = ctrl.done and watch.assembled()
    errors = watch.errors
    final = plan.final_waypoints()
    report = {
        "plan": plan.name,
        "plan_file": plan.file,
        "success": success,
        "time_s": round(twin.time, 2) if success else None,
        "sim_time_s": round(twin.time, 2),
        "pusher": pusher,
        "policies": [f.name for f in policy_files(cfg.robots.model)] if pusher == "learned" else None,
        "robot_model": cfg.robots.model,
        "robots": cfg.robots.count,
        "seed": seed,
        "state_source": opts.state,
        "waypoints": [
            {"index": r.index, "part": r.part, "started_s": round(r.started, 2),
             "reached_s": None if r.reached is None else round(r.reached, 2),
             "duration_s": None if r.reached is None else round(r.reached - r.started, 2),
             "push_back": r.replaced}
            for r in ctrl.records],
        "parts": {str(pid): {"position_error_mm": round(errors[pid][0] * 1000, 2),
                             "heading_error_deg": round(math.degrees(errors[pid][1]), 2),
                             "within_tolerance": bool(errors[pid][0] <= final[pid].position_tolerance
                                                      and abs(errors[pid][1]) <= final[pid].angle_tolerance)}
                  for pid in final},
        "max_position_error_mm": round(max(e[0] for e in errors.values()) * 1000, 2),
        "max_heading_error_deg": round(max(abs(math.degrees(e[1])) for e in errors.values()), 2),
        "video": "assemble.mp4" if video is not None else None,
        "video_frames": video.frames if video is not None else 0,
        "light_final_state": result.light.state if result.light is not None else None,
        "tracking": _summarise_tracking(watch.track_errors) if watch.track_errors else None,
        "wall_time_s": round(time.perf_counter() - wall0, 2),
    }
    atomic_write(opts.out_dir / "report.json", json.dumps(report, indent=2))
    if opts.trace:
        ids = watch.ids
        header = "time,light_x,light_y,waypoint," + ",".join(f"part{pid}_{k}" for pid in ids for k in ("x", "y", "theta"))
        rows = "\n".join(",".join(f"{v:.5f}" if isinstance(v, float) else str(v) for v in row) for row in watch.trace)
        atomic_write(opts.out_dir / "trace.csv", header + "\n" + rows + "\n")
    return report
