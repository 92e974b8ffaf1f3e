"""Who may steer the controller, with real zenoh sessions on loopback: a light
node enforcing ``[zenoh.access]`` (user/password), the controller node's
steering subscriber and the console node's publishers as clients of it. Only
the console's identity gets start/pause/jog through to the controller; only
the controller's identity gets its phase through to the console."""
import json
import socket
import threading
import time

import pytest

from arena.config import config_from_dict
from arena.light_config import ZenohConfig, light_driver_config
from arena.topics import Topics
from deploy.console.hub import ConsoleHub
from deploy.console.remote import ForwardingHub, steering_from_zenoh
from deploy.lab import free_port
from deploy.light_node import run_light_node
from deploy.nodes import ControllerStatus, NodeShell
from deploy.zenoh import access_rules, open_session

NAMES = ("controller", "console", "operator", "recorder")


@pytest.fixture(scope="module")
def arena(tmp_path_factory):
    d = tmp_path_factory.mktemp("acl")
    (d / "users.txt").write_text("".join(f"{n}:{n}-pw\n" for n in NAMES))
    for n in NAMES:
        (d / f"{n}.pw").write_text(f"{n}-pw\n")
    ep = f"tcp/127.0.0.1:{free_port()}"
    cfg = light_driver_config(config_from_dict({
        "name": "acl", "zenoh": {"listen": [ep], "users_file": str(d / "users.txt"),
                                 "access": {"enabled": True, "controllers": ["controller"],
                                            "operators": ["operator", "console"], "observers": ["recorder"],
                                            "consoles": ["console"]}},
        "light_driver": {"backend": "twin", "watchdog": {"timeout_ms": 300}}}))
    stop = threading.Event()
    t = threading.Thread(target=run_light_node, args=(cfg,), kwargs={"stop": stop, "sink": _Sink()}, daemon=True)
    t.start()
    sessions = []

    def client(who):
        s = open_session(ZenohConfig(mode="client", connect=(ep,), user=who, password_file=str(d / f"{who}.pw")))
        sessions.append(s)
        return s
    time.sleep(0.5)
    yield cfg, client
    for s in sessions:
        s.close()
    stop.set()
    t.join(timeout=10)


class _Sink:
    def set_light_target(self, x, y, intensity, radius):
        pass


def _wait(pred, seconds=5.0):
    end = time.monotonic() + seconds
    while not pred() and time.monotonic() < end:
        time.sleep(0.02)
    return pred()


def test_only_the_console_steers_and_only_the_controller_reports(arena):
    cfg, client = arena
    topics = Topics(cfg.arena)
    # The controller node's side: console/control into its hub.
    ctl = client("controller")
    hub = ConsoleHub()
    sub = steering_from_zenoh(ctl, topics, hub)
    took = []

    def steered_by(who, action="pause"):
        s = client(who)
        pub = s.declare_publisher(topics.console_control)
        fwd = ForwardingHub(pub.put)
        time.sleep(0.2)
        for _ in range(3):
            fwd.control(action, f"{who}-page")
            time.sleep(0.05)
        time.sleep(0.3)
        took.extend(hub.take_controls())
        pub.undeclare()
        return s

    console = steered_by("console", "start")
    assert _wait(lambda: took.extend(hub.take_controls()) or any(c.who == "console-page" for c in took)), \
        "the console's start never reached the controller"
    assert {c.action for c in took if c.who == "console-page"} == {"start"}
    for who in ("operator", "recorder", "controller"):
        steered_by(who)
    time.sleep(0.3)
    took.extend(hub.take_controls())
    assert {c.who for c in took} == {"console-page"}, f"refused identities steered: {took}"

    # The controller's phase reaches a console; the same put from another console or the recorder does not.
    heard = []
    hs = client("console").declare_subscriber(topics.controller_status, lambda s: heard.append(json.loads(s.payload.to_bytes())))

    class Ctl:
        name, mode, phase, choices = "baseline", "waiting", "waiting", {"baseline": None}
    status = ControllerStatus(Ctl(), ctl, topics, NodeShell("controller", ctl, topics))
    time.sleep(0.2)
    status.publish(1)
    assert _wait(lambda: heard), "the controller's status never reached the console"
    assert heard[-1]["phase"] == "waiting" and heard[-1]["choices"] == ["baseline"]
    n = len(heard)
    console.put(topics.controller_status, json.dumps({**heard[-1], "phase": "forged"}))
    rec = client("recorder")
    rec.put(topics.controller_status, json.dumps({**heard[-1], "phase": "forged"}))
    time.sleep(0.5)
    assert len(heard) == n and all(h["phase"] != "forged" for h in heard)
    hs.undeclare()
    sub.undeclare()


def test_access_rules_name_the_console_role():
    zc = ZenohConfig(users_file="users.txt")
    topics = Topics("acl")
    rules = access_rules(topics, zc)
    steer = next(r for r in rules["rules"] if r["id"] == "steer")
    assert steer["key_exprs"] == [topics.console_control] and steer["flows"] == ["ingress"]
    pol = next(p for p in rules["policies"] if "steer" in p["rules"])
    subj = next(s for s in rules["subjects"] if s["id"] == pol["subjects"][0])
    assert subj["usernames"] == ["console"]
    # No consoles listed: nobody may steer.
    from dataclasses import replace

    none = access_rules(topics, replace(zc, access=replace(zc.access, consoles=())))
    assert not any("steer" in p["rules"] for p in none["policies"])
    cfg = config_from_dict({"zenoh": {"access": {"consoles": "console"}}}, "a.toml")
    with pytest.raises(Exception, match="zenoh.access.consoles"):
        light_driver_config(cfg)
