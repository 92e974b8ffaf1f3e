"""``kbarena``: one entry point; subcommands live in deploy/commands/*.py and
benchmarks in deploy/bench/*.py, each found by name so that adding one needs no
edit here."""
from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import sys

from arena.errors import ArenaError

from . import bench as _bench_pkg
from . import commands as _commands_pkg


def _modules(pkg):
    for info in sorted(pkgutil.iter_modules(pkg.__path__), key=lambda i: i.name):
        if not info.name.startswith("_"):
            yield info.name, importlib.import_module(f"{pkg.__name__}.{info.name}")


def _run_bench(args) -> int:
    result = args.bench_run(args)
    json.dump(result, sys.stdout, separators=(", ", ": "))
    sys.stdout.write("\n")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="kbarena",
        description="Kilobot arena: track a swarm, steer it with light, assemble parts; on the table or in the twin.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for _, mod in _modules(_commands_pkg):
        mod.register(sub)
    bench = sub.add_parser("bench", help="measure a figure; prints one JSON object",
                           description="Benchmarks print one JSON object on stdout; progress goes to stderr.")
    bsub = bench.add_subparsers(dest="bench", metavar="BENCH")
    bsub.required = True
    for name, mod in _modules(_bench_pkg):
        doc = (mod.__doc__ or name).strip().splitlines()[0]
        bp = bsub.add_parser(name, help=doc, description=mod.__doc__)
        mod.add_arguments(bp)
        bp.set_defaults(func=_run_bench, bench_run=mod.run)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ArenaError as e:
        print(f"kbarena: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("kbarena: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
