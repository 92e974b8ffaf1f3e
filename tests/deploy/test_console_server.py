"""The console without a browser: hub, steering, access, flow control, over real sockets."""
import asyncio
import json
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

aiohttp = pytest.importorskip("aiohttp")

import tomllib  # noqa: E402

from arena.config import config_from_dict  # noqa: E402
from arena.errors import ConfigError  # noqa: E402
from arena.messages import ArenaState, LightCommand, PartState  # noqa: E402
from deploy.console import ConsoleConfig, ConsoleHub, ConsoleServer, Snapshot  # noqa: E402
from deploy.console.steer import SteeredController  # noqa: E402
from vision.config import camera_model  # noqa: E402

CFG = """
[table]
width = 1.2
height = 0.9
[robots]
count = 3
[[parts]]
id = 0
shape = "square"
size = 0.15
"""


@pytest.fixture
def cfg():
    return config_from_dict(tomllib.loads(CFG))


def _state(t=0.0, stale=False):
    return ArenaState(stamp=t, seq=int(t * 10), robot_ids=[0, 1, 2], robot_xy=[[0, 0], [0.1, 0], [0, 0.1]],
                      robot_heading=[0, 0, 0], parts=(PartState(0, "square", 0.2, 0.0, 0.0),), stale=stale)


def _snap(i, frame=True):
    img = np.full((1080, 1920, 3), 90, np.uint8) if frame else None
    return Snapshot(img, time.time(), i * 0.1, i, _state(i * 0.1), LightCommand(0.0, i, 0.1, 0.1), None,
                    {"phase": "push", "goals": [{"part": 0, "x": 0.3, "y": 0.0, "theta": 0.0}]})


@pytest.fixture
def server(cfg):
    hub = ConsoleHub()
    srv = ConsoleServer(hub, cfg, camera_model(cfg), ConsoleConfig(port=0, fps=60))
    srv.start()
    yield hub, srv
    srv.stop()


@pytest.fixture(params=["thread", "process"])
def any_server(cfg, request):
    """The server in a thread of this process, and in a child process fed from this one's hub."""
    from deploy.console.process import ServerProcess

    hub = ConsoleHub()
    cls = ServerProcess if request.param == "process" else ConsoleServer
    srv = cls(hub, cfg, camera_model(cfg), ConsoleConfig(port=0, fps=60))
    srv.start()
    yield hub, srv
    srv.stop()


class _Light:
    def __init__(self):
        self.calls = []

    def estop(self, engaged, source):
        self.calls.append((engaged, source))


def test_estop_acts_at_once_and_reset_needs_confirmation():
    light = _Light()
    hub = ConsoleHub(estop_handler=light.estop)
    assert hub.control("estop", "ana@127.0.0.1") == "e-stop engaged"
    assert light.calls == [(True, "console:ana@127.0.0.1")]
    assert "confirmation" in hub.control("reset", "ana@127.0.0.1")
    assert len(light.calls) == 1
    hub.control("reset", "ana@127.0.0.1", confirm="reset")
    assert light.calls[-1] == (False, "console:ana@127.0.0.1")
    assert hub.take_controls() == []  # e-stops never wait in the loop's queue
    assert [e["who"] for e in hub.events] == ["ana@127.0.0.1"] * 3
    with pytest.raises(ValueError, match="unknown control action"):
        hub.control("launch", "x")


def test_steering_modes():
    hub = ConsoleHub()

    class Inner:
        phase = "push"

        def decide(self, state):
            return LightCommand(state.stamp, 1, 0.3, 0.2, 1.0, 0.2)

    made = []
    ctrl = SteeredController(hub, {"a": lambda: made.append("a") or Inner(), "b": lambda: made.append("b") or Inner()},
                             "a", wait_for_start=True)
    c = ctrl.decide(_state())
    assert c.intensity == 0.0 and ctrl.mode == "waiting"
    hub.control("start", "op")
    c = ctrl.decide(_state(0.1))
    assert (c.x, c.y, c.intensity) == (0.3, 0.2, 1.0) and ctrl.phase == "push"
    hub.control("pause", "op")
    c2 = ctrl.decide(_state(0.2))
    assert (c2.x, c2.y, c2.intensity) == (0.3, 0.2, 1.0) and ctrl.phase == "paused"
    assert c2.seq > c.seq  # a hold is a fresh command, so the dead-man stays content
    hub.control("jog", "op", x=-0.1, y=0.05)
    c3 = ctrl.decide(_state(0.3))
    assert (c3.x, c3.y) == (-0.1, 0.05) and ctrl.mode == "jog"
    hub.control("select", "op", choice="b")
    hub.control("start", "op")
    ctrl.decide(_state(0.4))
    assert made == ["a", "b"] and ctrl.name == "b"
    hub.control("stop", "op")
    c4 = ctrl.decide(_state(0.5))
    assert ctrl.stopped and c4.intensity == 0.0


