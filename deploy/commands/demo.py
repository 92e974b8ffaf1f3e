"""``kbarena demo``: the twin, the hand-coded baseline, a square pushed to a goal pose."""
from __future__ import annotations

import argparse
from pathlib import Path

from arena.config import load_config

from ._console import add_console_arguments, open_console

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "configs" / "demo.toml"


def register(sub):
    p = sub.add_parser(
        "demo", help="push a part to a goal pose in the twin and write a video and report",
        description="Runs the closed loop on the twin: the baseline light controller pushes the goal part "
                    "to its goal pose. Writes demo.mp4 (camera view with overlays, H.264), run.mcap (the recording: "
                    "open it in Foxglove or replay it with kbarena replay), report.json and trace.csv "
                    "into runs/<timestamp>/ and prints a short summary.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="arena config (TOML)")
    p.add_argument("--out", type=Path, default=None, help="output folder (default runs/<timestamp>)")
    p.add_argument("--seed", type=int, default=None, help="override sim.seed")
    p.add_argument("--state", choices=("tracker", "truth"), default="tracker",
                   help="what the controller acts on: the tracker on the twin's rendered frames, "
                        "or the twin's ground truth")
    p.add_argument("--controller", choices=("baseline", "policy"), default="baseline",
                   help="the hand-coded baseline, or the shipped learned movement policies")
    p.add_argument("--no-video", action="store_true", help="skip rendering the video")
    p.add_argument("--no-record", action="store_true",
                   help="do not record the run (run.mcap: frames, states, commands, light status, events, config)")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    add_console_arguments(p)
    p.set_defaults(func=run)


def run(args) -> int:
    cfg = load_config(args.config)
    from deploy.demo import DemoOptions, default_out_dir, run_demo

    out = args.out or default_out_dir()
    with open_console(args, cfg) as console:
        report = run_demo(cfg, DemoOptions(out_dir=out, seed=args.seed, video=not args.no_video, quiet=args.quiet,
                                           state=args.state, controller=args.controller, console=console,
                                           record=not args.no_record))
    verdict = "reached the goal" if report["success"] else "did NOT reach the goal"
    t = report["time_to_goal_s"] if report["success"] else report["sim_time_s"]
    print(f"demo: {report['robots']} robots ({report['robot_model']}) {verdict} in {t:.0f} s of arena time; "
          f"final error {report['final_position_error_mm']:.0f} mm, {report['final_heading_error_deg']:+.1f} deg; "
          f"wrote {out}/")
    return 0 if report["success"] else 1
