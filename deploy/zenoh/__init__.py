"""Zenoh sessions for every node, and who may do what on them.

Loopback only unless ``[zenoh] allow_remote`` is set. A lab network adds
mutual TLS (every node's certificate signed by one CA; ``kbarena zenoh certs``
makes them), user/password authentication, and on the node that enforces it
(the light node) zenoh access control built from ``[zenoh.access]``: only
controllers may publish light commands, only operators e-stops and resets,
everyone named may subscribe. The JSON5 files beside this module are complete
examples for a lab.
"""
from __future__ import annotations

import json
from pathlib import Path

import zenoh

from arena.errors import ConfigError
from arena.light_config import ZenohConfig
from arena.topics import Topics

HERE = Path(__file__).resolve().parent
LOOPBACK_LISTEN = "tcp/127.0.0.1:0"


def _read_secret(path: str, file: str | None, key: str) -> str:
    try:
        with open(path, "rb") as fh:
            text = fh.read(4096).decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(file, key, f"no such file {path}") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(file, key, f"cannot read {path} ({e})") from None
    line = text.splitlines()[0].strip() if text.strip() else ""
    if not line:
        raise ConfigError(file, key, f"{path} is empty")
    return line


def _need_file(path: str, file: str | None, key: str) -> str:
    if not Path(path).is_file():
        raise ConfigError(file, key, f"no such file {path}")
    return path


def access_rules(topics: Topics, zc: ZenohConfig) -> dict:
    """The zenoh ``access_control`` block for the light node.

    Deny by default; allow light commands in from controllers, e-stops in from
    operators, the console's steering (``console/control``) in from consoles
    only and out to whoever subscribes, the controller's status in from
    controllers only, subscriptions and the node's own publications for every
    named role. Subjects match user names when the node checks passwords and
    certificate common names when it runs mutual TLS (both when both).

    Parameters
    ----------
    topics : Topics
        The arena's key expressions.
    zc : ZenohConfig
        Roles in ``zc.access``; which identities exist from the auth settings.
    """
    by_cert = zc.tls_cert is not None
    by_user = zc.users_file is not None
    if not (by_cert or by_user):
        raise ConfigError(None, "zenoh.access", "access control needs identities: set users_file (user/password) "
                                                "and/or tls_cert, tls_key and tls_ca (mutual TLS)")
    a = zc.access

    def subject(sid, names):
        s = {"id": sid}
        if by_user:
            s["usernames"] = list(names)
        if by_cert:
            s["cert_common_names"] = list(names)
        return s

    everyone = tuple(dict.fromkeys(a.controllers + a.operators + a.observers + a.consoles))
    # Published by one role, heard by all: the console's steering, the controller's phase.
    relayed = [topics.console_control, topics.controller_status]
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": [
            {"id": "command-light", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
             "key_exprs": [topics.light_cmd]},
            {"id": "estop", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
             "key_exprs": [topics.estop]},
            {"id": "read", "permission": "allow", "flows": ["ingress", "egress"],
             "messages": ["declare_subscriber", "put"],
             "key_exprs": [topics.light_status, topics.light_output, f"{topics.root}/heartbeat/**", topics.state,
                           topics.camera_image, topics.events]},
            {"id": "hear-commands", "permission": "allow", "flows": ["egress"], "messages": ["declare_subscriber"],
             "key_exprs": [topics.light_cmd, topics.estop]},
            {"id": "steer", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
             "key_exprs": [topics.console_control]},
            {"id": "controller-status", "permission": "allow", "flows": ["ingress"], "messages": ["put"],
             "key_exprs": [topics.controller_status]},
            # A put from one session reaches another through this node: in from
            # the publisher (the two rules above), out to each subscriber (these).
            {"id": "hear-relayed", "permission": "allow", "flows": ["ingress", "egress"],
             "messages": ["declare_subscriber"], "key_exprs": relayed},
            {"id": "relay", "permission": "allow", "flows": ["egress"], "messages": ["put"], "key_exprs": relayed},
        ],
        "subjects": [subject("controllers", a.controllers), subject("operators", a.operators),
                     *([subject("consoles", a.consoles)] if a.consoles else []), subject("everyone", everyone)],
        "policies": [
            {"id": "controllers command", "rules": ["command-light"], "subjects": ["controllers"]},
            {"id": "operators stop", "rules": ["estop"], "subjects": ["operators"]},
            *([{"id": "consoles steer", "rules": ["steer"], "subjects": ["consoles"]}] if a.consoles else []),
            {"id": "controllers report", "rules": ["controller-status"], "subjects": ["controllers"]},
            {"id": "everyone reads", "rules": ["read", "hear-commands", "hear-relayed", "relay"],
             "subjects": ["everyone"]},
        ],
    }


