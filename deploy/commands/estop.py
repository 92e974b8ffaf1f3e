"""``kbarena estop`` and ``kbarena light reset``: the operator's stop and its
explicit reset, over zenoh to the light node (which latches the stop until
the reset, and then still waits for a fresh command)."""
from __future__ import annotations

import argparse
from pathlib import Path


def _common(p):
    from deploy.logs import add_logging_args

    p.add_argument("--config", type=Path, required=True, help="arena config (TOML)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint of the light node (repeatable; overrides zenoh.connect)")
    p.add_argument("--wait", type=float, default=3.0, help="seconds to wait for the light node to confirm")
    add_logging_args(p)


def register(sub):
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = sub.add_parser("estop", help="stop the light now (latched until `kbarena light reset`)", formatter_class=fmt,
                       description="Publishes an engaged EStop and waits for the light node to report 'estop'. "
                                   "A software stop is not a safety function: wire a hardware e-stop too.")
    _common(p)
    p.set_defaults(func=lambda a: send(a, True))
    light = sub.choices.get("light") or sub.add_parser("light", help="operator commands for the light node")
    group = light.add_subparsers(dest="light_command", metavar="ACTION")
    group.required = True
    r = group.add_parser("reset", help="release a latched e-stop", formatter_class=fmt,
                         description="Publishes the explicit e-stop reset; the light stays safe until a fresh "
                                     "command arrives.")
    _common(r)
    r.set_defaults(func=lambda a: send(a, False))


def send(args, engaged: bool) -> int:
    import sys
    import time

    from arena.codec import decode, encode
    from arena.config import load_config
    from arena.light_config import light_driver_config
    from arena.messages import EStop, LightStatus
    from arena.topics import Topics
    from deploy.light_node import open_session
    from deploy.logs import setup_logging
    from deploy.nodes import zenoh_from_args

    setup_logging(args)
    cfg = load_config(args.config)
    ld = light_driver_config(cfg)
    topics = Topics(cfg.name)
    session = open_session(zenoh_from_args(ld.zenoh, args.connect, None), cfg.file)
    got = []
    try:
        sub = session.declare_subscriber(topics.light_status, lambda s: got.append(decode(s.payload.to_bytes(),
                                                                                          LightStatus)))
        end = time.monotonic() + args.wait
        seq = int(time.time() * 1000)
        want = (lambda s: s.state == "estop") if engaged else (lambda s: s.state != "estop")
        while time.monotonic() < end:
            session.put(topics.estop, encode(EStop(time.time(), seq, engaged, "operator")))
            seq += 1
            time.sleep(0.1)
            if got and want(got[-1]):
                print(f"light: {got[-1].state} ({got[-1].detail})")
                sub.undeclare()
                return 0
        sub.undeclare()
    finally:
        session.close()
    what = "stop" if engaged else "reset"
    print(f"kbarena: the light node did not confirm the {what} within {args.wait:g} s "
          f"({'no status' if not got else 'last state ' + got[-1].state})", file=sys.stderr)
    return 1