def test_non_loopback_needs_a_token(cfg):
    with pytest.raises(ConfigError, match="console.host.*needs console.token"):
        ConsoleServer(ConsoleHub(), cfg, camera_model(cfg), ConsoleConfig(host="0.0.0.0", port=0))
    ConsoleServer(ConsoleHub(), cfg, camera_model(cfg), ConsoleConfig(host="0.0.0.0", port=0, token="s3cret"))


def test_port_in_use_is_a_clear_error(cfg, server):
    _, srv = server
    other = ConsoleServer(ConsoleHub(), cfg, camera_model(cfg), ConsoleConfig(port=srv.port))
    with pytest.raises(ConfigError, match="console.port.*cannot listen"):
        other.start()


def test_token_is_required_when_configured(cfg):
    hub = ConsoleHub()
    srv = ConsoleServer(hub, cfg, camera_model(cfg), ConsoleConfig(port=0, token="s3cret"))
    srv.start()
    try:
        with pytest.raises(urllib.error.HTTPError) as e:
            urllib.request.urlopen(srv.url, timeout=5)
        assert e.value.code == 401
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(srv.url + "?token=wrong", timeout=5)
        with urllib.request.urlopen(srv.url + "?token=s3cret", timeout=5) as r:
            assert r.status == 200 and "kbarena_console=" in r.headers["Set-Cookie"]
        req = urllib.request.Request(srv.url + "api/calibration", headers={"Authorization": "Bearer s3cret"})
        with urllib.request.urlopen(req, timeout=5) as r:
            assert json.load(r)["files"] == []

        async def ws_without_token():
            async with aiohttp.ClientSession() as s:
                with pytest.raises(aiohttp.WSServerHandshakeError) as err:
                    await s.ws_connect(srv.url + "ws")
                return err.value.status
        assert asyncio.run(ws_without_token()) == 401
        assert srv.refused >= 3
    finally:
        srv.stop()


def test_a_viewer_that_does_not_ack_gets_no_queue(any_server):
    """Frames go only to viewers that drew the last one: a stalled viewer holds one frame, not a backlog."""
    hub, srv = any_server

    async def run():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(srv.url + "ws") as slow, s.ws_connect(srv.url + "ws") as fast:
                assert json.loads((await slow.receive()).data)["type"] == "hello"
                assert json.loads((await fast.receive()).data)["type"] == "hello"
                got_fast = []
                for i in range(30):
                    hub.publish(_snap(i))
                    await asyncio.sleep(0.02)
                    while True:
                        try:
                            msg = await fast.receive(timeout=0.05)
                        except asyncio.TimeoutError:
                            break
                        if msg.type == aiohttp.WSMsgType.TEXT:
                            got_fast.append(json.loads(msg.data))
                        else:
                            await fast.send_str('{"type":"ack"}')
                slow_msgs = []
                while True:
                    try:
                        slow_msgs.append(await slow.receive(timeout=0.3))
                    except asyncio.TimeoutError:
                        break
                return got_fast, slow_msgs

    got_fast, slow_msgs = asyncio.run(run())
    assert len(slow_msgs) == 2  # one frame's JSON and its JPEG, nothing more
    frames = [m for m in got_fast if m["type"] == "frame"]
    assert len(frames) >= 5
    assert frames[-1]["seq"] >= 25  # the fast viewer keeps up with the newest
    f = frames[-1]
    assert f["robots_seen"] == 3 and f["image"] == {"width": 960, "height": 540}
    assert len(f["parts"]) == 1 and len(f["goals"]) == 1 and f["target"] is not None


