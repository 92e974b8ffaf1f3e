"""The loop as separate node processes on real zenoh sessions (loopback only,
multicast scouting off): camera on a recorded video -> controller -> light
node driving an emulated DMX moving head, with the recorder listening. A
node that loses its input says so and the light goes safe; a killed
controller leaves the lamp dark at the dead-man's time."""
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap_check import validate_mcap

from arena import calibfile
from arena.codec import decode, encode
from arena.config import load_config
from arena.light_config import ZenohConfig, light_driver_config
from arena.messages import EStop, LightStatus
from arena.models import LampModel
from arena.topics import Topics
from deploy.light_node import open_session, run_light_node
from deploy.lab import free_port
from deploy.runfile import RunFile
from sim.dmx_emulator import DmxMovingHeadEmulator

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow
TIMEOUT_MS = 300


@pytest.fixture
def lab(tmp_path):
    from deploy.vision_scenarios import Scenario, write_clip

    scen = {"name": "nodes", "table": {"width": 0.5, "height": 0.4},
            "robots": {"count": 8, "spawn_x": -0.1, "spawn_y": 0.0, "spawn_spread": 0.05},
            "light": {"radius": 0.08, "x": -0.1, "y": 0.0, "profile": "gaussian"},
            "parts": [{"id": 0, "shape": "square", "size": 0.1, "x": 0.05, "y": 0.0, "marker": 2}],
            "goal": {"part": 0, "x": 0.15, "y": 0.0},
            "camera": {"width": 560, "height": 440, "px_per_mm": 1.0, "height_m": 1.2, "fps": 10}}
    video, ref, conf, _ = write_clip(Scenario("nodes", scen, frames=10), tmp_path / "clip", seed=4)
    emu = DmxMovingHeadEmulator(LampModel(np.array([0.0, 0.0, 2.0])), link_path=str(tmp_path / "ttyDMX"),
                                pan_rate_deg_s=3000.0, tilt_rate_deg_s=3000.0)
    calibfile.save(conf.parent / "lamp.json", LampModel(np.array([0.0, 0.0, 2.0])))
    light_ep = f"tcp/127.0.0.1:{free_port()}"
    conf.write_text(conf.read_text() + f"""
[zenoh]
mode = "peer"
listen = ["{light_ep}"]
[lab]
lost_input_s = 0.3
[light_driver]
backend = "dmx"
[light_driver.dmx]
port = "{emu.path}"
lamp = "lamp.json"
[light_driver.safety]
max_lamp_rate_deg = 2000.0
max_speed = 5.0
intensity_rate = 100.0
[light_driver.watchdog]
timeout_ms = {TIMEOUT_MS}
[light_driver.node]
status_hz = 50
""")
    cfg = light_driver_config(load_config(conf))
    stop = threading.Event()
    t = threading.Thread(target=run_light_node, args=(cfg,), kwargs={"stop": stop}, daemon=True)
    t.start()
    procs = []

    def start(kind, *extra, listen=None, connect=()):
        argv = [sys.executable, "-m", "deploy.cli", "node", kind, "--config", str(conf), *extra]
        argv += [a for ep in connect for a in ("--connect", ep)]
        argv += ["--listen", listen] if listen else []
        p = subprocess.Popen(argv, cwd=REPO, stderr=subprocess.PIPE, text=True)
        procs.append(p)
        assert "node: up" in p.stderr.readline()
        return p

    yield {"conf": conf, "video": video, "ref": ref, "emu": emu, "light": light_ep, "start": start,
           "tmp": tmp_path}
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
    stop.set()
    t.join(timeout=5.0)
    emu.close()


