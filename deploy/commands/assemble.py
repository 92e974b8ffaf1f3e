"""``kbarena assemble``: an assembly plan run on the twin, with video and report."""
from __future__ import annotations

import argparse
from pathlib import Path

from arena.config import load_config
from arena.errors import ConfigError

from ._console import add_console_arguments, open_console

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "demo.toml"
PLAN_DIR = Path(__file__).resolve().parent.parent / "plans"


def resolve_plan(name: str) -> Path:
    """A plan file path, or the name of a shipped plan in deploy/plans/."""
    p = Path(name)
    if p.suffix == ".toml" or p.exists():
        return p
    shipped = PLAN_DIR / f"{name}.toml"
    if shipped.exists():
        return shipped
    names = ", ".join(sorted(q.stem for q in PLAN_DIR.glob("*.toml")))
    raise ConfigError(name, None, f"no such plan file or shipped plan; shipped plans are {names}")


def register(sub):
    p = sub.add_parser(
        "assemble", help="run an assembly plan in the twin and write a video, report and trace",
        description="Runs an assembly plan on the twin: the swarm, led by the light along A* paths between "
                    "pushes, brings each part through its waypoints in order. Writes assemble.mp4 (camera view "
                    "with the plan, the waypoints and the A* path drawn), report.json (per waypoint: time; per "
                    "part: final errors; overall success and time) and trace.csv into runs/<timestamp>/.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--plan", required=True,
                   help="plan file (TOML) or the name of a shipped plan (four-squares, c-and-t, l-and-l, two-squares)")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG,
                   help="arena config: table, robots, light, camera (its parts and goal are replaced by the plan's)")
    p.add_argument("--seed", type=int, default=None, help="override sim.seed")
    p.add_argument("--model", choices=("direct", "phototaxis"), default=None,
                   help="robot locomotion model (default: the config's robots.model)")
    p.add_argument("--pusher", choices=("hand", "learned"), default=None,
                   help="hand-coded pusher or the shipped learned movement policies (default: the plan's)")
    p.add_argument("--state", choices=("tracker", "truth"), default="tracker",
                   help="what the controller acts on: the tracker on the twin's frames, or the twin's truth")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<timestamp>)")
    p.add_argument("--no-video", action="store_true", help="skip rendering the video")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    add_console_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from controller.plan import load_plan
    from deploy.assemble import AssembleOptions, run_assembly
    from deploy.demo import default_out_dir

    cfg = load_config(args.config)
    plan = load_plan(resolve_plan(args.plan), cfg.table)
    out = args.out or default_out_dir()
    with open_console(args, cfg) as console:
        r = run_assembly(cfg, plan, AssembleOptions(out_dir=out, seed=args.seed, model=args.model,
                                                    pusher=args.pusher, state=args.state, video=not args.no_video,
                                                    quiet=args.quiet, console=console))
    verdict = f"assembled in {r['time_s']:.0f} s" if r["success"] else f"NOT assembled after {r['sim_time_s']:.0f} s"
    print(f"assemble: {r['plan']} with {r['robots']} robots ({r['robot_model']}, {r['pusher']} pusher) {verdict} "
          f"of arena time; worst part {r['max_position_error_mm']:.0f} mm, {r['max_heading_error_deg']:.1f} deg; "
          f"wrote {out}/")
    return 0 if r["success"] else 1
