"""``kbarena node camera|controller|recorder``: the loop's other nodes on zenoh
(the light node is ``kbarena node light``). Topics: :mod:`deploy.nodes`."""
from __future__ import annotations

import argparse
import signal
import sys
import threading
from pathlib import Path

from .light_node import node_group


def _common(p):
    from deploy.logs import add_logging_args

    p.add_argument("--config", type=Path, required=True, help="arena config (TOML)")
    p.add_argument("--connect", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to connect to (repeatable; overrides zenoh.connect)")
    p.add_argument("--listen", action="append", default=None, metavar="ENDPOINT",
                   help="zenoh endpoint to listen on (repeatable; overrides zenoh.listen)")
    add_logging_args(p)


def register(sub):
    g = node_group(sub)
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = g.add_parser("camera", help="camera (or a stand-in) -> tracker -> ArenaState on zenoh", formatter_class=fmt,
                     description="Reads the configured camera, or a video file / image folder / recorded run in its "
                                 "place (paced like a camera), tracks robots, parts and light, and publishes one "
                                 "ArenaState and the frame (JPEG) per frame.")
    _common(p)
    p.add_argument("--camera", default=None, metavar="VIDEO",
                   help="video file, image folder, .mcap run or device number in place of the configured camera")
    p.add_argument("--repeat", action="store_true", help="start a video stand-in again when it ends")
    p.add_argument("--fps", type=float, default=None, help="frame rate for a stand-in (default: its own)")
    p.add_argument("--background", action="append", default=[], metavar="IMAGE",
                   help="lamp-off reference image of the board (repeatable)")
    p.add_argument("--no-frames", action="store_true", help="publish states only, not the frames")
    p.add_argument("--timings", action="store_true",
                   help="publish each frame's stage times on timing/camera (for kbarena bench loop)")
    p.set_defaults(func=run_camera)

    p = g.add_parser("controller", help="ArenaState -> controller -> LightCommand on zenoh", formatter_class=fmt,
                     description="Runs the one loop with the state from zenoh and the light across zenoh: each new "
                                 "state (latest wins) goes to the controller and its command to the light node. "
                                 "When states stop it says so and sends nothing, so the light goes safe.")
    _common(p)
    p.add_argument("--controller", default=None, help="controller name (default: lab.controller)")
    p.add_argument("--timings", action="store_true",
                   help="publish each step's stage times on timing/controller (for kbarena bench loop)")
    p.add_argument("--wait-for-start", action="store_true",
                   help="command the light dark until a console node sends start (console/control)")
    p.set_defaults(func=run_controller)

    p = g.add_parser("recorder", help="record every topic of the arena into run.mcap", formatter_class=fmt,
                     description="Subscribes to frames, states, commands, light status, e-stops, heartbeats and "
                                 "events and writes them to an MCAP file with Foxglove schemas.")
    _common(p)
    p.add_argument("--out", type=Path, default=None, help="the .mcap to write (default runs/<timestamp>/run.mcap)")
    p.set_defaults(func=run_recorder)

    p = g.add_parser("console", help="the operator console as a node: watch and steer the arena over zenoh",
                     formatter_class=fmt,
                     description="Serves the operator console from its own process: the camera node's frames and "
                                 "states, the light's command and status and every node's heartbeat, from zenoh. "
                                 "The e-stop goes to the light node; start, pause, stop, jog and select go to the "
                                 "controller node. The loop does not depend on it: killing it changes nothing.")
    _common(p)
    p.add_argument("--host", default=None, help="address to listen on (default [console] host, 127.0.0.1)")
    p.add_argument("--port", type=int, default=None, help="TCP port (default [console] port; 0 = any free port)")
    p.add_argument("--token", default=None, help="token every console request must carry")
    p.set_defaults(func=run_console)


def _setup(args):
    from arena.config import load_config
    from arena.light_config import light_driver_config
    from arena.topics import Topics
    from deploy.logs import setup_logging
    from deploy.nodes import zenoh_from_args

    setup_logging(args)
    cfg = load_config(args.config)
    zc = zenoh_from_args(light_driver_config(cfg).zenoh, args.connect, args.listen)
    return cfg, zc, Topics(cfg.name)


def _serve(name, zc, file, body) -> int:
    from deploy.shutdown import BoundedShutdown
    from deploy.zenoh import open_session

    # Once the node's own teardown is done, the session's close and the exit
    # run on a deadline, and so do they when the node fails.
    shutdown = BoundedShutdown()

    def serve():
        stop = threading.Event()
        old = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGTERM, signal.SIGINT)}
        try:
            session = open_session(zc, file)
            try:
                print(f"kbarena {name} node: up", file=sys.stderr, flush=True)
                body(session, stop)
            finally:
                shutdown.run("zenoh session", session.close)
        finally:
            for sig, h in old.items():
                signal.signal(sig, h)
        return 0
    return shutdown.main(serve)


