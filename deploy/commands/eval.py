"""``kbarena eval``: evaluate learned movement policies in the twin.

``eval swarm-size``: a policy learned with one swarm size run (mean action)
with others: average reward per step per size (the paper's Fig. 3), PNG + CSV.
``eval push``: push the square +x by a distance from the same start states
with the policy (and with ``--baseline`` the hand-coded controller), for each
robot model: distance per minute and success rate, JSON + CSV.
``eval demo``: the twin demo (``kbarena demo``) on many seeds: success rate.
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from arena.errors import ConfigError


def register(subparsers):
    p = subparsers.add_parser("eval", help="evaluate learned policies in the twin", description=__doc__)
    sub = p.add_subparsers(dest="eval", metavar="EVAL")
    sub.required = True

    s = sub.add_parser("swarm-size", help="reward per step for other swarm sizes (paper Fig. 3)",
                       description="Run a policy with several swarm sizes (mean action); PNG and CSV.")
    s.add_argument("--policy", required=True, help="policy file (.npz) written by `kbarena train`")
    s.add_argument("--sizes", default="5,10,15,25,50,75,100,150,200",
                   help="comma-separated swarm sizes (default: the paper's 5..200)")
    s.add_argument("--episodes", type=int, default=100, help="episodes per size (default 100)")
    s.add_argument("--steps", type=int, default=50, help="steps per episode (default 50)")
    s.add_argument("--init", choices=("mixed", "light_circle", "ring"), default="mixed",
                   help="initial-state heuristic (default mixed: ring or light circle, 50/50)")
    s.add_argument("--light-radius", type=float, default=0.165,
                   help="radius of the light circle around the part, m (default 0.165)")
    s.add_argument("--model", choices=("direct", "phototaxis"), default="direct", help="robot model (direct)")
    s.add_argument("--sample", action="store_true",
                   help="sample actions with the policy's exploration noise (default: mean action, as the paper)")
    s.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    s.add_argument("--scheduler", default="", help="dask.distributed scheduler address for the episodes")
    s.add_argument("--seed", type=int, default=0, help="seed of the start states (0)")
    s.add_argument("--out", default="swarm_size.png", help="PNG to write (CSV next to it)")
    s.add_argument("--quiet", action="store_true", help="no progress on stderr")
    s.set_defaults(func=run_swarm_size)

    q = sub.add_parser("push", help="push the square +x: policy against the baseline, both robot models",
                       description="Push the square +x from the same start states; JSON + CSV.")
    q.add_argument("--policy", action="append", required=True,
                   help="policy file (.npz); repeat to give several w (the nearest w is used)")
    q.add_argument("--baseline", action="store_true", help="also run the hand-coded baseline controller")
    q.add_argument("--sample", action="store_true",
                   help="also run the policy with its exploration noise (default: mean action only)")
    q.add_argument("--seeds", type=int, default=20, help="start states (seeds F..F+N-1, default 20)")
    q.add_argument("--first-seed", type=int, default=0,
                   help="first seed F (default 0; another F repeats the measurement on fresh start states)")
    q.add_argument("--models", default="direct,phototaxis", help="robot models, comma-separated")
    q.add_argument("--distance", type=float, default=0.3, help="push distance along +x, m (0.3; 0 with --rotate)")
    q.add_argument("--rotate", type=float, default=0.0,
                   help="goal heading, degrees counter-clockwise (default 0: any heading is accepted)")
    q.add_argument("--angle-tolerance", type=float, default=10.0,
                   help="heading tolerance with --rotate, degrees (10)")
    q.add_argument("--shape", choices=("square", "rect", "L", "T", "C"), default="square", help="part to push (square)")
    q.add_argument("--tolerance", type=float, default=0.03, help="success radius around the goal, m (0.03)")
    q.add_argument("--time-limit", type=float, default=600.0, help="twin seconds per episode (600)")
    q.add_argument("--robots", type=int, default=15, help="swarm size (15)")
    q.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    q.add_argument("--out", default="push_eval.json", help="JSON to write (per-episode CSV next to it)")
    q.add_argument("--quiet", action="store_true", help="no progress on stderr")
    q.set_defaults(func=run_push)

    d = sub.add_parser("demo", help="the twin demo on many seeds: success rate of a controller",
                       description="Run `kbarena demo` (no video, no recording) on seeds F..F+N-1 and report "
                                   "the success rate, time to goal and final errors; JSON on stdout and in --out.")
    d.add_argument("--config", default=None, help="arena config (default: deploy/configs/demo.toml)")
    d.add_argument("--controller", choices=("baseline", "policy"), default="policy",
                   help="the shipped learned movement policies (default) or the hand-coded baseline")
    d.add_argument("--state", choices=("truth", "tracker"), default="truth",
                   help="what the controller acts on (default truth; tracker renders every frame, much slower)")
    d.add_argument("--seeds", type=int, default=20, help="seeds F..F+N-1 (default 20)")
    d.add_argument("--first-seed", type=int, default=0, help="first seed F (default 0)")
    d.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    d.add_argument("--out", default="demo_eval.json", help="JSON to write")
    d.add_argument("--quiet", action="store_true", help="no progress on stderr")
    d.set_defaults(func=run_demo_eval)


def _sizes(text: str) -> list[int]:
    try:
        sizes = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise ConfigError(None, "--sizes", f"must be comma-separated whole numbers, got {text!r}") from None
    if not sizes or min(sizes) < 1:
        raise ConfigError(None, "--sizes", f"must be whole numbers >= 1, got {text!r}")
    return sizes


def _positive(name: str, value, minimum=1):
    if value < minimum:
        raise ConfigError(None, name, f"must be >= {minimum}, got {value}")


def run_swarm_size(args) -> int:
    from controller.policy import load_policy
    from deploy.evaluation import plot_swarm_size, swarm_size_eval, write_rows_csv

    sizes = _sizes(args.sizes)
    for name in ("episodes", "steps", "workers"):
        _positive(f"--{name}", getattr(args, name))
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise ConfigError(None, "--out", f"must be a .png file, got {args.out!r}")
    policy = load_policy(args.policy)
    rows = swarm_size_eval(policy, sizes, episodes=args.episodes, steps=args.steps, seed=args.seed,
                           workers=args.workers, init=args.init, light_radius=args.light_radius,
                           model=args.model, progress=not args.quiet, scheduler=args.scheduler or None,
                           sample=args.sample)
    n_train = policy.metadata.get("n_robots")
    how = "sampled actions" if args.sample else "mean action"
    plot_swarm_size(rows, out, f"w = {policy.w:g}, learned with {n_train} robots ({args.model}, {how})")
    csv_path = write_rows_csv(out.with_suffix(".csv"), rows)
    print(f"wrote {out} and {csv_path}", file=sys.stderr)
    return 0


def run_push(args) -> int:
    from controller.policy import load_policy
    from deploy.evaluation import PushTask, push_eval, summarise_push, write_rows_csv

    models = [m.strip() for m in args.models.split(",") if m.strip()]
    bad = [m for m in models if m not in ("direct", "phototaxis")]
    if bad or not models:
        raise ConfigError(None, "--models", f"must be direct and/or phototaxis, got {args.models!r}")
    _positive("--seeds", args.seeds)
    _positive("--first-seed", args.first_seed, minimum=0)
    _positive("--workers", args.workers)
    _positive("--robots", args.robots)
    if not (0.0 if args.rotate else 0.01) <= args.distance <= 1.0:
        raise ConfigError(None, "--distance", f"must be within 0.01..1 m (0..1 with --rotate), got {args.distance}")
    if not -180.0 <= args.rotate <= 180.0:
        raise ConfigError(None, "--rotate", f"must be within -180..180 degrees, got {args.rotate}")
    if not 0.0 < args.angle_tolerance <= 180.0:
        raise ConfigError(None, "--angle-tolerance", f"must be within 0..180 degrees, got {args.angle_tolerance}")
    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise ConfigError(None, "--out", f"must be a .json file, got {args.out!r}")
    metas = {p: load_policy(p).metadata for p in args.policy}  # reject bad files before any work
    task = PushTask(distance=args.distance, tolerance=args.tolerance, time_limit=args.time_limit,
                    robots=args.robots, theta_deg=args.rotate, shape=args.shape,
                    angle_tolerance_deg=args.angle_tolerance if args.rotate else 180.0)
    rows = push_eval(args.policy, baseline=args.baseline, seeds=args.seeds, models=tuple(models), task=task,
                     workers=args.workers, first_seed=args.first_seed, progress=not args.quiet,
                     sample=args.sample)
    summary = summarise_push(rows)
    report = {"task": task.__dict__, "policies": {p: {"w": m.get("w"), "iterations": m.get("iterations"),
                                                      "robot_model": m.get("robot_model")}
                                                  for p, m in metas.items()},
              "summary": summary}
    from arena.atomic import atomic_write

    atomic_write(out, json.dumps(report, indent=2))
    write_rows_csv(out.with_suffix(".csv"), rows)
    json.dump(summary, sys.stdout, indent=2)
    sys.stdout.write("\n")
    print(f"wrote {out} and {out.with_suffix('.csv')}", file=sys.stderr)
    return 0


def _demo_episode(config: str, controller: str, state: str, seed: int) -> dict:
    import tempfile

    from arena.config import load_config
    from deploy.demo import DemoOptions, run_demo

    cfg = load_config(config)
    with tempfile.TemporaryDirectory() as tmp:
        r = run_demo(cfg, DemoOptions(out_dir=Path(tmp), seed=seed, video=False, record=False, quiet=True,
                                      state=state, controller=controller))
    return {k: r[k] for k in ("seed", "success", "time_to_goal_s", "sim_time_s", "final_position_error_mm",
                              "final_heading_error_deg")}


def run_demo_eval(args) -> int:
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    import numpy as np
    from tqdm import tqdm

    from arena.config import load_config
    from arena.atomic import atomic_write
    from deploy.commands.demo import DEFAULT_CONFIG

    _positive("--seeds", args.seeds)
    _positive("--first-seed", args.first_seed, minimum=0)
    _positive("--workers", args.workers)
    out = Path(args.out)
    if out.suffix.lower() != ".json":
        raise ConfigError(None, "--out", f"must be a .json file, got {args.out!r}")
    config = str(args.config or DEFAULT_CONFIG)
    cfg = load_config(config)  # a bad config fails here, before any work
    jobs = [(config, args.controller, args.state, s) for s in range(args.first_seed, args.first_seed + args.seeds)]
    rows = []
    bar = tqdm(total=len(jobs), desc="demo runs", unit="run", file=sys.stderr, disable=args.quiet)
    try:
        if args.workers <= 1:
            for j in jobs:
                rows.append(_demo_episode(*j))
                bar.update(1)
        else:
            with ProcessPoolExecutor(max_workers=args.workers, mp_context=mp.get_context("forkserver")) as pool:
                for fut in as_completed([pool.submit(_demo_episode, *j) for j in jobs]):
                    rows.append(fut.result())
                    bar.update(1)
    finally:
        bar.close()
    rows.sort(key=lambda r: r["seed"])
    done = [r["time_to_goal_s"] for r in rows if r["success"]]
    summary = {"controller": args.controller, "state": args.state, "robot_model": cfg.robots.model,
               "seeds": len(rows), "successes": len(done), "success_rate": round(len(done) / len(rows), 3),
               "median_time_to_goal_s": round(float(np.median(done)), 1) if done else None,
               "time_limit_s": cfg.goal.time_limit,
               "failed": [{"seed": r["seed"], "position_error_mm": r["final_position_error_mm"],
                           "heading_error_deg": r["final_heading_error_deg"]} for r in rows if not r["success"]]}
    atomic_write(out, json.dumps({"config": config, "summary": summary, "runs": rows}, indent=2))
    json.dump(summary, sys.stdout, indent=2)
    sys.stdout.write("\n")
    print(f"wrote {out}", file=sys.stderr)
    return 0
