"""`etasmc-sitl`: the command line. Each subcommand is registered by a function of its package's `cli.py`.

Only this module configures logging handlers. Subcommand modules are imported lazily so that, say,
`etasmc-sitl table1` does not import JSBSim or MAVSDK.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from pathlib import Path

from etasmc_sitl.errors import EtasmcError

# subcommand -> (module, function registering it on the subparsers); each registered parser sets
# `func(args) -> int`. Modules are imported only for the subcommand asked for.
SUBCOMMANDS = {
    "table1": ("etasmc_sitl.numerics.cli", "register_table1"),
    "sensitivity": ("etasmc_sitl.numerics.cli", "register_sensitivity"),
    "sim": ("etasmc_sitl.sim.cli", "register"),
    "fly": ("etasmc_sitl.fleet.cli", "register"),
    "follower": ("etasmc_sitl.fleet.cli", "register_follower"),
    "ulog": ("etasmc_sitl.runlog.cli", "register"),
    "compare": ("analysis.cli", "register"),
    "sweep": ("etasmc_sitl.sweep.cli", "register"),
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="etasmc-sitl", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = next((a for a in argv if a in SUBCOMMANDS), None)
    for name, (module_name, function) in SUBCOMMANDS.items():
        if wanted is not None and name != wanted:
            sub.add_parser(name, help=f"(see `etasmc-sitl {name} --help`)")
            continue
        module = importlib.import_module(module_name)
        getattr(module, function)(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    level = logging.WARNING - 10 * min(args.verbose, 2)
    logging.basicConfig(level=level, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    func = getattr(args, "func", None)
    if func is None:
        parser.error(f"command {args.command!r} is not available in this build")
    try:
        if isinstance(getattr(args, "out", None), Path):      # every command's --out is its run folder
            from etasmc_sitl.runlog.folders import check_out_dir

            check_out_dir(args.out)
        return int(func(args) or 0)
    except EtasmcError as exc:
        print(f"etasmc-sitl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"etasmc-sitl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
