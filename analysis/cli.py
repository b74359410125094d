"""`etasmc-sitl compare RUN_DIR...`: compare flight runs against Algorithm 37, or report a run of one law alone.

`etasmc-sitl compare RUN_DIR... [--out DIR] [--no-figures] [--format png|svg|pdf]`; the first line above is the
command's description in `--help`."""

from __future__ import annotations

import argparse
from pathlib import Path

FORMATS = ("png", "svg", "pdf")   # analysis.plotting.FORMATS (not imported here: `--help` imports no numpy)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("compare", help="compare flight runs (proposed vs Alg 37), or report a single law's "
                       "flight: table, report, figures", description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR", help="run folders written by `etasmc-sitl fly`")
    p.add_argument("--out", type=Path, default=None, help="output folder (default: <first run>/compare)")
    p.add_argument("--no-figures", action="store_true")
    p.add_argument("--format", choices=FORMATS, default="png", dest="fmt",
                   help="file format of the figures (default png, 150 dpi)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from analysis.compare import BASELINE, comparison, verdicts, write_report
    from etasmc_sitl.errors import ConfigError

    for r in args.runs:
        if not r.is_dir():
            raise ConfigError(f"{r}: {'a file' if r.exists() else 'no such folder'}; expected the run folder "
                              "(--out) of `etasmc-sitl fly`")
    out = args.out or (args.runs[0] / "compare")
    path = write_report(args.runs, out, figures=not args.no_figures, fmt=args.fmt)
    df = comparison(args.runs)
    cols = ["run", "mission", "algorithm", "follower", "events", "setpoint_messages", "mean_consensus_error_m",
            "max_consensus_error_m", "fan_zone_mean_error_m"]
    if df[f"error_vs_{BASELINE}"].notna().any():       # some run flew both laws
        cols.append(f"error_vs_{BASELINE}")
    print(df[cols].to_string(index=False, float_format=lambda v: f"{v:.4f}", na_rep=""))
    v = verdicts(df)
    if not v.empty:
        print()
        print(v.to_string(index=False, float_format=lambda x: f"{x:.4f}"))
    print(f"report: {path}")
    return 0


def print_report(write) -> int:
    """The end of a report module's `main`: `write()` (returns the report's path) and print the report, or on bad
    input the one-line error and exit code 2 (nothing half-written is printed)."""
    import sys

    from etasmc_sitl.errors import EtasmcError

    try:
        path = write()
    except EtasmcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(path.read_text())
    return 0
