"""``kbarena robots ...``: the overhead controller's commands to the swarm."""
from __future__ import annotations

import argparse
import sys
from dataclasses import replace
from pathlib import Path

from arena.errors import ConfigError

ACTIONS = {
    "run": "start (or resume) the robots' program",
    "pause": "pause the program: motors off, kilolib idle (KiloGUI's Pause sends WAKEUP)",
    "reset": "restart the program: setup() runs again, then the robots wait for run",
    "sleep": "low-power sleep until wake",
    "wake": "wake sleeping robots (they listen every 8 s, so this broadcasts for 9 s)",
    "voltage": "robots show their battery on the LED until the next command",
    "flash": "bootload a program (Intel HEX) into every robot in range",
}


def register(sub):
    p = sub.add_parser("robots", help="send the swarm a command through the overhead controller (OHC)",
                       description="Commands reach every Kilobot in range of the OHC by infrared. The OHC's "
                                   "serial port comes from --port or the [ohc] section of --config.")
    group = p.add_subparsers(dest="action", metavar="ACTION")
    group.required = True
    for name, text in ACTIONS.items():
        a = group.add_parser(name, help=text, description=text, formatter_class=argparse.ArgumentDefaultsHelpFormatter)
        a.add_argument("--port", default=None, help="the OHC's serial port, e.g. /dev/ttyUSB0 (overrides ohc.port)")
        a.add_argument("--config", type=Path, default=None, help="arena config (TOML) with an [ohc] section")
        if name == "flash":
            a.add_argument("hex", type=Path, help="the program, an Intel HEX file (e.g. firmware/build/phototaxis.hex)")
            a.add_argument("--boot-seconds", type=float, default=None,
                           help="how long BOOT is broadcast before the pages (default: ohc.boot_s, 3)")
            a.add_argument("--rounds", type=int, default=None,
                           help="how many times every page is sent (default: ohc.rounds, 3)")
            a.add_argument("--page-interval", type=float, default=None,
                           help="seconds between bootload packets (default: ohc.page_interval_s, 0.13)")
        else:
            a.add_argument("--hold", type=float, default=None,
                           help="seconds the command is broadcast (default: ohc.hold_s, 1; wake: ohc.wake_hold_s, 9)")
        a.set_defaults(func=run)


def _ohc_config(args):
    from arena.config import load_config
    from light_driver.ohc import OhcConfig, ohc_config

    cfg = None
    if args.config is not None:
        cfg = ohc_config(load_config(args.config))
        if cfg is None and args.port is None:
            raise ConfigError(str(args.config), "ohc", "no [ohc] section (or pass --port)")
    if cfg is None:
        if args.port is None:
            raise ConfigError(None, "--port", "the OHC's serial port is needed (--port, or --config with [ohc])")
        cfg = OhcConfig(port=args.port)
    elif args.port is not None:
        cfg = replace(cfg, port=args.port)
    for flag, key, lo in (("hold", "hold_s", 0.0), ("boot_seconds", "boot_s", 0.0),
                          ("page_interval", "page_interval_s", 0.0), ("rounds", "rounds", 1)):
        v = getattr(args, flag, None)
        if v is not None:
            if not v >= lo:
                raise ConfigError(None, "--" + flag.replace("_", "-"), f"must be >= {lo}, got {v}")
            cfg = replace(cfg, **{key: v})
    return cfg


def run(args) -> int:
    from light_driver.ohc import OverheadController
    from light_driver.ohc_protocol import VOLTAGE_BANDS, read_hex

    cfg = _ohc_config(args)
    image = read_hex(args.hex) if args.action == "flash" else None
    with OverheadController.from_config(cfg) as ohc:
        if args.action == "flash":
            def progress(sent, total):
                if sent == total or sent % 20 == 0:
                    print(f"robots flash: {sent}/{total} packets", file=sys.stderr)
            print(f"robots flash: BOOT for {cfg.boot_s:g} s, then {cfg.rounds} rounds of the pages", file=sys.stderr)
            n = ohc.flash(image, progress=progress)
            print(f"flashed {args.hex} ({len(image)} bytes, {n} pages) through the OHC on {cfg.port}; "
                  f"send 'kbarena robots run' to start it")
            return 0
        hold = cfg.wake_hold_s if args.action == "wake" and args.hold is None else cfg.hold_s
        if hold > 3:
            print(f"robots {args.action}: broadcasting for {hold:g} s", file=sys.stderr)
        ohc.command(args.action, hold_s=hold)
    print(f"sent {args.action} through the OHC on {cfg.port}")
    if args.action == "voltage":
        print("battery (10-bit reading) by LED colour: " +
              ", ".join(f"{name} {band}" for _, name, band in VOLTAGE_BANDS))
    return 0
