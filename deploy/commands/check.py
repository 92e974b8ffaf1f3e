"""``kbarena check --config lab.toml``: the pre-flight checks, one line each."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub):
    from deploy.logs import add_logging_args

    p = sub.add_parser(
        "check", help="pre-flight: calibrations, camera, light bound, watchdog, light, e-stop round trip",
        description="One line per check (ok / FAIL); exit status 1 when any fails. Without --node the light backend "
                    "is opened in this process; with --node the light node is asked over zenoh.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--config", type=Path, required=True, help="arena config (TOML)")
    p.add_argument("--camera", default=None, metavar="VIDEO", help="a stand-in for the configured camera")
    p.add_argument("--node", action="store_true", help="ask the light node over zenoh instead of opening the backend")
    p.add_argument("--no-light", action="store_true", help="skip the light checks that need the lamp")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint of the light node (repeatable; overrides zenoh.connect)")
    add_logging_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from arena.config import load_config
    from arena.light_config import light_driver_config
    from arena.topics import Topics
    from deploy.logs import setup_logging
    from deploy.preflight import Check, preflight

    setup_logging(args)
    cfg = load_config(args.config)
    light = session = None
    extra = []
    try:
        if not args.no_light:
            ld = light_driver_config(cfg)
            if args.node:
                from deploy.light_node import open_session
                from deploy.nodes import zenoh_from_args

                session = open_session(zenoh_from_args(ld.zenoh, args.connect, None), cfg.file)
            else:
                from light_driver import open_light

                try:
                    light = open_light(ld)
                except Exception as e:  # a lamp that does not open is a failed check, not a crash
                    extra.append(Check("light", False, f"backend {ld.backend}: {e}"))
        checks = preflight(cfg, camera=args.camera, light=light, session=session, topics=Topics(cfg.name))
    finally:
        if light is not None:
            light.shutdown()
        if session is not None:
            session.close()
    checks += extra
    for c in checks:
        print(c.line(), flush=True)
    return 0 if all(c.ok for c in checks) else 1
