"""The light goes dark when the light node itself is frozen or killed, for every
backend, seen from outside the node: the DMX emulator on a pty (the node's output
guard writes the dark frame), the CAN lamp emulator's own command timeout over
python-can's serial interface on a pair of ptys, the projector presenter's window,
and the twin's side of the zenoh link."""
import os
import signal
import threading
import time

import pytest

from arena.codec import encode
from arena.light_config import ZenohConfig
from arena.messages import LightCommand
from arena.topics import Topics
from deploy.bench.light import _Rig, _stop, _wait
from deploy.zenoh import open_session

pytestmark = pytest.mark.slow


@pytest.mark.parametrize("backend", ["dmx", "can", "projector", "twin"])
def test_light_node_frozen_then_killed_leaves_the_light_dark(tmp_path, backend):
    rig = _Rig(backend, tmp_path, 250.0, 200.0)
    node = None
    done = threading.Event()
    sess = open_session(ZenohConfig(connect=(rig.endpoint,)))
    pub = sess.declare_publisher(Topics(rig.name).light_cmd)

    def command():
        seq = 0
        while not done.wait(0.02):
            seq += 1
            pub.put(encode(LightCommand(time.time(), seq, 0.1, 0.1, 1.0, 0.1, "controller")))
    commander = threading.Thread(target=command, daemon=True)
    commander.start()
    try:
        node = rig.start_node()
        assert _wait(rig.lit, 20.0), "the commander never lit the light"
        t0 = rig.now()
        os.kill(node.pid, signal.SIGSTOP)
        assert _wait(lambda: rig.dark_since(t0) is not None, 5.0), "dark while the node is frozen"
        time.sleep(0.3)
        assert not rig.lit(), "stays dark while the node is frozen"
        os.kill(node.pid, signal.SIGCONT)
        assert _wait(rig.lit, 10.0), "thawed, the node takes the light back"
        t0 = rig.now()
        os.kill(node.pid, signal.SIGKILL)
        node.wait()
        assert _wait(lambda: rig.dark_since(t0) is not None, 5.0), "dark once the node is killed"
        time.sleep(0.5)
        assert not rig.lit()
    finally:
        done.set()
        commander.join()
        sess.close()
        _stop(node)
        rig.close()
