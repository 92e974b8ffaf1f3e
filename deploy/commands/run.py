"""``kbarena run --config lab.toml``: the loop on the table."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub):
    from deploy.logs import add_logging_args

    from ._console import add_console_arguments

    p = sub.add_parser(
        "run", help="run the loop on the table: camera, tracker, controller, light, recorder",
        description="Runs the pre-flight checks, then the whole loop: the configured camera (or --camera, a video "
                    "file, image folder or recorded run in its place) -> tracker -> controller -> SafeLight -> the "
                    "configured light backend, recorded into runs/<timestamp>/run.mcap. In one process, or with "
                    "--nodes as one process per node on loopback zenoh. Ctrl-C stops it; the light goes dark.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--config", type=Path, required=True, help="arena config (TOML) with [light_driver] and [lab]")
    p.add_argument("--camera", default=None, metavar="VIDEO",
                   help="video file, image folder, .mcap run or device number in place of the configured camera")
    p.add_argument("--controller", default=None, help="controller name (default: lab.controller)")
    p.add_argument("--nodes", action="store_true", help="one process per node (light, camera, controller, recorder)")
    p.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    p.add_argument("--out", type=Path, default=None, help="folder for run.mcap (default runs/<timestamp>)")
    p.add_argument("--no-record", action="store_true", help="do not record")
    p.add_argument("--background", action="append", default=[], metavar="IMAGE",
                   help="lamp-off reference image of the board (repeatable; in-process only)")
    p.add_argument("--live", action="store_true",
                   help="serve the loop to Foxglove over WebSocket (lab.live_host:live_port, loopback by default)")
    add_console_arguments(p, twin=False)
    add_logging_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from arena.config import load_config
    from arena.errors import ConfigError
    from deploy.lab import run_in_process, run_nodes
    from deploy.lab_config import lab_config
    from deploy.logs import setup_logging

    setup_logging(args)
    cfg = load_config(args.config)
    record = False if args.no_record else None
    if args.wait_for_start and not args.console:
        raise ConfigError(None, "--wait-for-start", "needs --console: only the console's start button starts the run")
    if args.nodes:
        console_args = None
        if args.console:
            console_args = [a for flag, v in (("--host", args.console_host), ("--port", args.console_port),
                                              ("--token", args.console_token)) if v is not None
                            for a in (flag, str(v))]
        if args.background:
            raise ConfigError(None, "--background", "with --nodes give the reference to the camera node")
        out = run_nodes(args.config, cfg, camera=args.camera, controller=args.controller, out_dir=args.out,
                        record=record, duration=args.duration, log_level=args.log_level, console_args=console_args,
                        wait_for_start=args.wait_for_start)
    else:
        import cv2

        refs = []
        for b in args.background:
            img = cv2.imread(str(b), cv2.IMREAD_COLOR)
            if img is None:
                raise ConfigError(str(b), None, "is not a readable image (--background)")
            refs.append(img)
        live = None
        lab = lab_config(cfg)
        if args.live or lab.live:
            from deploy.live import LiveView

            live = LiveView(cfg, host=lab.live_host, port=lab.live_port)
        from ._console import open_console

        try:
            with open_console(args, cfg) as console:
                out = run_in_process(cfg, camera=args.camera, controller=args.controller, out_dir=args.out,
                                     record=record, duration=args.duration, background=refs, live=live,
                                     console=console)
        finally:
            if live is not None:
                live.close()
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")
    return 0
