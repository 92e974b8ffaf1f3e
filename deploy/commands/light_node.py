"""``kbarena node light``: run the light node (safety, watchdog, backend) on zenoh."""
from __future__ import annotations

import argparse
from pathlib import Path


def node_group(sub):
    """The ``node`` subcommand's own subparsers, created once and shared by every
    module that adds a node kind (``kbarena node light``, ``kbarena node vision`` ...)."""
    parser = sub.choices.get("node")
    if parser is None:
        parser = sub.add_parser("node", help="run one node of the arena on zenoh",
                                description="Each node is a thin shell: subscribe, call its step, publish.")
        group = parser.add_subparsers(dest="node", metavar="NODE")
        group.required = True
        parser.set_defaults(_node_group=group)
        parser._kbarena_node_group = group
    return parser._kbarena_node_group


def register(sub):
    p = node_group(sub).add_parser(
        "light", help="drive the light: safety filter, dead-man watchdog and the configured backend",
        description="Subscribes to light commands (latest wins) and e-stops, runs the safety filter and the "
                    "dead-man watchdog in front of the backend named in [light_driver], and publishes "
                    "LightStatus. Goes safe on SIGTERM, on exit and whenever commands stop or stall.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--config", type=Path, required=True, help="arena config (TOML) with a [light_driver] section")
    p.add_argument("--backend", choices=("projector", "dmx", "can"), default=None,
                   help="override light_driver.backend")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (repeatable; overrides zenoh.connect)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable; overrides zenoh.listen)")
    p.add_argument("--port", default=None, help="override light_driver.dmx.port (serial device)")
    from deploy.logs import add_logging_args

    add_logging_args(p)
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from arena.config import load_config
    from arena.light_config import light_driver_config
    from deploy.light_node import run_light_node
    from deploy.logs import setup_logging
    from deploy.shutdown import BoundedShutdown

    setup_logging(args)
    cfg = light_driver_config(load_config(args.config))
    if args.connect is not None or args.listen is not None:
        cfg = replace(cfg, zenoh=replace(cfg.zenoh,
                                         connect=tuple(args.connect) if args.connect is not None else cfg.zenoh.connect,
                                         listen=tuple(args.listen) if args.listen is not None else cfg.zenoh.listen))
    if args.port is not None:
        cfg = replace(cfg, dmx=replace(cfg.dmx, port=args.port))
    # This process is the node: once the light is safe it is gone within the budget.
    shutdown = BoundedShutdown()
    return shutdown.main(lambda: run_light_node(cfg, backend=args.backend, shutdown=shutdown))
