"""Assembly plans on the twin: success rate and time per plan, robot model and pusher.

Prints ``{PLAN: {MODEL: {PUSHER: {"success_rate", "median_time_s", "median_max_position_error_mm",
"median_max_heading_error_deg", "runs", "failed_seeds", "median_cpu_s"}}}, "push-demo": {MODEL:
{"hand": {...}}}, "settings": {...}}`` over ``--seeds`` seeds. ``median_time_s`` is over the
successful runs (s of arena time); the errors are each run's worst part at the end (last
waypoint), over all runs; ``median_cpu_s`` is what one run costs.
``push-demo`` is the single-part push of ``kbarena demo`` (deploy/configs/demo.toml)
with the hand-coded pusher. Runs go to ``--workers`` processes.
"""
from __future__ import annotations

import dataclasses
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

DEFAULT_PLANS = ("four-squares", "c-and-t", "l-and-l")
CONFIG = Path(__file__).resolve().parent.parent / "configs" / "demo.toml"


def add_arguments(parser) -> None:
    parser.add_argument("--seeds", type=int, default=20, help="seeds per plan, model and pusher (FIRST .. FIRST+N-1)")
    parser.add_argument("--first-seed", type=int, default=0,
                        help="first seed, so that a long benchmark can be run in pieces")
    parser.add_argument("--plans", default=",".join(DEFAULT_PLANS),
                        help="comma-separated plan files or shipped plan names; 'none' for only the push demo")
    parser.add_argument("--models", default="direct,phototaxis", help="comma-separated robot models")
    parser.add_argument("--pushers", default="hand,learned", help="comma-separated pushers (hand, learned)")
    parser.add_argument("--state", choices=("tracker", "truth"), default="tracker",
                        help="what the controller acts on (the tracker costs a render and a detection per step)")
    parser.add_argument("--no-demo", action="store_true", help="skip the single-part push demo")
    parser.add_argument("--workers", type=int, default=2, help="worker processes")


def _one(job):
    kind, target, model, pusher, seed, state = job
    from arena.config import load_config

    base = load_config(CONFIG)
    cpu0 = time.process_time()
    with tempfile.TemporaryDirectory() as tmp:
        if kind == "demo":
            from deploy.demo import DemoOptions, run_demo

            cfg = dataclasses.replace(base, robots=dataclasses.replace(base.robots, model=model))
            r = run_demo(cfg, DemoOptions(out_dir=Path(tmp), seed=seed, video=False, quiet=True, state=state))
            return (job, r["success"], r["time_to_goal_s"], r["final_position_error_mm"],
                    abs(r["final_heading_error_deg"]), time.process_time() - cpu0)
        from controller.plan import load_plan
        from deploy.assemble import AssembleOptions, run_assembly
        from deploy.commands.assemble import resolve_plan

        plan = load_plan(resolve_plan(target), base.table)
        r = run_assembly(base, plan, AssembleOptions(out_dir=Path(tmp), seed=seed, model=model, pusher=pusher,
                                                     state=state, video=False, quiet=True, trace=False))
        return (job, r["success"], r["time_s"], r["max_position_error_mm"], r["max_heading_error_deg"],
                time.process_time() - cpu0)


def _summary(rows) -> dict:
    ok = [r for r in rows if r[1]]
    return {"success_rate": round(len(ok) / len(rows), 3),
            "median_time_s": round(float(np.median([r[2] for r in ok])), 1) if ok else None,
            "median_max_position_error_mm": round(float(np.median([r[3] for r in rows])), 1),
            "median_max_heading_error_deg": round(float(np.median([r[4] for r in rows])), 1),
            "runs": len(rows),
            "failed_seeds": [r[0][4] for r in rows if not r[1]],
            # CPU seconds of one run (the twin, the controller and, on tracker
            # state, rendering and detection), median over the runs.
            "median_cpu_s": round(float(np.median([r[5] for r in rows])), 1)}


def run(args) -> dict:
    models = [m for m in args.models.split(",") if m]
    pushers = [p for p in args.pushers.split(",") if p]
    plans = [] if args.plans == "none" else [p for p in args.plans.split(",") if p]
    jobs = []
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    if not args.no_demo:
        jobs += [("demo", "push-demo", m, "hand", s, args.state) for m in models for s in seeds]
    jobs += [("plan", p, m, h, s, args.state) for p in plans for m in models for h in pushers for s in seeds]
    results = []
    with ProcessPoolExecutor(max_workers=max(1, args.workers)) as pool:
        for i, res in enumerate(pool.map(_one, jobs), 1):
            results.append(res)
            job = res[0]
            took = f"{res[2]:.0f} s" if res[1] else "not done"
            print(f"bench assembly: {i}/{len(jobs)} {job[1]} {job[2]} {job[3]} seed {job[4]}: "
                  f"{'ok' if res[1] else 'FAILED'} ({took}, worst part {res[3]:.1f} mm {res[4]:.1f} deg, "
                  f"{res[5]:.0f} CPU-s)", file=sys.stderr, flush=True)
    out: dict = {}
    for key in dict.fromkeys((r[0][1], r[0][2], r[0][3]) for r in results):
        rows = [r for r in results if (r[0][1], r[0][2], r[0][3]) == key]
        out.setdefault(key[0], {}).setdefault(key[1], {})[key[2]] = _summary(rows)
    out["settings"] = {"seeds": args.seeds, "first_seed": args.first_seed, "state": args.state, "robots_config": str(CONFIG.name),
                       "workers": args.workers}
    return out