def run_camera(args) -> int:
    from deploy.camera import PacedSource, is_live, open_camera
    from deploy.nodes import CameraNode
    from deploy.lab_config import lab_config
    from vision import Pipeline

    cfg, zc, topics = _setup(args)
    lab = lab_config(cfg)
    pipeline = Pipeline(cfg)
    if args.background:
        import cv2

        pipeline.learn_background([cv2.imread(str(b)) for b in args.background])
    if is_live(args.camera, cfg):
        source = open_camera(cfg, args.camera)
    else:
        source = PacedSource(lambda: open_camera(cfg, args.camera, fps=args.fps), fps=args.fps, repeat=args.repeat)

    def body(session, stop):
        node = CameraNode(source, pipeline, session, topics, lost_after=max(1.0, lab.lost_input_s),
                          publish_frames=not args.no_frames, timings=args.timings, frames=lab.frames)
        try:
            node.run(stop)
        finally:
            node.close()
            source.close()
    return _serve("camera", zc, cfg.file, body)


def run_controller(args) -> int:
    from deploy.console.hub import ConsoleHub
    from deploy.console.remote import steering_from_zenoh
    from deploy.console.steer import SteeredController
    from deploy.controllers import controller_names, make_controller
    from deploy.lab_config import lab_config
    from deploy.nodes import controller_loop

    cfg, zc, topics = _setup(args)
    lab = lab_config(cfg)
    name = args.controller or lab.controller
    first = [make_controller(name, cfg)]  # made now, so a bad name fails before the node is up

    def make(n):
        return first.pop() if first and n == name else make_controller(n, cfg)
    choices = {n: (lambda n=n: make(n)) for n in (*controller_names(), name)}
    # The console node's start, pause, stop, jog and select arrive on console/control.
    hub = ConsoleHub()
    steered = SteeredController(hub, choices, name, wait_for_start=args.wait_for_start, radius=cfg.light.radius,
                                intensity=cfg.light.intensity)

    def body(session, stop):
        sub = steering_from_zenoh(session, topics, hub)
        loop = controller_loop(steered, session, topics, lost_after=lab.lost_input_s, timings=args.timings)
        threading.Thread(target=lambda: (stop.wait(), loop.stop()), daemon=True).start()
        try:
            loop.run()
        finally:
            sub.undeclare()
            loop.shell.close()
    return _serve("controller", zc, cfg.file, body)


def run_recorder(args) -> int:
    from deploy.demo import default_out_dir
    from deploy.lab_config import lab_config
    from deploy.nodes import RecorderNode
    from deploy.recorder import RunRecorder
    from vision.config import camera_model

    cfg, zc, topics = _setup(args)
    lab = lab_config(cfg)
    out = args.out or default_out_dir(Path(lab.runs)) / "run.mcap"

    def body(session, stop):
        rec = RunRecorder(out, cfg, camera=camera_model(cfg), frames="jpeg",
                          meta={"controller": lab.controller, "state": "tracker", "source": "nodes"})
        node = RecorderNode(rec, session, topics)
        print(f"kbarena recorder node: writing {out}", file=sys.stderr, flush=True)
        try:
            node.run(stop)
        finally:
            node.close()
    return _serve("recorder", zc, cfg.file, body)


def run_console(args) -> int:
    from deploy.console import ConsoleConfig
    from deploy.console.remote import ForwardingHub, RemoteFeed, control_topic, zenoh_estop
    from deploy.console.session import ConsoleSession
    from vision.config import camera_model

    cfg, zc, topics = _setup(args)
    # This process runs no loop: the server's thread is all there is to it.
    conf = ConsoleConfig.from_config(cfg, host=args.host, port=args.port, token=args.token, process=False)

    def body(session, stop):
        pub = session.declare_publisher(control_topic(topics))
        hub = ForwardingHub(pub.put, estop_handler=zenoh_estop(session, topics))
        console = ConsoleSession(cfg, camera_model(cfg), None, conf, speed=float("inf"), hub=hub)
        url = console.start()
        feed = RemoteFeed(console, session, topics)
        shown = url + (f"?token={conf.token}" if conf.token else "")
        print(f"console: open {shown}", file=sys.stderr, flush=True)
        try:
            stop.wait()
        finally:
            feed.close()
            console.close()
            pub.undeclare()
    return _serve("console", zc, cfg.file, body)