def test_a_twin_frame_is_drawn_only_for_a_viewer_ready_to_take_it(any_server):
    """A frame the loop hands over as "draw this scene" is drawn on the
    console's thread (in a child process's case, the relay thread here), once
    per frame a viewer takes: none without a viewer, none for a viewer that
    has not drawn the last one."""
    hub, srv = any_server
    drawn = []

    def render(i):
        drawn.append(i)
        return np.full((540, 960, 3), 40 + i, np.uint8)

    def snap(i):
        s = _snap(i, frame=False)
        return Snapshot(lambda: render(i), s.capture_wall, s.t, s.seq, s.state, s.command, s.status, s.info)

    for i in range(5):
        hub.publish(snap(i))
    time.sleep(0.2)
    assert drawn == []

    async def run():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(srv.url + "ws") as ws:
                assert json.loads((await ws.receive()).data)["type"] == "hello"
                got = [json.loads((await ws.receive(timeout=5)).data)]
                assert (await ws.receive(timeout=5)).type == aiohttp.WSMsgType.BINARY
                # Not acked: the loop goes on, nothing is drawn, nothing is sent.
                await asyncio.sleep(0.1)
                for i in range(5, 15):
                    hub.publish(snap(i))
                    await asyncio.sleep(0.01)
                with pytest.raises(asyncio.TimeoutError):
                    await ws.receive(timeout=0.3)
                await ws.send_str('{"type":"ack"}')
                got.append(json.loads((await ws.receive(timeout=5)).data))
                return got

    got = asyncio.run(run())
    assert [g["seq"] for g in got] == [4, 14] and drawn == [4, 14]


def test_the_console_process_sends_nothing_without_a_viewer_and_its_death_leaves_the_loop(cfg):
    """In a child process: no viewer, nothing leaves the loop's process; a
    viewer gets the frame scaled as the page draws it and its e-stop reaches
    the loop's light; killed, the console leaves the loop's side publishing."""
    import os
    import signal

    from deploy.console.process import ServerProcess

    light = _Light()
    hub = ConsoleHub(estop_handler=light.estop)
    srv = ServerProcess(hub, cfg, camera_model(cfg), ConsoleConfig(port=0, fps=60))
    srv.start()
    try:
        for i in range(5):
            hub.publish(_snap(i))
        time.sleep(0.3)
        assert srv.sent == 0

        async def run():
            async with aiohttp.ClientSession() as s, s.ws_connect(srv.url + "ws") as ws:
                assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"
                frame = json.loads((await ws.receive(timeout=10)).data)
                jpeg = (await ws.receive(timeout=10)).data
                await ws.send_str('{"type":"control","action":"estop","operator":"ada"}')
                while True:
                    m = json.loads((await ws.receive(timeout=10)).data)
                    if m["type"] == "answer":
                        return frame, jpeg, m

        frame, jpeg, answer = asyncio.run(run())
        import cv2

        img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_COLOR)
        assert frame["seq"] == 4 and frame["image"] == {"width": 960, "height": 540} and img.shape == (540, 960, 3)
        # The overlay is in the page's pixels: the robot at the table centre sits near the image centre.
        assert abs(frame["robots"][0][0] - 480) < 20 and abs(frame["robots"][0][1] - 270) < 20
        assert answer["ok"] and light.calls and light.calls[0][0] is True and "ada" in light.calls[0][1]
        assert srv.sent == 1
        os.kill(srv._proc.pid, signal.SIGKILL)
        srv._proc.wait(10)
        for i in range(5, 10):
            hub.publish(_snap(i))
        srv._thread.join(5)
        assert not srv.alive and not srv._thread.is_alive()
    finally:
        srv.stop()