def test_nodes_steer_the_lamp_and_go_safe_when_input_or_controller_is_lost(lab):
    emu, light_ep = lab["emu"], lab["light"]
    topics = Topics("nodes")
    camera_ep, rec_out = f"tcp/127.0.0.1:{free_port()}", lab["tmp"] / "run.mcap"
    sess = open_session(ZenohConfig(mode="peer", connect=(light_ep, camera_ep)))
    statuses, events = [], []
    sess.declare_subscriber(topics.light_status,
                            lambda s: statuses.append((time.monotonic(), decode(s.payload.to_bytes(), LightStatus))))
    sess.declare_subscriber(f"{topics.root}/events", lambda s: events.append(json.loads(s.payload.to_bytes())))
    timings = {"camera": {}, "controller": {}}

    def on_timing(sample):
        m = json.loads(sample.payload.to_bytes())
        timings[m["node"]][m["seq"]] = m
    sess.declare_subscriber(f"{topics.root}/timing/*", on_timing)
    camera_args = ("--camera", str(lab["video"]), "--repeat", "--background", str(lab["ref"]), "--timings")
    try:
        recorder = lab["start"]("recorder", "--out", str(rec_out), connect=(light_ep, camera_ep))
        camera = lab["start"]("camera", *camera_args, listen=camera_ep, connect=(light_ep,))
        controller = lab["start"]("controller", "--wait-for-start", "--timings", connect=(light_ep, camera_ep))
        console = lab["start"]("console", "--port", "0", connect=(light_ep, camera_ep))
        url = _console_url(console)

        # The console as a node: the camera node's frames and states in the
        # page with the controller node's phase; the lamp dark until start;
        # pause and start to the controller node, the e-stop to the light node.
        waiting, running, (pause, start, estop) = _console_round(url, emu)
        assert waiting["robots_seen"] > 0 and waiting["light_status"] is not None
        assert "camera" in waiting["heartbeats"] and waiting["controller"] and waiting["choices"]
        assert waiting["phase"] == "waiting" and waiting["lamp_lit"] is False
        assert running["mode"] == "running" and running["phase"] != "waiting"
        assert pause["ok"] and start["ok"] and "controller node" in pause["text"] and estop["ok"]
        # Both nodes told their stage marks, in order, for the same frames (the state's seq).
        both = sorted(set(timings["camera"]) & set(timings["controller"]))
        assert both, timings
        cam, ctl = timings["camera"][both[-1]]["wall"], timings["controller"][both[-1]]["wall"]
        assert cam["read"] <= cam["tracked"] <= cam["encoded"] <= cam["published"] <= cam["image_published"]
        assert cam["encoded"] <= ctl["received"] <= ctl["taken"] <= ctl["sensed"] <= ctl["decided"]
        assert timings["camera"][both[-1]]["stamp"] == timings["controller"][both[-1]]["stamp"]
        assert emu.wait_for(lambda s: not s.lit, 10.0), "the console's e-stop did not darken the lamp"
        deadline = time.monotonic() + 10
        while statuses[-1][1].state != "estop":
            assert time.monotonic() < deadline, statuses[-1]
            time.sleep(0.05)
        # The console dies: the light node keeps the latch; the operator resets it.
        os.kill(console.pid, signal.SIGKILL)
        console.wait()
        time.sleep(0.3)
        assert statuses[-1][1].state == "estop" and not emu.state().lit
        sess.put(topics.estop, encode(EStop(time.time(), int(time.time() * 1000), False, "operator")))
        assert emu.wait_for(lambda s: s.lit, 30.0), "the loop did not come back after the reset"

        # The camera dies: the controller says it lost its input and the lamp goes dark.
        os.kill(camera.pid, signal.SIGKILL)
        camera.wait()
        assert emu.wait_for(lambda s: not s.lit, 10.0), "the lamp stayed on without a camera"
        deadline = time.monotonic() + 10.0
        while not any(e["node"] == "controller" and e["kind"] == "lost_input" for e in events):
            assert time.monotonic() < deadline, events
            time.sleep(0.05)

        # A new camera: the loop comes back.
        lab["start"]("camera", *camera_args, listen=camera_ep, connect=(light_ep,))
        assert emu.wait_for(lambda s: s.lit, 60.0), "the lamp did not come back with the camera"

        # The controller dies: dark at the dead-man's time.
        time.sleep(0.5)
        os.kill(controller.pid, signal.SIGKILL)
        killed = time.monotonic()
        controller.wait()
        assert emu.wait_for(lambda s: not s.lit, 10.0), "the lamp stayed on after the controller died"
        time.sleep(0.2)
        after = [s for t, s in statuses if t > killed]
        first_safe = next(s for s in after if s.state == "safe")
        # The light node's own measure: it went safe once the last command was
        # older than the watchdog allows, not later than a few ticks after.
        assert TIMEOUT_MS / 1000 <= first_safe.command_age <= TIMEOUT_MS / 1000 + 0.5, first_safe
        assert any(s.state == "armed" for t, s in statuses if t < killed)
        recorder.send_signal(signal.SIGTERM)
        assert recorder.wait(timeout=20) == 0
    finally:
        sess.close()
    counts = validate_mcap(rec_out)
    for topic in ("/camera/image", "/arena/state", "/light/command", "/light/status", "/heartbeat", "/events",
                  "/arena/scene"):
        assert counts[topic] > 0, (topic, counts)
    run = RunFile(rec_out)
    kinds = [m.message for _, _, m in run.messages(["/events"])]
    assert any("controller.lost_input" in k for k in kinds), kinds


