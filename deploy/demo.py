"""The closed loop in one process: twin -> state -> baseline -> light -> twin.

The same step functions run here as in the lab; only where the state comes
from (the twin's truth or the tracker on the twin's rendered frames) and where
the light command goes (the twin's light) differ.
"""
from __future__ import annotations

import datetime as _dt
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from arena.config import ArenaConfig
from arena.geometry import wrap_angle
from arena.shapes import part_radius
from arena.light_config import light_driver_config
from controller.baseline import BaselineController, BaselineParams, Goal
from controller.movement import PolicyController, load_movement_policies
from controller.routed import RoutedPolicyController
from light_driver import open_light
from sim.world import Twin

from .overlay import draw_overlay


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


def policy_controller_for(cfg: ArenaConfig, policy_dir: Path = POLICY_DIR) -> RoutedPolicyController:
    """The shipped policies push; the baseline's router gathers the swarm and
    brings it round to the part between pushes."""
    movers = load_movement_policies([policy_dir / name for name in SHIPPED_POLICIES])
    g = cfg.goal
    mover = PolicyController(movers, g.part, (g.x, g.y), g.theta, position_tolerance=g.position_tolerance,
                             angle_tolerance=g.angle_tolerance, decision_period=1.0,
                             radius=cfg.light.radius, intensity=cfg.light.intensity)
    return RoutedPolicyController(baseline_for(cfg), mover)


def run_demo(cfg: ArenaConfig, opts: DemoOptions) -> dict:
    seed = cfg.sim.seed if opts.seed is None else opts.seed
    twin = Twin(cfg, seed=seed)
    # The light goes through the same safety filter and dead-man as on the
    # table, on the arena's clock, so the demo obeys the same limits.
    light = open_light(light_driver_config(cfg), "twin", sink=twin, clock=lambda: twin.time,
                       stamp_clock=lambda: twin.time)
    console = opts.console
    if console is not None:
        console.attach_light(light)
        ctrl = console.steer({"baseline": lambda: baseline_for(cfg), "policy": lambda: policy_controller_for(cfg)},
                             opts.controller, radius=cfg.light.radius, intensity=cfg.light.intensity)
    else:
        ctrl = baseline_for(cfg) if opts.controller == "baseline" else policy_controller_for(cfg)
    steps = max(1, int(round(cfg.sim.action_period / cfg.sim.dt)))
    opts.out_dir.mkdir(parents=True, exist_ok=True)
    camera = writer = pipeline = None
    if opts.video or opts.state == "tracker" or opts.console is not None:
        from sim.camera import SyntheticCamera

        camera = SyntheticCamera.from_config(cfg, seed=seed)
    if opts.state == "tracker":
        from vision import Pipeline
        from vision.sources import Frame

        pipeline = Pipeline(cfg, camera.model)
        # As at the table: one reference frame of the board with the lamp off
        # before the run, so the tracker knows the bare board under the light.
        lx, ly = twin.light.state.x, twin.light.state.y
        twin.set_light_target(lx, ly, 0.0)
        twin.step(1)
        pipeline.learn_background([camera.render(twin.scene())[0]])
    if opts.video:
        h = int(round(camera.model.height * opts.video_width / camera.model.width))
        video_path = opts.out_dir / "demo.mp4"
        writer = cv2.VideoWriter(str(video_path), cv2.VideoWriter_fourcc(*"mp4v"), opts.video_fps,
                                 (opts.video_width, h))
        if not writer.isOpened():
            raise RuntimeError(f"cannot open video writer for {video_path}")
    goal_pose = (cfg.goal.part, cfg.goal.x, cfg.goal.y, cfg.goal.theta)
    progress = _Progress(opts.quiet)
    wall0 = time.perf_counter()
    seq = 0
    next_frame = 0.0
    frames = 0
    cmd = None
    success = False
    trace = []
    track_errors = []
    try:
        while True:
            truth = twin.truth(seq=seq)
            img = None
            capture_wall = time.time()
            if pipeline is not None or console is not None:
                img, _ = camera.render(twin.scene())
            if pipeline is not None:
                state = pipeline.process(Frame(img, twin.time, seq, "twin"))
                track_errors.append(_tracking_error(state, truth))
            else:
                state = truth
            seq += 1
            cmd = ctrl.decide(state)
            # Success and errors are judged on the truth, whatever the controller saw.
            part = truth.part(cfg.goal.part)
            e_pos = math.hypot(cfg.goal.x - part.x, cfg.goal.y - part.y)
            e_rot = float(wrap_angle(cfg.goal.theta - part.theta))
            phase = getattr(ctrl, "phase", "policy")
            trace.append((twin.time, part.x, part.y, part.theta, cmd.x, cmd.y, phase))
            if console is not None:
                console.publish(img, capture_wall, twin.time, seq, state, cmd, light.status(), {
                    "goals": [{"part": cfg.goal.part, "x": cfg.goal.x, "y": cfg.goal.y, "theta": cfg.goal.theta}],
                    "errors": {cfg.goal.part: {"mm": round(e_pos * 1000, 1), "deg": round(math.degrees(e_rot), 1)}}})
                if console.stopped:
                    break
            if writer is not None and twin.time >= next_frame:
                if img is None:
                    img, _ = camera.render(twin.scene())
                small = cv2.resize(img, (opts.video_width, int(round(img.shape[0] * opts.video_width / img.shape[1]))),
                                   interpolation=cv2.INTER_AREA)
                lines = [f"t = {twin.time:6.1f} s   {opts.controller}: {phase}",
                         f"error {e_pos * 1000:5.0f} mm  {math.degrees(e_rot):+5.1f} deg"]
                writer.write(draw_overlay(small, camera.model, cfg, state, goal_pose, cmd, lines))
                frames += 1
                next_frame += opts.frame_every
            if e_pos <= cfg.goal.position_tolerance and abs(e_rot) <= cfg.goal.angle_tolerance:
                success = True
                break
            if twin.time >= cfg.goal.time_limit:
                break
            progress(twin.time, f"demo: t = {twin.time:5.0f} s  error {e_pos * 1000:4.0f} mm "
                                f"{math.degrees(e_rot):+5.1f} deg  [{phase}]")
            light.command(cmd)
            for _ in range(steps):
                light.tick()
                twin.step(1)
            if console is not None:
                console.pace(twin.time)
    finally:
        # Dark first, whatever ended the run.
        light.shutdown()
    status = light.status()
    if writer is not None:
        # Hold the final pose for a second so a viewer sees the result.
        for _ in range(int(opts.video_fps)):
            writer.write(draw_overlay(small, camera.model, cfg, state, goal_pose, cmd, lines + ["goal reached" if success else "time limit"]))
        writer.release()
    progress.close()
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
        "video": "demo.mp4" if writer is not None else None,
        "video_frames": frames,
        "light_final_state": status.state,
        "state_source": opts.state,
        "controller": opts.controller,
        "tracking": _summarise_tracking(track_errors) if track_errors else None,
        "wall_time_s": round(time.perf_counter() - wall0, 2),
    }
    (opts.out_dir / "report.json").write_text(json.dumps(report, indent=2))
    np.savetxt(opts.out_dir / "trace.csv", np.array([t[:6] for t in trace]), delimiter=",",
               header="time,part_x,part_y,part_theta,light_x,light_y", comments="", fmt="%.5f")
    return report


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