def test_bad_messages_are_answered_not_fatal(server):
    hub, srv = server

    async def run():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(srv.url + "ws") as ws:
                await ws.receive()
                answers = []
                for text in ("not json", "[1,2]", '{"type":"control","action":"jog","u":"x"}',
                             '{"type":"control","action":"jog","u":1,"v":2,"scale":0}',
                             '{"type":"control","action":"explode"}', '{"type":"what"}'):
                    await ws.send_str(text)
                    answers.append(json.loads((await ws.receive(timeout=5)).data))
                await ws.send_str('{"type":"control","action":"jog","u":480,"v":270,"scale":0.5,"operator":"bo"}')
                answers.append(json.loads((await ws.receive(timeout=5)).data))
                return answers

    answers = asyncio.run(run())
    assert [a["ok"] for a in answers] == [False] * 6 + [True]
    (jog,) = hub.take_controls()
    assert jog.action == "jog" and jog.who.startswith("bo@") and abs(jog.args["x"]) < 0.01 and abs(jog.args["y"]) < 0.01


def _openssl(*args, cwd):
    import subprocess
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.mark.skipif(not __import__("shutil").which("openssl"), reason="needs the openssl command to make certificates")
def test_tls_with_client_certificates(cfg, tmp_path):
    import ssl

    d = str(tmp_path)
    _openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-keyout", "ca.key", "-out", "ca.crt", "-days", "2",
             "-subj", "/CN=arena-ca", cwd=d)
    for name, cn in (("server", "localhost"), ("client", "operator")):
        _openssl("req", "-newkey", "rsa:2048", "-nodes", "-keyout", f"{name}.key", "-out", f"{name}.csr",
                 "-subj", f"/CN={cn}", "-addext", "subjectAltName=IP:127.0.0.1,DNS:localhost", cwd=d)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.crt", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{name}.crt", "-days", "2", "-copy_extensions", "copy", cwd=d)
    conf = ConsoleConfig(port=0, tls_cert=f"{d}/server.crt", tls_key=f"{d}/server.key", tls_client_ca=f"{d}/ca.crt")
    srv = ConsoleServer(ConsoleHub(), cfg, camera_model(cfg), conf)
    srv.start()
    try:
        assert srv.url.startswith("https://")
        good = ssl.create_default_context(cafile=f"{d}/ca.crt")
        good.load_cert_chain(f"{d}/client.crt", f"{d}/client.key")
        with urllib.request.urlopen(srv.url, context=good, timeout=5) as r:
            assert r.status == 200
        anonymous = ssl.create_default_context(cafile=f"{d}/ca.crt")
        with pytest.raises((ssl.SSLError, urllib.error.URLError, ConnectionError)):
            urllib.request.urlopen(srv.url, context=anonymous, timeout=5).read()
    finally:
        srv.stop()
    with pytest.raises(ConfigError, match="console.tls_cert.*cannot load"):
        ConsoleServer(ConsoleHub(), cfg, camera_model(cfg),
                      ConsoleConfig(port=0, tls_cert=f"{d}/nope.crt", tls_key=f"{d}/nope.key")).start()


