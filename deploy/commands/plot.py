"""``kbarena plot value --policy square_w0.npz --policy square_w05.npz ...``: the
learned value around the part (the paper's Fig. 2), one panel per policy.

The light is placed at each node of a grid around the part (at the origin, 0
rad) and the swarm gathered in the light as in the initial-state heuristic;
the panel shows the REPS state value V (or, with ``--kind q``, the LSTD critic
at the policy's mean action) that the policy file stores. Writes a PNG and a
CSV of the grid values.
"""
from __future__ import annotations

import csv
import sys
from pathlib import Path

from arena.errors import ConfigError


def register(subparsers):
    p = subparsers.add_parser("plot", help="plot learned policies", description="Plots of learned policies.")
    sub = p.add_subparsers(dest="plot", metavar="PLOT")
    sub.required = True
    v = sub.add_parser("value", help="value function around the part for each policy (paper Fig. 2)",
                       description=__doc__)
    v.add_argument("--policy", action="append", required=True,
                   help="policy file (.npz) written by `kbarena train`; repeat for several panels")
    v.add_argument("--out", default="value.png", help="PNG to write (default value.png; CSV next to it)")
    v.add_argument("--extent", type=float, default=0.4, help="half-width of the grid around the part, m (0.4)")
    v.add_argument("--resolution", type=int, default=41, help="grid nodes per side (41)")
    v.add_argument("--robots", type=int, default=None, help="swarm size (default: the policy's training size)")
    v.add_argument("--kind", choices=("v", "q"), default="v",
                   help="v: the REPS state value (default); q: the LSTD critic at the mean action")
    v.add_argument("--seed", type=int, default=0, help="seed of the swarm placement (0)")
    v.set_defaults(func=run_value)


def run_value(args) -> int:
    from deploy.evaluation import load_policies, plot_values, value_grid

    if not 0.05 <= args.extent <= 2.0:
        raise ConfigError(None, "--extent", f"must be within 0.05..2 m, got {args.extent}")
    if not 3 <= args.resolution <= 201:
        raise ConfigError(None, "--resolution", f"must be within 3..201, got {args.resolution}")
    if args.robots is not None and args.robots < 1:
        raise ConfigError(None, "--robots", f"must be >= 1, got {args.robots}")
    out = Path(args.out)
    if out.suffix.lower() != ".png":
        raise ConfigError(None, "--out", f"must be a .png file, got {args.out!r}")
    grids = []
    for path, policy in load_policies(args.policy):
        if policy.value is None:
            raise ConfigError(path, "value_theta_v", "policy file stores no value function; retrain it")
        print(f"value grid for {path}", file=sys.stderr)
        grids.append(value_grid(policy, extent=args.extent, resolution=args.resolution, n_robots=args.robots,
                                kind=args.kind, seed=args.seed))
    plot_values(grids, out)
    csv_path = out.with_suffix(".csv")
    with open(csv_path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["policy", "w", "light_x", "light_y", "value"])
        for path, g in zip(args.policy, grids):
            for i, y in enumerate(g["y"]):
                for j, x in enumerate(g["x"]):
                    w.writerow([path, g["w"], f"{x:.4f}", f"{y:.4f}", f"{g['value'][i, j]:.6g}"])
    print(f"wrote {out} and {csv_path}", file=sys.stderr)
    return 0
