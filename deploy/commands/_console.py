"""The ``--console`` options shared by every command that runs a loop."""
from __future__ import annotations

import contextlib
import math
import sys


def add_console_arguments(p, twin: bool = True) -> None:
    g = p.add_argument_group("operator console")
    g.add_argument("--console", action="store_true",
                   help="serve the operator console (live view, e-stop, controls) while the loop runs")
    g.add_argument("--console-host", default=None,
                   help="address to listen on (default [console] host, 127.0.0.1; others need a token)")
    g.add_argument("--console-port", type=int, default=None, help="TCP port (default [console] port, 8470; 0 = any)")
    g.add_argument("--console-token", default=None, help="token every console request must carry")
    if twin:
        g.add_argument("--speed", type=float, default=None,
                       help="twin seconds per wall second with --console (default 1: real time); 0 = as fast as it can")
    g.add_argument("--wait-for-start", action="store_true",
                   help="with --console: keep the light dark until the operator presses start")


@contextlib.contextmanager
def open_console(args, cfg, camera=None):
    """A started ``ConsoleSession`` when ``--console`` was given, else None."""
    if not getattr(args, "console", False):
        yield None
        return
    from deploy.console import ConsoleConfig
    from deploy.console.session import ConsoleSession

    if camera is None:
        from vision.config import camera_model
        camera = camera_model(cfg)
    conf = ConsoleConfig.from_config(cfg, host=args.console_host, port=args.console_port, token=args.console_token)
    speed = getattr(args, "speed", None)
    # The table runs in its own time (the camera paces it); the twin at ``--speed`` x real time.
    speed = math.inf if not hasattr(args, "speed") else 1.0 if speed is None else math.inf if speed <= 0 else speed
    session = ConsoleSession(cfg, camera, estop=None, conf=conf, speed=speed)
    session.wait_for_start = bool(args.wait_for_start)
    url = session.start()
    shown = url + (f"?token={conf.token}" if conf.token else "")
    print(f"console: open {shown}", file=sys.stderr, flush=True)
    try:
        yield session
    finally:
        session.close()