def test_console_on_the_table_loop_with_a_recorded_video(tmp_path):
    """``kbarena run --console`` in process: a recorded video in place of the camera, the
    projector backend headless; a viewer sees the frames and the console's e-stop reaches the light."""
    import threading

    from arena import calibfile
    from arena.config import load_config
    from arena.models import ProjectorMap
    from deploy.console.session import ConsoleSession
    from deploy.lab import run_in_process
    from deploy.vision_scenarios import Scenario, write_clip

    scen = {"name": "lab", "table": {"width": 0.5, "height": 0.4},
            "robots": {"count": 8, "spawn_x": -0.1, "spawn_y": 0.0, "spawn_spread": 0.05},
            "light": {"radius": 0.08, "x": -0.1, "y": 0.0, "profile": "gaussian"},
            "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": 0.05, "y": 0.0, "marker": 2}],
            "goal": {"part": 0, "x": 0.15, "y": 0.0},
            "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2, "fps": 10}}
    video, ref, conf, _ = write_clip(Scenario("lab", scen, frames=30), tmp_path, seed=5)
    calibfile.save(conf.parent / "projector.json",
                   ProjectorMap(np.array([[800.0, 0, 400], [0, -800.0, 300], [0, 0, 1]]), 800, 600))
    conf.write_text(conf.read_text() + '\n[light_driver]\nbackend = "projector"\n'
                    '[light_driver.projector]\nmap = "projector.json"\nheadless = true\n')
    cfg = load_config(conf)
    session = ConsoleSession(cfg, camera_model(cfg), None, ConsoleConfig(port=0, fps=30), speed=float("inf"))
    session.start()
    out = {}
    th = threading.Thread(target=lambda: out.update(run_in_process(cfg, camera=str(video), record=False,
                                                                    console=session)))
    th.start()
    try:
        async def watch():
            async with aiohttp.ClientSession() as s:
                async with s.ws_connect(session.server.url + "ws") as ws:
                    frames, estopped = [], False
                    end = time.monotonic() + 120
                    while len(frames) < 12 and time.monotonic() < end:
                        # Short waits: the server's pings would restart a long one for ever, and a
                        # starved viewer may see fewer frames than the loop made before it ends.
                        try:
                            msg = await ws.receive(timeout=2)
                        except asyncio.TimeoutError:
                            if th.is_alive():
                                continue
                            break
                        if msg.type == aiohttp.WSMsgType.TEXT:
                            m = json.loads(msg.data)
                            if m["type"] == "frame":
                                frames.append(m)
                        elif msg.type == aiohttp.WSMsgType.BINARY:
                            await ws.send_str('{"type":"ack"}')
                            if len(frames) == 6 and not estopped:
                                await ws.send_str('{"type":"control","action":"estop","operator":"lab"}')
                                estopped = True
                        else:
                            break
                    return frames
        frames = asyncio.run(watch())
    finally:
        th.join(60)
        session.close()
    assert not th.is_alive()
    assert out["errors"] == 0 and out["steps"] >= 12
    assert len(frames) >= 7  # the e-stop went with the 6th frame's ack
    assert max(f["robots_seen"] for f in frames) >= 6
    assert frames[0]["image"]["width"] == 560 and frames[0]["controller"] == "baseline"
    assert frames[-1]["light_status"]["state"] == "estop"
    assert out["light"] == "estop"


def test_steering_marks_commands_on_a_stale_state():
    hub = ConsoleHub()

    class Inner:
        def decide(self, state):
            return LightCommand(state.stamp, 1, 0.3, 0.2, 0.0, 0.2, source="ctl", stale=state.stale)

    ctrl = SteeredController(hub, {"a": Inner}, "a")
    c = ctrl.decide(_state(0.1, stale=True))
    assert c.stale and c.source == "ctl"
    hub.control("jog", "op", x=0.0, y=0.0)
    assert ctrl.decide(_state(0.2, stale=True)).stale
    assert not ctrl.decide(_state(0.3)).stale


def test_a_frame_is_offered_when_read_and_completed_with_its_state(cfg, any_server):
    """The console observer offers a camera frame the moment the loop reads it
    (with the newest state known, marked as older), and completes it with its
    own state after the step without announcing a new frame: a viewer that
    takes it then gets the frame's own state, the image encoded once."""
    from deploy.console.observer import ConsoleObserver
    from deploy.console.session import ConsoleSession
    from deploy.loop import Tick
    from vision.sources import Frame

    hub, srv = any_server
    session = ConsoleSession(cfg, camera_model(cfg), None, ConsoleConfig(port=0), hub=hub)
    obs = ConsoleObserver(session)
    frames = [Frame(np.full((1080, 1920, 3), 60 + k, np.uint8), time.time() - 0.2 + 0.05 * k, k) for k in range(3)]

    def tick(k):
        return Tick(k, 0.1 * k, _state(0.1 * k), LightCommand(0.0, k, 0.1, 0.1), "fresh", None, frames[k])

    obs.on_frame(frames[0])
    first = hub.latest()
    assert first[1].state is None and first[1].frame is frames[0].image
    obs.on_tick(tick(0))
    assert hub.latest()[0] == first[0] and hub.latest()[1].state.seq == 0  # same frame, no new version
    obs.on_frame(frames[1])
    version, snap = hub.latest()
    assert version == first[0] + 1 and snap.frame is frames[1].image
    assert snap.state.seq == 0 and snap.state_wall == frames[0].stamp  # the older frame's state, said so

    async def take():
        async with aiohttp.ClientSession() as s:
            async with s.ws_connect(srv.url + "ws", compress=15) as ws:
                # JPEG does not deflate: the server does not offer to.
                assert ws.compress == 0
                assert json.loads((await ws.receive()).data)["type"] == "hello"
                got = json.loads((await ws.receive(timeout=5)).data)
                assert (await ws.receive(timeout=5)).type == aiohttp.WSMsgType.BINARY
                return got

    got = asyncio.run(take())
    assert got["state_capture_wall"] == pytest.approx(frames[0].stamp)
    assert got["capture_wall"] == pytest.approx(frames[1].stamp) and got["image"]["width"] == 960
    obs.on_tick(tick(1))
    assert hub.latest() == (version, hub.latest()[1]) and hub.latest()[1].state_wall is None


