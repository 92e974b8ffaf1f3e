"""``kbarena train --config train.toml``: learn an object-movement policy with AC-REPS.

Writes the policy file (npz + JSON metadata) and, next to it, the learning
curve as CSV and PNG (``<stem>_curve.csv``, ``<stem>_curve.png``). All three
are rewritten after every iteration, so a run that is stopped leaves the
latest policy, marked incomplete in its metadata. The same config and seed
give the same policy. Progress goes to stderr.
"""
from __future__ import annotations

import csv
import io
import sys
import time
from pathlib import Path

from arena.atomic import atomic_open, atomic_write
from arena.errors import ConfigError


def register(subparsers):
    p = subparsers.add_parser("train", help="learn an object-movement policy (AC-REPS) in the twin",
                              description=__doc__)
    p.add_argument("--config", required=True, help="training config (TOML): [run] [env] [task] [acreps] [gp] ...")
    p.add_argument("--output", default=None, help="policy file to write (default: run.output of the config)")
    p.add_argument("--workers", type=int, default=None, help="rollout worker processes (default: run.workers)")
    p.add_argument("--scheduler", default=None,
                   help="dask.distributed scheduler address (tcp://host:8786) to run rollouts on")
    p.add_argument("--seed", type=int, default=None, help="seed of every random draw (default: run.seed)")
    p.add_argument("--iterations", type=int, default=None, help="AC-REPS iterations (default: run.iterations)")
    p.add_argument("--episodes", type=int, default=None, help="episodes per iteration (default: run.episodes)")
    p.add_argument("--steps", type=int, default=None, help="steps per episode (default: run.steps)")
    p.add_argument("--force", action="store_true",
                   help="allow writing over a shipped policy in deploy/policies/")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.set_defaults(func=run)


def curve_paths(policy_path: Path) -> tuple[Path, Path]:
    stem = policy_path.with_suffix("")
    return Path(f"{stem}_curve.csv"), Path(f"{stem}_curve.png")


def write_curve_csv(path: Path, history: list[dict]) -> None:
    fields = ["iteration", "mean_reward", "mean_return", "pool_size", "kl", "eta", "reps_accepted",
              "rollout_s", "learn_s", "light_radius", "ess", "median_step", "median_std"]
    buf = io.StringIO(newline="")
    w = csv.DictWriter(buf, fieldnames=fields, extrasaction="ignore")
    w.writeheader()
    for h in history:
        w.writerow(h)
    atomic_write(path, buf.getvalue())


def write_curve_png(path: Path, history: list[dict], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    it = [h["iteration"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.8), dpi=110)
    ax.plot(it, [h["mean_reward"] for h in history], "o-", color="tab:blue")
    ax.set_xlabel("AC-REPS iteration")
    ax.set_ylabel("average reward per step")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_open(path) as fh:
        fig.savefig(fh, format="png")
    plt.close(fig)


SHIPPED_DIR = Path(__file__).resolve().parents[1] / "policies"


def _is_shipped(path: Path) -> bool:
    try:
        return path.resolve().parent == SHIPPED_DIR.resolve()
    except OSError:
        return False


def _overrides(args) -> dict:
    run = {}
    for name in ("workers", "iterations", "episodes", "steps", "seed"):
        v = getattr(args, name)
        if v is None:
            continue
        if v < (0 if name == "seed" else 1):
            raise ConfigError(None, f"--{name}", f"must be >= {0 if name == 'seed' else 1}, got {v}")
        run[name] = v
    if args.scheduler is not None:
        run["scheduler"] = args.scheduler
    if args.output is not None:
        run["output"] = args.output
    return run


def run(args) -> int:
    from controller.acreps import env_factory_for, train
    from controller.policy import save_policy
    from controller.rollout import RolloutRunner
    from controller.train_config import load_train_config

    cfg = load_train_config(args.config)
    cfg = cfg.replace(run=_overrides(args))
    out = Path(cfg.run.output)
    if out.suffix != ".npz":
        raise ConfigError(cfg.file, "run.output", f"policy file must end in .npz, got {str(out)!r}")
    if out.parent.name == "runs" or out.parent == Path("runs"):
        out.parent.mkdir(parents=True, exist_ok=True)
    if not out.parent.exists():
        raise ConfigError(cfg.file, "run.output", f"folder {out.parent} does not exist")
    if out.exists() and _is_shipped(out) and not args.force:
        raise ConfigError(cfg.file, "run.output",
                          f"{out} is a shipped policy; write into runs/ or pass --force to replace it")
    try:
        factory = env_factory_for(cfg)
        factory.make()  # fail now, with a clear message, rather than in a worker
    except (ValueError, TypeError) as e:
        raise ConfigError(cfg.file, "env", str(e)) from None
    csv_path, png_path = curve_paths(out)
    history: list[dict] = []
    t0 = time.perf_counter()
    title = f"{cfg.task.part}, w = {cfg.task.w:g}, {cfg.task.n_robots} robots"

    def checkpoint(stats, policy):
        history.append(stats.to_dict())
        policy.metadata.update({
            "iterations_planned": cfg.run.iterations, "complete": stats.iteration == cfg.run.iterations,
            "history": history, "train_seconds": round(time.perf_counter() - t0, 2),
            "trained_by": "kbarena train", "config_file": cfg.file,
            "robot_model": cfg.env.kwargs.get("model", "direct"),
        })
        save_policy(out, policy)
        write_curve_csv(csv_path, history)
        write_curve_png(png_path, history, title)

    try:
        runner = RolloutRunner(factory, workers=cfg.run.workers, scheduler=cfg.run.scheduler or None,
                               progress=not args.quiet, episodes_per_chunk=cfg.run.episodes_per_chunk)
    except (OSError, TimeoutError) as e:
        raise ConfigError(cfg.file, "run.scheduler",
                          f"cannot reach the dask scheduler {cfg.run.scheduler!r}: {e}") from None
    with runner:
        res = train(cfg, factory, runner=runner, progress=not args.quiet, callback=checkpoint)
    if not args.quiet:
        print(f"trained {len(res.history)} iterations in {res.seconds:.0f} s; "
              f"reward/step {res.history[0].mean_reward:.4f} -> {res.history[-1].mean_reward:.4f}", file=sys.stderr)
        print(f"wrote {out}, {csv_path}, {png_path}", file=sys.stderr)
    return 0
