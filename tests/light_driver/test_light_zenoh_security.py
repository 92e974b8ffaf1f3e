"""Who may command the light, with real zenoh sessions on loopback: mutual TLS and
user/password against a running light node with access control; loopback only by
default."""
import threading
import time

import pytest
import zenoh

from arena.codec import encode
from arena.config import config_from_dict
from arena.errors import ConfigError
from arena.light_config import ZenohConfig, light_driver_config
from arena.messages import EStop, LightCommand
from arena.topics import Topics
from deploy.light_node import run_light_node
from deploy.zenoh import open_session
from deploy.zenoh.certs import make_certificates
from light_testkit import RecordingSink

from deploy.lab import free_port


@pytest.fixture(scope="module")
def certs(tmp_path_factory):
    d = tmp_path_factory.mktemp("certs")
    make_certificates(d, ["light", "controller", "operator", "stranger"])
    (d / "users.txt").write_text("controller:c-secret\noperator:o-secret\nstranger:s-secret\n")
    for name, pw in (("controller", "c-secret"), ("operator", "o-secret"), ("stranger", "s-secret"), ("bad", "guess")):
        (d / f"{name}.pw").write_text(pw + "\n")
    return d


def _node(certs, auth, name):
    ep = f"{'tls/localhost' if auth == 'tls' else 'tcp/127.0.0.1'}:{free_port()}"
    z = {"listen": [ep], "access": {"enabled": True, "controllers": ["controller"], "operators": ["operator"],
                                    "observers": ["stranger"] if auth == "usrpwd" else []}}
    if auth == "tls":
        z.update(tls_ca=str(certs / "ca.pem"), tls_cert=str(certs / "light.pem"), tls_key=str(certs / "light.key"))
    else:
        z.update(users_file=str(certs / "users.txt"))
    cfg = light_driver_config(config_from_dict({
        "name": name, "zenoh": z,
        "light_driver": {"backend": "twin", "safety": {"intensity_rate": 1000.0}, "watchdog": {"timeout_ms": 300},
                         "node": {"status_hz": 50}}}))
    sink = RecordingSink()
    stop = threading.Event()
    t = threading.Thread(target=run_light_node, args=(cfg,), kwargs={"stop": stop, "sink": sink}, daemon=True)
    t.start()
    return ep, cfg, sink, stop, t


def _client(certs, auth, ep, who):
    z = ZenohConfig(mode="client", connect=(ep,))
    if auth == "tls":
        from dataclasses import replace
        z = replace(z, tls_ca=str(certs / "ca.pem"),
                    **({} if who is None else {"tls_cert": str(certs / f"{who}.pem"), "tls_key": str(certs / f"{who}.key")}))
    elif who is not None:
        from dataclasses import replace
        z = replace(z, user="controller" if who == "bad" else who, password_file=str(certs / f"{who}.pw"))
    return open_session(z)


def _lit(sink):
    return sink.last is not None and sink.last[2] > 0


_SEQ = [0]


def _drive(sess, topics, seconds=0.8, source="controller"):
    """Commands at 50 Hz; the counter carries on across calls, as one controller's would."""
    pub = sess.declare_publisher(topics.light_cmd)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        _SEQ[0] += 1
        pub.put(encode(LightCommand(time.time(), _SEQ[0], 0.1, 0.0, 1.0, 0.1, source)))
        time.sleep(0.02)
    pub.undeclare()


@pytest.mark.slow
@pytest.mark.parametrize("auth", ["tls", "usrpwd"])
def test_only_the_controller_commands_and_only_operators_stop(certs, auth):
    ep, cfg, sink, stop, t = _node(certs, auth, f"sec{auth}")
    topics = Topics(cfg.arena)
    try:
        time.sleep(0.5)
        # no credentials (or the wrong password): no session at all, so no publishing or subscribing
        for who in (None, "bad") if auth == "usrpwd" else (None,):
            with pytest.raises(ConfigError, match="cannot open a zenoh session"):
                _client(certs, auth, ep, who)
        # the wrong role: a stranger's and an operator's commands never reach the lamp
        for who in (("stranger", "operator") if auth == "usrpwd" else ("stranger", "operator")):
            s = _client(certs, auth, ep, who)
            statuses = []
            sub = s.declare_subscriber(topics.light_status, lambda x: statuses.append(1))
            _drive(s, topics)
            assert not _lit(sink), f"{who} lit the lamp"
            if who == "stranger" and auth == "tls":
                assert not statuses, "a certificate without a role subscribed"
            sub.undeclare()
            s.close()
        ctl = _client(certs, auth, ep, "controller")
        _drive(ctl, topics)
        assert _lit(sink), "the controller could not light the lamp"
        # the controller cannot e-stop or reset; an operator can
        ctl.put(topics.estop, encode(EStop(time.time(), 1, True, "controller")))
        _drive(ctl, topics, 0.3)
        assert _lit(sink)
        op = _client(certs, auth, ep, "operator")
        time.sleep(0.3)
        op.put(topics.estop, encode(EStop(time.time(), 1, True, "operator")))
        _drive(ctl, topics, 0.4)
        assert not _lit(sink), "the operator's e-stop did not reach the lamp"
        op.close()
        ctl.close()
    finally:
        stop.set()
        t.join(timeout=10)


def test_loopback_only_unless_allowed():
    for key, ep in (("listen", "tcp/0.0.0.0:7447"), ("connect", "tls/10.1.2.3:7447")):
        with pytest.raises(ConfigError, match=f"zenoh.{key}.*not a loopback address"):
            light_driver_config(config_from_dict({"zenoh": {key: [ep]}}))
    cfg = light_driver_config(config_from_dict({"zenoh": {"listen": ["tcp/0.0.0.0:7447"], "allow_remote": True}}))
    assert cfg.zenoh.listen == ("tcp/0.0.0.0:7447",)
    with pytest.raises(ConfigError, match="multicast_scouting"):
        light_driver_config(config_from_dict({"zenoh": {"multicast_scouting": True}}))
    from deploy.zenoh import zenoh_config
    conf = zenoh_config(light_driver_config(config_from_dict({})).zenoh)
    assert "127.0.0.1" in conf.get_json("listen/endpoints")
