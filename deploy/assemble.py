"""An assembly plan run on the twin: twin -> state -> assembly controller -> light -> twin.

Built like the demo loop (``deploy.demo``): the state is the tracker's on the
twin's rendered frames or the twin's truth, the light goes through the same
safety filter and dead-man as on the table, and success is judged on the
truth: every part within its tolerance of its last waypoint.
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
from arena.light_config import light_driver_config
from arena.shapes import outline_on_table
from controller.assembly import AssemblyController
from controller.movement import PolicyController, load_movement_policies
from controller.plan import AssemblyPlan
from controller.routed import RoutedPolicyController
from light_driver import open_light
from sim.world import Twin

from .demo import POLICY_DIR, SHIPPED_POLICIES, _Progress, _tracking_error, _summarise_tracking
from .overlay import MAGENTA, YELLOW, draw_overlay

PLAN_DIR = Path(__file__).resolve().parent / "plans"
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


def arena_for_plan(base: ArenaConfig, plan: AssemblyPlan, model: str | None = None) -> ArenaConfig:
    """The base arena with the plan's parts, the swarm and light at the plan's start."""
    sx, sy = plan.swarm_xy
    robots = dataclasses.replace(base.robots, spawn_x=sx, spawn_y=sy, model=model or base.robots.model)
    light = dataclasses.replace(base.light, x=sx, y=sy)
    goal = dataclasses.replace(base.goal, part=plan.parts[0].id, time_limit=plan.time_limit)
    return dataclasses.replace(base, parts=plan.parts, robots=robots, light=light, goal=goal)


def assembly_controller(cfg: ArenaConfig, plan: AssemblyPlan, pusher: str = "hand",
                        policy_dir: Path = POLICY_DIR) -> AssemblyController:
    learned = None
    if pusher == "learned":
        movers = load_movement_policies([policy_dir / name for name in SHIPPED_POLICIES])

        def learned(w, router):
            mover = PolicyController(movers, w.part, (w.x, w.y), w.theta, position_tolerance=w.position_tolerance,
                                     angle_tolerance=w.angle_tolerance, decision_period=1.0,
                                     radius=cfg.light.radius, intensity=cfg.light.intensity)
            return RoutedPolicyController(router, mover)
    return AssemblyController(plan, (cfg.table.width, cfg.table.height), robot_radius=cfg.robots.radius,
                              light_radius=cfg.light.radius, intensity=cfg.light.intensity,
                              bound=cfg.table.polygon, learned=learned)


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


def _draw_plan(img, cam, cfg, plan, ctrl, scale):
    def poly(xy, colour, thick, closed=True):
        px = cam.project(np.c_[xy, np.zeros(len(xy))]) * scale
        cv2.polylines(img, [np.round(px * 16).astype(np.int32)], closed, colour, thick, cv2.LINE_AA, shift=4)
    parts = {p.id: p for p in plan.parts}
    for pid, w in plan.final_waypoints().items():
        poly(outline_on_table(parts[pid], w.pose), GREY, 1)
    for w in plan.waypoints:
        c = np.round(cam.project([[w.x, w.y, 0.0]])[0] * scale).astype(int)
        cv2.drawMarker(img, tuple(c), GREY, cv2.MARKER_TILTED_CROSS, 10, 1, cv2.LINE_AA)
    path = ctrl.path()
    if path is not None and len(path) > 1:
        poly(np.asarray(path), YELLOW, 1, closed=False)


def run_assembly(base: ArenaConfig, plan: AssemblyPlan, opts: AssembleOptions) -> dict:
    cfg = arena_for_plan(base, plan, opts.model)
    seed = cfg.sim.seed if opts.seed is None else opts.seed
    pusher = opts.pusher or plan.pusher
    twin = Twin(cfg, seed=seed)
    ctrl = assembly_controller(cfg, plan, pusher)
    light = open_light(light_driver_config(cfg), "twin", sink=twin, clock=lambda: twin.time,
                       stamp_clock=lambda: twin.time)
    steps = max(1, int(round(cfg.sim.action_period / cfg.sim.dt)))
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    camera = writer = pipeline = None
    if opts.video or opts.state == "tracker":
        from sim.camera import SyntheticCamera

        camera = SyntheticCamera.from_config(cfg, seed=seed)
    if opts.state == "tracker":
        from vision import Pipeline
        from vision.sources import Frame

        pipeline = Pipeline(cfg, camera.model)
        twin.set_light_target(twin.light.state.x, twin.light.state.y, 0.0)
        twin.step(1)
        pipeline.learn_background([camera.render(twin.scene())[0]])
    if opts.video:
        h = int(round(camera.model.height * opts.video_width / camera.model.width))
        video_path = opts.out_dir / "assemble.mp4"
        writer = cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*"mp4v"), opts.video_fps,
                                 (opts.video_width, h))
        if not writer.isOpened():
            raise RuntimeError(f"cannot open video writer for {video_path}")
    progress = _Progress(opts.quiet)
    wall0 = time.perf_counter()
    seq, frames, next_frame = 0, 0, 0.0
    trace, track_errors = [], []
    success = False
    ids = [p.id for p in plan.parts]
    small = lines = state = cmd = None
    try:
        while True:
            truth = twin.truth(seq=seq)
            img = None
            if pipeline is not None:
                img, _ = camera.render(twin.scene())
                state = pipeline.process(Frame(img, twin.time, seq, "twin"))
                track_errors.append(_tracking_error(state, truth))
            else:
                state = truth
            seq += 1
            cmd = ctrl.decide(state)
            poses = {p.id: p.pose for p in truth.parts}
            errors = part_errors(plan, poses)
            if opts.trace:
                trace.append([twin.time, cmd.x, cmd.y, ctrl.k] + [v for pid in ids for v in poses[pid]])
            if writer is not None and twin.time >= next_frame:
                if img is None:
                    img, _ = camera.render(twin.scene())
                small = cv2.resize(img, (opts.video_width, int(round(img.shape[0] * opts.video_width / img.shape[1]))),
                                   interpolation=cv2.INTER_AREA)
                _draw_plan(small, camera.model, cfg, plan, ctrl, opts.video_width / camera.model.width)
                w = ctrl.waypoint
                goal = None if w is None else (w.part, w.x, w.y, w.theta)
                lines = [f"t = {twin.time:6.1f} s   {plan.name} ({pusher}, {cfg.robots.model})", ctrl.phase]
                writer.write(draw_overlay(small, camera.model, cfg, state, goal, cmd, lines))
                frames += 1
                next_frame += opts.frame_every
            if ctrl.done:
                success = assembled(plan, errors)
                break
            if twin.time >= plan.time_limit:
                break
            worst = max(e[0] for e in errors.values())
            progress(twin.time, f"assemble: t = {twin.time:5.0f} s  {ctrl.phase}  worst part {worst * 1000:4.0f} mm")
            light.command(cmd)
            for _ in range(steps):
                light.tick()
                twin.step(1)
    finally:
        light.shutdown()
    status = light.status()
    if writer is not None:
        if small is not None:
            final = draw_overlay(small, camera.model, cfg, state, None, cmd,
                                 (lines or []) + ["assembled" if success else "not assembled"])
            for _ in range(int(opts.video_fps)):
                writer.write(final)
        writer.release()
    progress.close()
    final = plan.final_waypoints()
    report = {
        "plan": plan.name,
        "plan_file": plan.file,
        "success": success,
        "time_s": round(twin.time, 2) if success else None,
        "sim_time_s": round(twin.time, 2),
        "pusher": pusher,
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
        "video": "assemble.mp4" if writer is not None else None,
        "video_frames": frames,
        "light_final_state": status.state,
        "tracking": _summarise_tracking(track_errors) if track_errors else None,
        "wall_time_s": round(time.perf_counter() - wall0, 2),
    }
    atomic_write(opts.out_dir / "report.json", json.dumps(report, indent=2))
    if opts.trace:
        header = "time,light_x,light_y,waypoint," + ",".join(f"part{pid}_{k}" for pid in ids for k in ("x", "y", "theta"))
        rows = "\n".join(",".join(f"{v:.5f}" if isinstance(v, float) else str(v) for v in row) for row in trace)
        atomic_write(opts.out_dir / "trace.csv", header + "\n" + rows + "\n")
    return report