def zenoh_config(zc: ZenohConfig, file: str | None = None, topics: Topics | None = None) -> zenoh.Config:
    """A ``zenoh.Config`` from ``[zenoh]``: loopback unless allowed otherwise, TLS,
    user/password and (with ``topics``, on the enforcing node) access control.

    Raises
    ------
    ConfigError
        naming the key, for a missing certificate, password or config file.
    """
    if zc.config is not None:
        try:
            conf = zenoh.Config.from_file(_need_file(zc.config, file, "zenoh.config"))
        except zenoh.ZError as e:
            raise ConfigError(file, "zenoh.config", f"{zc.config}: not a zenoh configuration ({e})") from None
    else:
        conf = zenoh.Config()

    def put(key, value):
        conf.insert_json5(key, json.dumps(value))

    if not zc.allow_remote:  # endpoints from command-line flags are held to the same rule as the file
        from arena.light_config import LOOPBACK_HOSTS, endpoint_host
        for e in zc.connect + zc.listen:
            if endpoint_host(e) not in LOOPBACK_HOSTS:
                raise ConfigError(file, "zenoh.allow_remote", f"{e!r} is not a loopback address; set "
                                                             "zenoh.allow_remote = true for a lab network")

    put("mode", zc.mode)
    if zc.connect:
        put("connect/endpoints", list(zc.connect))
    if zc.mode != "client":
        put("listen/endpoints", list(zc.listen) or [LOOPBACK_LISTEN])
    put("scouting/multicast/enabled", bool(zc.multicast_scouting))
    if zc.user is not None:
        put("transport/auth/usrpwd/user", zc.user)
        put("transport/auth/usrpwd/password", _read_secret(zc.password_file, file, "zenoh.password_file"))
    if zc.users_file is not None:
        put("transport/auth/usrpwd/dictionary_file", _need_file(zc.users_file, file, "zenoh.users_file"))
    if zc.tls_ca is not None:
        put("transport/link/tls/root_ca_certificate", _need_file(zc.tls_ca, file, "zenoh.tls_ca"))
    if zc.tls_cert is not None:
        cert = _need_file(zc.tls_cert, file, "zenoh.tls_cert")
        key = _need_file(zc.tls_key, file, "zenoh.tls_key")
        for side in ("listen", "connect"):
            put(f"transport/link/tls/{side}_certificate", cert)
            put(f"transport/link/tls/{side}_private_key", key)
        put("transport/link/tls/enable_mtls", True)
    if topics is not None and zc.access.enabled:
        put("access_control", access_rules(topics, zc))
    return conf


def open_session(zc: ZenohConfig, file: str | None = None, topics: Topics | None = None) -> zenoh.Session:
    """Open a zenoh session; a bad setting is a ``ConfigError`` naming the key."""
    if zc.mode == "client" and not zc.connect:
        raise ConfigError(file, "zenoh.connect", "client mode needs at least one endpoint to connect to")
    conf = zenoh_config(zc, file, topics)
    try:
        return zenoh.open(conf)
    except zenoh.ZError as e:
        raise ConfigError(file, "zenoh", f"cannot open a zenoh session ({e})") from None
