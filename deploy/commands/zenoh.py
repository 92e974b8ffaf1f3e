"""``kbarena zenoh certs|config``: certificates for mutual TLS, and the zenoh configuration a node would run with."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub):
    p = sub.add_parser("zenoh", help="zenoh security: make TLS certificates, show a node's zenoh configuration",
                       description="Loopback only by default; a lab network adds mutual TLS, user/password "
                                   "authentication and access control (see deploy/zenoh/README.md).")
    g = p.add_subparsers(dest="zenoh_cmd", metavar="ACTION")
    g.required = True
    c = g.add_parser("certs", help="make a CA and one certificate per node (mutual TLS)",
                     description="Writes ca.pem/ca.key and NAME.pem/NAME.key for each name into OUT. The common "
                                 "name is the node's identity in [zenoh.access]. An existing CA in OUT is reused "
                                 "unless --force.",
                     formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    c.add_argument("out", type=Path, help="folder for the certificates and keys")
    c.add_argument("names", nargs="*", default=["light", "controller", "operator", "console", "recorder"],
                   help="node names (certificate common names)")
    c.add_argument("--host", action="append", default=None, metavar="HOST",
                   help="DNS name or IP address listening nodes are reached at (repeatable; default localhost "
                        "and 127.0.0.1)")
    c.add_argument("--days", type=int, default=825, help="validity in days")
    c.add_argument("--force", action="store_true", help="make a new CA even if OUT holds one")
    c.set_defaults(func=_certs)
    s = g.add_parser("config", help="print the zenoh configuration the light node runs with (JSON)",
                     description="The [zenoh] section of an arena config as zenoh sees it, access-control rules "
                                 "included; passwords are not printed.")
    s.add_argument("--config", type=Path, required=True, help="arena config (TOML)")
    s.set_defaults(func=_config)


def _certs(args) -> int:
    from deploy.zenoh.certs import make_certificates
    hosts = tuple(args.host) if args.host else ("localhost", "127.0.0.1")
    written = make_certificates(args.out, args.names, hosts=hosts, days=args.days, force=args.force)
    for role, path in written.items():
        print(f"{role}: {path}", file=sys.stderr)
    return 0


def _config(args) -> int:
    from arena.config import load_config
    from arena.light_config import light_driver_config
    from arena.topics import Topics
    from deploy.zenoh import zenoh_config
    cfg = light_driver_config(load_config(args.config))
    conf = zenoh_config(cfg.zenoh, cfg.file, Topics(cfg.arena))
    doc = {k: json.loads(conf.get_json(k)) for k in ("mode", "connect", "listen", "scouting", "transport",
                                                     "access_control")}
    usrpwd = doc.get("transport", {}).get("auth", {}).get("usrpwd", {})
    if usrpwd.get("password"):
        usrpwd["password"] = "(from password_file)"
    json.dump(doc, sys.stdout, indent=2)
    sys.stdout.write("\n")
    return 0