def _console_round(url, emu):
    """A viewer on the console node: a frame with its image while the
    controller waits (the lamp dark), start and the lamp lit, a frame that
    shows it running, then pause, start and e-stop; returns both frames and
    the answers."""
    import asyncio

    import aiohttp

    async def session():
        async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws") as ws:
            assert json.loads((await ws.receive(timeout=30)).data)["type"] == "hello"

            async def frame_where(pred, seconds=60.0):
                end = time.monotonic() + seconds
                while True:
                    assert time.monotonic() < end, "no such frame in the console"
                    msg = await ws.receive(timeout=30)
                    if msg.type == aiohttp.WSMsgType.TEXT and json.loads(msg.data)["type"] == "frame":
                        f = json.loads(msg.data)
                        f["lamp_lit"] = emu.state().lit
                        if not f["has_image"]:
                            await ws.send_str('{"type":"ack"}')
                        if f["has_image"] and pred(f):
                            return f
                    elif msg.type == aiohttp.WSMsgType.BINARY:
                        assert msg.data[:2] == b"\xff\xd8"  # the camera node's JPEG
                        await ws.send_str('{"type":"ack"}')

            async def answer(control):
                await ws.send_str(json.dumps({"type": "control", "operator": "ada", **control}))
                while True:
                    m = await ws.receive(timeout=30)
                    if m.type == aiohttp.WSMsgType.TEXT and json.loads(m.data)["type"] == "answer":
                        return json.loads(m.data)
                    await ws.send_str('{"type":"ack"}')

            # The camera node's heartbeat (about once a second) and the controller's
            # status (twice a second) may come after the first frames.
            waiting = await frame_where(lambda f: f["light_status"] is not None and "camera" in f["heartbeats"]
                                        and f["phase"] and f["robots_seen"] > 0)
            time.sleep(0.5)  # states keep coming: the lamp stays dark while the controller waits
            waiting["lamp_lit"] = waiting["lamp_lit"] or emu.state().lit
            assert (await answer({"action": "start"}))["ok"]
            running = await frame_where(lambda f: f["mode"] == "running" and f["lamp_lit"])
            return waiting, running, [await answer(c) for c in
                                      ({"action": "pause"}, {"action": "start"}, {"action": "estop"})]

    return asyncio.run(session())


def _console_url(proc) -> str:
    line = proc.stderr.readline()
    for _ in range(20):
        if "console: open " in line or not line:
            break
        line = proc.stderr.readline()
    threading.Thread(target=lambda: [None for _ in proc.stderr], daemon=True).start()  # keep the pipe empty
    return line.split("console: open ", 1)[1].strip()


def test_a_camera_node_with_raw_frames_tracks_them_raw_and_sends_their_jpeg_after_the_state(tmp_path):
    """``lab.frames = "jpeg_async"``: a frame born raw is tracked as it is, its
    state goes out at once and its JPEG after it, from the node's encoder
    thread, over a real zenoh session on loopback; every image pairs with its
    state by stamp."""
    import cv2
    from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage

    from arena.messages import ArenaState
    from deploy.nodes import CameraNode
    from deploy.vision_scenarios import Scenario, write_clip
    from vision import Pipeline
    from vision.sources import VideoFileSource

    scen = {"name": "rawcam", "table": {"width": 0.5, "height": 0.4},
            "robots": {"count": 6, "spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 0.1},
            "light": {"radius": 0.08, "x": 0.1, "y": -0.05, "profile": "gaussian"},
            "camera": {"width": 400, "height": 320, "px_per_mm": 0.8, "height_m": 1.2}}
    video, ref, conf, _ = write_clip(Scenario("rawcam", scen, frames=6), tmp_path, seed=2)
    cfg = load_config(conf)
    topics = Topics(cfg.name)
    ep = f"tcp/127.0.0.1:{free_port()}"
    node_sess = open_session(ZenohConfig(mode="peer", listen=(ep,)))
    sess = open_session(ZenohConfig(mode="peer", connect=(ep,)))
    got = []
    sess.declare_subscriber(topics.state, lambda s: got.append(("state", decode(s.payload.to_bytes(), ArenaState))))
    sess.declare_subscriber(topics.camera_image,
                            lambda s: got.append(("image", CompressedImage.FromString(s.payload.to_bytes()))))
    time.sleep(0.5)  # the peers find each other
    background = [cv2.imread(str(ref))]
    pipe, twin_pipe = Pipeline(cfg), Pipeline(cfg)
    pipe.learn_background(background)
    twin_pipe.learn_background(background)
    node = CameraNode(VideoFileSource(video), pipe, node_sess, topics, frames="jpeg_async")
    try:
        frames = list(VideoFileSource(video))
        states = [node.step(f) for f in frames]
        node.close()  # waits for the encoder
        deadline = time.monotonic() + 10
        while sum(k == "image" for k, _ in got) + node.images_skipped < len(frames) and time.monotonic() < deadline:
            time.sleep(0.05)
    finally:
        sess.close()
        node_sess.close()
    # The tracker saw the raw pixels: the same states as a tracker of its own on the same
    # frames (stamped, as on the wire, in whole nanoseconds).
    from dataclasses import replace

    for f, st in zip(frames, states):
        want = twin_pipe.process(replace(f, stamp=round(f.stamp * 1e9) / 1e9))
        assert np.array_equal(st.robot_xy, want.robot_xy) and st.stamp == want.stamp
    images = [m for k, m in got if k == "image"]
    assert images and len(images) + node.images_skipped == len(frames)
    # Every image names its frame's state (the console and the recorder pair them by stamp,
    # whichever of the two keys a subscriber hears first).
    state_ns = {round(v.stamp * 1e9) for k, v in got if k == "state"}
    assert len(state_ns) == len(frames)
    for m in images:
        assert m.timestamp.seconds * 1_000_000_000 + m.timestamp.nanos in state_ns
        assert cv2.imdecode(np.frombuffer(m.data, np.uint8), cv2.IMREAD_COLOR).shape == frames[0].image.shape
