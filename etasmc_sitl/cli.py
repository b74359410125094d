"""`etasmc-sitl`: the command line. Each subcommand lives in its own module with `register(subparsers)`.

Only this module configures logging handlers. Subcommand modules are imported lazily so that, say,
`etasmc-sitl table1` does not import JSBSim or MAVSDK.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from etasmc_sitl.errors import EtasmcError

# subcommand -> module defining `register(subparsers)`; each registered parser sets `func(args) -> int`.
SUBCOMMANDS = {
    "table1": "etasmc_sitl.numerics.cli",
    "sim": "etasmc_sitl.sim.cli",
    "fly": "etasmc_sitl.fleet.cli",
    "compare": "analysis.cli",
    "sweep": "etasmc_sitl.sweep.cli",
}


def build_parser(argv: list[str]) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="etasmc-sitl", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging (-vv for debug)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    wanted = next((a for a in argv if a in SUBCOMMANDS), None)
    for name, module_name in SUBCOMMANDS.items():
        if wanted is not None and name != wanted:
            sub.add_parser(name, help=f"(see `etasmc-sitl {name} --help`)")
            continue
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name and module_name.startswith(exc.name):
                sub.add_parser(name, help="(not available in this build)")
                continue
            raise
        module.register(sub)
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
        return int(func(args) or 0)
    except EtasmcError as exc:
        print(f"etasmc-sitl {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"etasmc-sitl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
