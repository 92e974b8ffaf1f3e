"""``--live``: the loop served to Foxglove over its WebSocket protocol on
loopback; a real WebSocket client sees the server and its channels."""
import base64
import json
import os
import socket
import time

from arena.config import config_from_dict
from deploy.demo import twin_light, twin_plant
from deploy.live import LiveView
from deploy.loop import Loop, TruthPerception
from deploy.controllers import make_controller
from sim.world import Twin


def _ws_frames(sock, want: int, timeout: float = 10.0):
    """Text frames from a WebSocket (server frames are unmasked)."""
    sock.settimeout(timeout)
    buf, out = b"", []
    while len(out) < want:
        chunk = sock.recv(65536)
        if not chunk:
            break
        buf += chunk
        while len(buf) >= 2:
            op, n = buf[0] & 0x0F, buf[1] & 0x7F
            i = 2
            if n == 126:
                n, i = int.from_bytes(buf[2:4], "big"), 4
            elif n == 127:
                n, i = int.from_bytes(buf[2:10], "big"), 10
            if len(buf) < i + n:
                break
            if op == 1:
                out.append(json.loads(buf[i:i + n]))
            buf = buf[i + n:]
    return out


def test_live_view_serves_the_loop_on_loopback():
    cfg = config_from_dict({"name": "live", "robots": {"count": 5}, "sim": {"action_period": 0.2},
                            "parts": [{"id": 0, "shape": "square"}], "goal": {"part": 0},
                            "camera": {"width": 640, "height": 480}})
    live = LiveView(cfg, host="127.0.0.1", port=0)
    try:
        twin = Twin(cfg, seed=0)
        light = twin_light(cfg, twin)
        Loop(TruthPerception(twin), make_controller("baseline", cfg), light, plant=twin_plant(cfg, twin, light),
             clock=lambda: twin.time, observers=[live], strict=True).run(max_steps=5)
        deadline = time.monotonic() + 10
        while live.sent == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert live.sent >= 1
        s = socket.create_connection(("127.0.0.1", live.port), timeout=10)
        key = base64.b64encode(os.urandom(16)).decode()
        s.sendall((f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{live.port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                   f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
                   f"Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n").encode())
        head = b""
        while b"\r\n\r\n" not in head:
            head += s.recv(1)
        assert b" 101 " in head.split(b"\r\n")[0]
        msgs = _ws_frames(s, 2)
        s.close()
        assert msgs[0]["op"] == "serverInfo" and "live" in msgs[0]["name"]
        topics = {c["topic"] for m in msgs if m["op"] == "advertise" for c in m["channels"]}
        assert {"/arena/state", "/light/command", "/arena/scene"} <= topics
    finally:
        live.close()


def test_a_foxglove_websocket_client_subscribes_and_gets_the_loops_messages():
    """A client offering both names of the protocol, as Lichtblick does since it
    learnt the new one (foxglove-sdk's server speaks only ``foxglove.sdk.v1``,
    the same protocol as ``foxglove.websocket.v1``): advertise, subscribe, then
    binary MessageData frames carrying the loop's state (kbarena JSON) and
    scene (foxglove.SceneUpdate protobuf)."""
    import struct
    import threading

    import websocket
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

    from arena.codec import decode
    from arena.messages import ArenaState

    cfg = config_from_dict({"name": "live", "robots": {"count": 5}, "sim": {"action_period": 0.2},
                            "parts": [{"id": 0, "shape": "square"}], "goal": {"part": 0},
                            "camera": {"width": 640, "height": 480}})
    live = LiveView(cfg, host="127.0.0.1", port=0)
    twin = Twin(cfg, seed=0)
    light = twin_light(cfg, twin)
    loop = Loop(TruthPerception(twin), make_controller("baseline", cfg), light, plant=twin_plant(cfg, twin, light),
                clock=lambda: twin.time, observers=[live], strict=True)
    ws = None
    stop = threading.Event()
    try:
        loop.start()
        for _ in range(3):  # channels are advertised once something was logged on them
            loop.step()
            loop.plant.advance()
        deadline = time.monotonic() + 10
        while live.sent == 0 and time.monotonic() < deadline:
            time.sleep(0.05)
        ws = websocket.create_connection(f"ws://127.0.0.1:{live.port}/", timeout=10,
                                         subprotocols=["foxglove.websocket.v1", "foxglove.sdk.v1"])
        assert ws.subprotocol == "foxglove.sdk.v1"
        channels = {}
        while not {"/arena/state", "/arena/scene"} <= set(channels):
            msg = json.loads(ws.recv())
            if msg["op"] == "advertise":
                channels.update({c["topic"]: c for c in msg["channels"]})
        assert channels["/arena/scene"]["schemaName"] == "foxglove.SceneUpdate"
        assert channels["/arena/state"]["encoding"] == "json"
        subs = {1: "/arena/state", 2: "/arena/scene"}
        ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": k, "channelId": channels[t]["id"]}
                                                                 for k, t in subs.items()]}))

        def drive():  # the loop goes on while the client listens
            while not stop.is_set():
                loop.step()
                loop.plant.advance()
                time.sleep(0.02)
        threading.Thread(target=drive, daemon=True).start()
        got = {}
        while len(got) < 2 and time.monotonic() < deadline + 10:
            data = ws.recv()
            if isinstance(data, bytes) and data[0] == 0x01:  # MessageData
                sub, log_ns = struct.unpack_from("<IQ", data, 1)
                got.setdefault(subs[sub], (log_ns, data[13:]))
        assert set(got) == {"/arena/state", "/arena/scene"}
        state = decode(got["/arena/state"][1], expect=ArenaState)
        assert state.n_robots == 5 and got["/arena/state"][0] == int(state.stamp * 1e9)
        scene = SceneUpdate.FromString(got["/arena/scene"][1])
        assert scene.entities and scene.entities[0].frame_id == "table"
    finally:
        stop.set()
        if ws is not None:
            ws.close()
        time.sleep(0.1)
        loop.close()
        live.close()
