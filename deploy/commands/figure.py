"""``kbarena figure``: the figures under docs/ that are made from data."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub):
    fmt = argparse.ArgumentDefaultsHelpFormatter
    p = sub.add_parser("figure", help="make a figure for docs/", formatter_class=fmt,
                       description="Makes a figure from the project's own code and data.")
    group = p.add_subparsers(dest="figure", metavar="FIGURE")
    group.required = True
    r = group.add_parser("real-vs-twin", formatter_class=fmt,
                         help="real Kilobot crops beside twin crops at the same radius in pixels",
                         description="Crops of labelled robots in the real images beside robots the twin's "
                                     "camera renders at the same radius in pixels (default look, the board's "
                                     "grey level matched, JPEG-compressed).")
    r.add_argument("--dir", type=Path, default=None,
                   help="folder of real images (NAME.png + NAME.csv); default: <repo>/../shared/reference/real")
    r.add_argument("--out", type=Path, default=Path("docs/real_vs_twin.png"), help="PNG to write")
    r.add_argument("--seed", type=int, default=1, help="twin renderer seed")
    r.set_defaults(func=_real_vs_twin)


def _real_vs_twin(args) -> int:
    import sys

    from arena.errors import ConfigError
    from deploy.bench.real import real_dir
    from deploy.real_vs_twin import write_figure
    folder = real_dir(args.dir)
    if folder is None or not folder.is_dir():
        raise ConfigError(str(folder) if folder else "shared/reference/real", None,
                          "no folder of real images (give --dir or set KBARENA_REAL_DIR)")
    path = write_figure(args.out, folder, args.seed)
    print(f"figure real-vs-twin: wrote {path}", file=sys.stderr)
    return 0