def test_the_image_width_halves_down_to_what_the_page_shows():
    from deploy.console.server import shown_width

    assert [shown_width(960, w) for w in (None, 2000, 1001, 960, 700, 481, 480, 400, 130, 1)] == \
        [960, 960, 960, 960, 960, 960, 480, 480, 240, 120]
    assert shown_width(1000, 300) == 500 and shown_width(999, 10) == 999  # whole halves only


def test_a_page_that_shows_the_image_small_gets_a_smaller_image(any_server):
    """The ack says how wide the page shows the image: the next frame comes at
    the half of ``image_width`` that still covers it, the overlay in its pixels."""
    import cv2

    hub, srv = any_server

    async def run():
        async with aiohttp.ClientSession() as s, s.ws_connect(srv.url + "ws") as ws:
            assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"
            hub.publish(_snap(1))
            first = json.loads((await ws.receive(timeout=10)).data), (await ws.receive(timeout=10)).data
            await ws.send_str(json.dumps({"type": "ack", "width": 400}))
            hub.publish(_snap(2))
            second = json.loads((await ws.receive(timeout=10)).data), (await ws.receive(timeout=10)).data
            return first, second

    (f1, j1), (f2, j2) = asyncio.run(run())
    img1 = cv2.imdecode(np.frombuffer(j1, np.uint8), cv2.IMREAD_COLOR)
    img2 = cv2.imdecode(np.frombuffer(j2, np.uint8), cv2.IMREAD_COLOR)
    assert f1["image"] == {"width": 960, "height": 540} and img1.shape == (540, 960, 3)
    assert f2["seq"] == 2 and f2["image"] == {"width": 480, "height": 270} and img2.shape == (270, 480, 3)
    assert abs(f2["scale"] - f1["scale"] / 2) < 1e-9
    # the robot at the table's centre, near the centre of each image
    assert abs(f1["robots"][0][0] - 480) < 20 and abs(f2["robots"][0][0] - 240) < 10


@pytest.mark.skipif(not hasattr(__import__("os"), "sched_getscheduler"), reason="Linux scheduling calls")
def test_a_niced_console_process_runs_every_thread_niced_as_a_batch_task(cfg):
    """``[console] nice``: it shares no interpreter lock with the loop, so it may
    wait: nicer than the loop's process, and never preempting it on a viewer's
    ack; by default it runs as the loop does."""
    import os

    from deploy.console.process import ServerProcess

    cfg_nice = config_from_dict({**tomllib.loads(CFG), "console": {"nice": 7}})
    assert ConsoleConfig.from_config(cfg_nice).nice == 7
    with pytest.raises(ConfigError, match="console.nice"):
        ConsoleConfig.from_config(config_from_dict({**tomllib.loads(CFG), "console": {"nice": 40}}))
    mine = os.getpriority(os.PRIO_PROCESS, 0)
    for nice in (7, 0):
        srv = ServerProcess(ConsoleHub(), cfg, camera_model(cfg), ConsoleConfig(port=0, nice=nice))
        srv.start()
        try:
            pid = srv._proc.pid
            threads = [int(t) for t in os.listdir(f"/proc/{pid}/task")]
            assert len(threads) > 1  # the server's thread among them
            for tid in threads:
                assert os.getpriority(os.PRIO_PROCESS, tid) == min(19, mine + nice)
                assert os.sched_getscheduler(tid) == (os.SCHED_BATCH if nice else os.sched_getscheduler(0))
        finally:
            srv.stop()
