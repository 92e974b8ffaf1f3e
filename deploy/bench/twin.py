"""Twin physics speed: real-time factor per robot count, both locomotion models.

Physics alone (no rendering), one thread, ``sim.dt`` and ``sim.iterations`` of
the default config unless overridden. Every measurement has one square part
(0.15 m) at the table centre and the light in "target" motion circling it at
0.25 m, one lap per minute, with the swarm following. The table grows with
the swarm so that robots cover 15 % of it (ARK: ~1000 Kilobots on a 2 m
table), a square never narrower than the default 1.2 m. Two scenarios:

``spread``    robots start at random over the whole table, as they stand when
              an experiment begins; during the measurement the swarm gathers
              towards the light (model (a) draws every robot to it, and 1000
              of them end the default two minutes packed round it).
``gathered``  robots start packed edge to edge round the light (the densest
              contact graph: pushed together, a robot touches 5 to 6
              others). The worst case for the contact solver.

Each measurement runs ``--warmup`` untimed simulated seconds, then
``--seconds`` timed ones, the light re-aimed once a second.

``steps_per_s``: push-env steps (actions) per second at 15 robots, of the
single env and of the batched env with ``--batch-sizes`` sub-environments
(summed over them), both running the same episodes (``same_episodes``
checks that they came out bit for bit the same), ``batched_speedup`` their
ratio (``cpu_*`` the same over CPU time), ``solver`` what a physics step
of one arena costs in all and inside the pymunk solver (which batching
cannot share), single and batched, and the speed-up that bounds
(``speedup_bound``); ``solver_parts``: one solver call of one arena with
parts of the scene taken out (what iterations, joints and contacts cost);
``fixed_cost``: one physics step of an empty arena (no
robots, no parts), what a step costs whatever the swarm. ``--env-only``
measures just these. ``rtf*`` are
simulated over wall-clock seconds; the machine may be shared, so ``cpu_rtf``
gives the same over process CPU time. ``contacts_per_robot`` is the mean
number of other robots each robot touches (within 1 mm) at the end of the
timed run: how dense the measured swarm was. ``rtf`` / ``rtf_realistic`` are
models (a) "direct" / (b) "phototaxis" in the spread scenario, ``*_gathered``
the same in the gathered one.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import replace

from scipy.spatial import cKDTree

from arena.config import ArenaConfig, TableConfig, config_from_dict
from arena.errors import ConfigError
from sim.world import Twin

DEFAULT_COUNTS = (15, 100, 1000)
SCENARIOS = ("spread", "gathered")
MODELS = (("rtf", "direct"), ("rtf_realistic", "phototaxis"))
COVER = 0.15
LIGHT_START = (-0.25, 0.0)
LIGHT_ORBIT = 0.25          # m around the part
LAP = 60.0                  # s per lap of the light


def add_arguments(parser) -> None:
    parser.add_argument("--counts", default=",".join(map(str, DEFAULT_COUNTS)),
                        help="comma-separated robot counts (default %(default)s)")
    parser.add_argument("--seconds", type=float, default=120.0,
                        help="timed simulated seconds per measurement (default %(default)s)")
    parser.add_argument("--warmup", type=float, default=5.0,
                        help="untimed simulated seconds before each measurement (default %(default)s)")
    parser.add_argument("--scenario", choices=("both",) + SCENARIOS, default="both",
                        help="robot start: spread over the table, gathered round the light, or both (default %(default)s)")
    parser.add_argument("--dt", type=float, default=None, help="physics step in s (default: sim.dt of the config)")
    parser.add_argument("--iterations", type=int, default=None,
                        help="constraint-solver passes per step (default: sim.iterations of the config)")
    parser.add_argument("--no-render", action="store_true", help="skip the renderer timing")
    parser.add_argument("--batch-sizes", default="1,8,32",
                        help="sub-environments of the batched push env to time (default %(default)s; '' skips it)")
    parser.add_argument("--env-steps", type=int, default=60,
                        help="timed steps of every episode for steps_per_s (default %(default)s)")
    parser.add_argument("--env-rounds", type=int, default=2,
                        help="rounds of the steps_per_s runs, the best of them reported (default %(default)s)")
    parser.add_argument("--env-only", action="store_true",
                        help="only steps_per_s and the fixed cost: no real-time factors, no renderer timing")


def table_side(n: int) -> tuple[float, float]:
    """A square table (m) on which ``n`` robots cover ``COVER`` of it, at
    least as wide as the default one."""
    side = max(TableConfig().width, math.sqrt(n * math.pi * ArenaConfig().robots.radius ** 2 / COVER))
    return side, side


def bench_config(n: int, model: str, dt: float | None = None, scenario: str = "gathered",
                 iterations: int | None = None) -> ArenaConfig:
    if scenario not in SCENARIOS:
        raise ConfigError(None, "--scenario", f"must be one of {', '.join(SCENARIOS)}, got {scenario!r}")
    w, h = table_side(n)
    if scenario == "spread":
        # a spread wider than the table: every free spot is equally likely
        spawn = {"spawn_x": 0.0, "spawn_y": 0.0, "spawn_spread": 2.0 * math.hypot(w, h)}
    else:
        # free_spots fills outwards from the light when the disc is full
        spawn = {"spawn_x": LIGHT_START[0], "spawn_y": LIGHT_START[1], "spawn_spread": 0.1}
    cfg = config_from_dict({
        "robots": {"count": n, "model": model, **spawn},
        "parts": [{"shape": "square"}],
        "light": {"motion": "target", "x": LIGHT_START[0], "y": LIGHT_START[1]},
    })
    cfg = replace(cfg, table=TableConfig(width=w, height=h))
    sim = cfg.sim
    if dt is not None:
        sim = replace(sim, dt=dt)
    if iterations is not None:
        sim = replace(sim, iterations=iterations)
    return replace(cfg, sim=sim)


def measure(n: int, model: str, seconds: float, dt: float | None = None, scenario: str = "gathered",
            warmup: float = 5.0, iterations: int | None = None) -> dict:
    """Real-time factors (wall and CPU) and the final contact density of one run."""
    twin = Twin(bench_config(n, model, dt, scenario, iterations), seed=0)
    twin.advance(warmup)
    wall = cpu = 0.0
    whole = int(seconds)
    for k in range(whole):
        a = 2 * math.pi * k / LAP + math.pi
        w0, c0 = time.perf_counter(), time.process_time()
        twin.set_light_target(LIGHT_ORBIT * math.cos(a), LIGHT_ORBIT * math.sin(a))
        twin.advance(1.0)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
    return {"rtf": round(whole / wall, 1), "cpu_rtf": round(whole / max(cpu, 1e-9), 1),
            "contacts_per_robot": round(robot_contacts(twin) / n, 2)}


def firmware_rtf(args, counts, out: dict, cpu: dict, contacts: dict) -> None:
    """``rtf_firmware``: robots running the Kilobot program in firmware/
    (``robots.model = "firmware"``), in the spread scenario, beside
    ``rtf_realistic`` (the Python model of the same robot)."""
    k = "rtf_firmware"
    out[k], cpu[k], contacts[k] = {}, {}, {}
    for n in counts:
        r = measure(n, "firmware", args.seconds, args.dt, "spread", args.warmup, args.iterations)
        print(f"twin bench: spread firmware {n} robots: {r['rtf']}x real time ({r['cpu_rtf']}x on CPU time)",
              file=sys.stderr)
        out[k][str(n)], cpu[k][str(n)], contacts[k][str(n)] = r["rtf"], r["cpu_rtf"], r["contacts_per_robot"]


def robot_contacts(twin: Twin, gap: float = 0.001) -> int:
    """Robot-robot touches (each counted for both robots): centres closer
    than a diameter plus ``gap``."""
    xy = twin.robot_xy()
    pairs = cKDTree(xy).query_pairs(2.0 * twin.cfg.robots.radius + gap, output_type="ndarray")
    return 2 * len(pairs)


def _render_timing() -> dict:
    try:
        from deploy.bench._render_timing import measure as render_measure
    except ImportError as e:
        return {"render_ms": None, "render_note": f"renderer timing not available ({e})"}
    return {"render_ms": render_measure()}


def _batch_sizes(args) -> list[int]:
    """The checked ``--batch-sizes`` (and ``--env-steps``, ``--env-rounds``)."""
    try:
        sizes = [int(k) for k in str(args.batch_sizes).split(",") if k.strip()]
    except ValueError:
        raise ConfigError(None, "--batch-sizes", f"must be comma-separated whole numbers, got {args.batch_sizes!r}") from None
    if any(k < 1 for k in sizes):
        raise ConfigError(None, "--batch-sizes", f"need sub-environment counts >= 1, got {args.batch_sizes!r}")
    if args.env_steps < 1:
        raise ConfigError(None, "--env-steps", f"must be >= 1, got {args.env_steps}")
    if args.env_rounds < 1:
        raise ConfigError(None, "--env-rounds", f"must be >= 1, got {args.env_rounds}")
    return sizes


def _env_throughput(args) -> dict:
    """steps_per_s of the push env, single and batched, and the fixed step cost."""
    from deploy.bench._twin_batch import ROBOTS, empty_step_us, env_throughput, solver_parts

    sizes = _batch_sizes(args)
    out: dict = {"fixed_cost": empty_step_us()}
    fc = out["fixed_cost"]
    print(f"twin bench: empty arena: {fc['fixed_step_us']} us per physics step, {fc['fixed_step_cpu_us']} us "
          f"of CPU ({fc['fixed_solver_cpu_us']} us of it in the solver)", file=sys.stderr)
    if not sizes:
        return out
    print(f"twin bench: push env, {ROBOTS} robots, {max(sizes)} episodes x {args.env_steps} steps "
          f"single and batched ({args.env_rounds} rounds)", file=sys.stderr)
    r = env_throughput(sizes, args.env_steps, rounds=args.env_rounds)
    ps, cps = r["steps_per_s"], r["cpu_steps_per_s"]
    for k in map(str, sizes):
        print(f"twin bench: push env, {ROBOTS} robots, batch of {k}: {ps[k]} steps/s, {cps[k]} per CPU second "
              f"(single env {ps['single']}, {cps['single']})", file=sys.stderr)
    out["steps_per_s"] = {"single": ps["single"], "batched": {k: ps[k] for k in map(str, sizes)}}
    out["cpu_steps_per_s"] = {"single": cps["single"], "batched": {k: cps[k] for k in map(str, sizes)}}
    out["batched_speedup"] = {k: round(ps[k] / ps["single"], 2) for k in map(str, sizes)}
    out["cpu_batched_speedup"] = {k: round(cps[k] / cps["single"], 2) for k in map(str, sizes)}
    out["same_episodes"] = r["same_episodes"]
    out["solver"] = r["solver"]
    for k in map(str, sizes):
        sv = r["solver"][k]
        print(f"twin bench: batch of {k}: {sv['step_us']} us per arena step, {sv['solver_us_per_step']} in the solver "
              f"(single env {r['solver']['single']['step_us']}: bound {sv['speedup_bound']}x)", file=sys.stderr)
    print("twin bench: the solver's parts (one cpSpaceStep with parts of the scene taken out)", file=sys.stderr)
    out["solver_parts"] = solver_parts()
    out["steps_per_s_note"] = (
        f"push env steps (one 1 s action = 10 physics steps each, summed over sub-environments) per second, "
        f"{ROBOTS} robots, direct model, square part, default arena, random actions; single and batched run "
        f"the same {r['episodes']} episodes x {r['steps_per_episode']} steps (same_episodes: their final states "
        f"agree bit for bit), resets not timed, best of {r['rounds']} rounds; solver: CPU microseconds per "
        "physics step of one arena, all of it (step_us: the env's whole step over its physics steps) and inside "
        "the pymunk solver call (solver_us_per_step, thread CPU read around each call inside the compiled step "
        "loop), timed in one more run of the same episodes, single env and each batch: the solver is not "
        "shared between arenas, so the single env's step_us over the batch's solver_us_per_step bounds the "
        "batched speed-up (speedup_bound); solver_parts: CPU us of one cpSpaceStep of one arena in the push "
        "env's states (8 episodes after 20 actions, a Python loop, the call's ~0.5 us included) as built and "
        "with parts of the scene taken out (one_iteration: 1 solver pass instead of 10; no_drive_joints: the "
        "robots' pivot joints removed; no_contacts: every shape removed; bodies_only: shapes and joints "
        "removed; spatial_hash: the spatial hash instead of the bounding-box tree), arbiters: colliding shape "
        "pairs per arena; fixed_cost: one physics step of an arena with no robots and no parts (fixed_step_*: "
        "the twin's step; fixed_solver_*: cpSpaceStep alone called from a Python loop, the call's own cost "
        "included)")
    return out


def run(args) -> dict:
    try:
        counts = [int(c) for c in str(args.counts).split(",") if c.strip()]
    except ValueError:
        raise ConfigError(None, "--counts", f"must be comma-separated whole numbers, got {args.counts!r}") from None
    if not counts or min(counts) < 1:
        raise ConfigError(None, "--counts", f"need robot counts >= 1, got {args.counts!r}")
    if not args.seconds >= 1.0:
        raise ConfigError(None, "--seconds", f"must be >= 1, got {args.seconds}")
    if not args.warmup >= 0.0:
        raise ConfigError(None, "--warmup", f"must be >= 0, got {args.warmup}")
    if args.dt is not None and not 0.0 < args.dt <= 1.0:
        raise ConfigError(None, "--dt", f"must be within (0, 1] s, got {args.dt}")
    if args.iterations is not None and args.iterations < 1:
        raise ConfigError(None, "--iterations", f"must be >= 1, got {args.iterations}")
    _batch_sizes(args)              # bad input fails before minutes of measuring
    if args.env_only:
        return _env_throughput(args)
    scenarios = SCENARIOS if args.scenario == "both" else (args.scenario,)
    out: dict = {}
    cpu: dict = {}
    contacts: dict = {}
    for scenario in scenarios:
        suffix = "" if scenario == "spread" else "_" + scenario
        for key, model in MODELS:
            k = key + suffix
            out[k], cpu[k], contacts[k] = {}, {}, {}
            for n in counts:
                r = measure(n, model, args.seconds, args.dt, scenario, args.warmup, args.iterations)
                print(f"twin bench: {scenario} {model} {n} robots: {r['rtf']}x real time "
                      f"({r['cpu_rtf']}x on CPU time, {r['contacts_per_robot']} contacts per robot)", file=sys.stderr)
                out[k][str(n)], cpu[k][str(n)], contacts[k][str(n)] = r["rtf"], r["cpu_rtf"], r["contacts_per_robot"]
    firmware_rtf(args, counts, out, cpu, contacts)
    d = ArenaConfig().sim
    out["cpu_rtf"] = cpu
    out["contacts_per_robot"] = contacts
    out["dt"] = args.dt if args.dt is not None else d.dt
    out["iterations"] = args.iterations if args.iterations is not None else d.iterations
    out["seconds"] = float(int(args.seconds))
    out["warmup"] = args.warmup
    out["tables_m"] = {str(n): [round(v, 2) for v in table_side(n)] for n in counts}
    out["scenario"] = ("one square part at the centre, light circling it at 0.25 m once a minute; robots cover "
                       "15 % of the table; rtf*: robots start spread at random over the table; *_gathered: robots "
                       "start packed round the light")
    out.update(_env_throughput(args))
    if args.no_render:
        out.update({"render_ms": None, "render_note": "skipped (--no-render)"})
    else:
        out.update(_render_timing())
    return out
