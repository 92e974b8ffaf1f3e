"""``kbarena estop`` and ``kbarena light reset`` over real zenoh sessions on
loopback, against a light node on the twin backend that a controller keeps
commanding: the stop latches the light dark through fresh commands, the reset
releases it only for the next fresh command, and without a light node both
commands say so and fail."""
import socket
import threading
import time

import pytest

from arena.codec import decode, encode
from arena.config import load_config
from arena.light_config import ZenohConfig, light_driver_config
from arena.messages import LightCommand, LightStatus
from arena.topics import Topics
from deploy.cli import main
from deploy.lab import free_port
from deploy.light_node import open_session, run_light_node


class _Lamp:
    """The twin's light as the backend drives it."""

    def __init__(self):
        self.shown = []

    def set_light_target(self, x, y, intensity=None, radius=None):
        self.shown.append((time.monotonic(), float(intensity or 0.0)))

    def lit(self) -> bool:
        return bool(self.shown) and self.shown[-1][1] > 0


def _until(cond, timeout=5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.02)
    return cond()


@pytest.fixture
def node(tmp_path):
    ep = f"tcp/127.0.0.1:{free_port()}"
    conf = tmp_path / "arena.toml"
    conf.write_text(f"""name = "estop"
[table]
width = 1.0
height = 0.8
[zenoh]
mode = "peer"
listen = ["{ep}"]
[light_driver.watchdog]
timeout_ms = 300
[light_driver.node]
status_hz = 50
""")
    ld = light_driver_config(load_config(conf))
    lamp = _Lamp()
    stop = threading.Event()
    t = threading.Thread(target=run_light_node, args=(ld,), kwargs={"stop": stop, "backend": "twin", "sink": lamp},
                         daemon=True)
    t.start()
    # A controller that keeps commanding the light at 30 Hz, as the loop does.
    session = open_session(ZenohConfig(mode="peer", connect=(ep,)))
    topics = Topics("estop")
    statuses = []
    session.declare_subscriber(topics.light_status, lambda s: statuses.append(decode(s.payload.to_bytes(),
                                                                                      LightStatus)))
    pub = session.declare_publisher(topics.light_cmd)
    quit_ = threading.Event()

    def command():
        seq = 0
        while not quit_.wait(1 / 30):
            seq += 1
            pub.put(encode(LightCommand(time.time(), seq, 0.1, 0.1, 1.0, 0.1, "controller")))
    c = threading.Thread(target=command, daemon=True)
    c.start()
    yield {"conf": conf, "ep": ep, "lamp": lamp, "statuses": statuses}
    quit_.set()
    c.join(timeout=2)
    stop.set()
    t.join(timeout=5)
    session.close()


def test_estop_latches_the_light_dark_and_reset_releases_it(node, capsys):
    lamp, statuses = node["lamp"], node["statuses"]
    assert _until(lambda: lamp.lit() and statuses and statuses[-1].state == "armed")
    args = ["--config", str(node["conf"]), "--connect", node["ep"]]
    assert main(["estop", *args]) == 0
    assert "light: estop" in capsys.readouterr().out
    # Dark, and fresh commands from the controller do not light it again.
    assert _until(lambda: not lamp.lit())
    time.sleep(0.3)
    assert not lamp.lit() and statuses[-1].state == "estop"
    assert main(["light", "reset", *args]) == 0
    assert "light: " in capsys.readouterr().out
    # Released: the controller's next fresh command arms it again.
    assert _until(lambda: lamp.lit() and statuses[-1].state == "armed")


def test_estop_and_reset_fail_without_a_light_node(tmp_path, capsys):
    conf = tmp_path / "arena.toml"
    conf.write_text('name = "nobody"\n[zenoh]\nmode = "peer"\n')
    ep = f"tcp/127.0.0.1:{free_port()}"
    assert main(["estop", "--config", str(conf), "--connect", ep, "--wait", "0.4"]) == 1
    assert "did not confirm the stop" in capsys.readouterr().err
    assert main(["light", "reset", "--config", str(conf), "--connect", ep, "--wait", "0.4"]) == 1
    assert "did not confirm the reset" in capsys.readouterr().err
