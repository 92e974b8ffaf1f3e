"""Twin physics speed: real-time factor per robot count, both locomotion models.

Physics alone (no rendering): one square part, the light circling it in
"target" motion, the swarm following. ``rtf`` is the direct model (a),
``rtf_realistic`` the phototaxis model (b); both with one thread. Rendering
times come from the renderer's own measurement when it is installed.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

from arena.config import ArenaConfig, TableConfig, config_from_dict
from arena.errors import ConfigError
from sim.world import Twin

DEFAULT_COUNTS = (15, 100, 1000)


def add_arguments(parser) -> None:
    parser.add_argument("--counts", default=",".join(map(str, DEFAULT_COUNTS)),
                        help="comma-separated robot counts (default %(default)s)")
    parser.add_argument("--seconds", type=float, default=120.0,
                        help="simulated seconds per measurement (default %(default)s; 1000+ robots run a quarter)")
    parser.add_argument("--dt", type=float, default=None, help="physics step in s (default: sim.dt of the config)")
    parser.add_argument("--no-render", action="store_true", help="skip the renderer timing")


def bench_config(n: int, model: str, dt: float | None) -> ArenaConfig:
    # Room for the swarm at about 15 % cover, never smaller than the default table.
    side = max(1.2, math.sqrt(n * math.pi * 0.0165 ** 2 / 0.15))
    cfg = config_from_dict({
        "robots": {"count": n, "model": model, "spawn_x": -0.25, "spawn_y": 0.0, "spawn_spread": 0.1},
        "parts": [{"shape": "square"}],
        "light": {"motion": "target", "x": -0.25, "y": 0.0},
    })
    cfg = replace(cfg, table=TableConfig(width=side, height=max(0.9, side)))
    if dt is not None:
        cfg = replace(cfg, sim=replace(cfg.sim, dt=dt))
    return cfg


def measure_rtf(n: int, model: str, seconds: float, dt: float | None = None) -> float:
    twin = Twin(bench_config(n, model, dt), seed=0)
    twin.advance(5.0)                              # let the swarm gather first
    wall = 0.0
    for k in range(int(seconds)):
        a = 2 * math.pi * k / 60.0
        t0 = time.perf_counter()
        twin.set_light_target(0.25 * math.cos(a + math.pi), 0.25 * math.sin(a + math.pi))
        twin.advance(1.0)
        wall += time.perf_counter() - t0
    return round(int(seconds) / wall, 1)


def _render_timing() -> dict:
    try:
        from deploy.bench._render_timing import measure
    except ImportError as e:
        return {"render_ms": None, "render_note": f"renderer timing not available ({e})"}
    return {"render_ms": measure()}


def run(args) -> dict:
    try:
        counts = [int(c) for c in str(args.counts).split(",") if c.strip()]
    except ValueError:
        raise ConfigError(None, "--counts", f"must be comma-separated whole numbers, got {args.counts!r}") from None
    if not counts or min(counts) < 1:
        raise ConfigError(None, "--counts", f"need robot counts >= 1, got {args.counts!r}")
    if not args.seconds >= 1.0:
        raise ConfigError(None, "--seconds", f"must be >= 1, got {args.seconds}")
    out: dict = {"rtf": {}, "rtf_realistic": {}}
    for key, model in (("rtf", "direct"), ("rtf_realistic", "phototaxis")):
        for n in counts:
            secs = args.seconds / 4 if n >= 1000 else args.seconds
            r = measure_rtf(n, model, max(secs, 1.0), args.dt)
            print(f"twin bench: {model} {n} robots: {r}x real time", file=sys.stderr)
            out[key][str(n)] = r
    dt = args.dt if args.dt is not None else ArenaConfig().sim.dt
    out["dt"] = dt
    if args.no_render:
        out.update({"render_ms": None, "render_note": "skipped (--no-render)"})
    else:
        out.update(_render_timing())
    return out
