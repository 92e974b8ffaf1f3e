"""``kbarena replay run.mcap``: tracker and controller again over a recorded run."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def register(sub):
    p = sub.add_parser(
        "replay", help="run tracker and controller again over a recorded run and compare",
        description="Reads a run recorded by demo, run or the recorder node (run.mcap), runs the tracker and the "
                    "controller again on its frames with its recorded config, camera model and reference frames, "
                    "and compares the states and light commands with the recorded ones. Prints one JSON object; "
                    "exits 1 when they differ. --camera VIDEO replays a plain video (or any camera stand-in) "
                    "instead of the recorded frames.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("run", type=Path, help="the recorded run (.mcap)")
    p.add_argument("--config", type=Path, default=None, help="arena config instead of the recorded one")
    p.add_argument("--camera", default=None, metavar="VIDEO",
                   help="video file, image folder, device number or another .mcap in place of the recorded frames")
    p.add_argument("--controller", default=None, help="controller name instead of the recorded one")
    p.add_argument("--record", type=Path, default=None, metavar="OUT.mcap", help="record the replay too")
    p.set_defaults(func=run)


def run(args) -> int:
    from arena.config import load_config
    from deploy.replay import replay
    from deploy.runfile import RunFile

    import tempfile

    observers = []
    with tempfile.TemporaryDirectory(prefix="kbarena-replay-") as tmp:
        if args.record is not None:
            from deploy.recorder import RunRecorder

            rf = RunFile(args.run)
            cfg_path = args.config or rf.extract(Path(tmp))
            if cfg_path is None:
                from arena.errors import ConfigError

                raise ConfigError(str(args.run), None, "records no config; give one with --config")
            observers.append(RunRecorder(args.record, load_config(cfg_path), camera=rf.camera_model(),
                                         meta={**rf.metadata.get("run", {}), "replay_of": str(args.run)}))
        print(f"replay: {args.run}", file=sys.stderr)
        result = replay(args.run, config=args.config, camera=args.camera, controller=args.controller,
                        observers=observers)
    summary = result.summary()
    json.dump(summary, sys.stdout)
    sys.stdout.write("\n")
    if args.camera is None and not summary["identical"]:
        if summary.get("frames_encoded_after"):
            print(f"replay: {summary['frames_encoded_after']} recorded frames were JPEG-encoded after the tracker "
                  "saw their raw pixels (frames = \"jpeg_async\"): a replay comes close, not bit for bit; "
                  "record with frames = \"jpeg\" or \"raw\" for an exact one", file=sys.stderr)
        return 1
    return 0
