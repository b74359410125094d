"""Report of a Monte Carlo sweep (`etasmc-sitl sweep`), from its run folder (read through
`etasmc_sitl.runlog.sweep` only): a numerical sweep's (`analysis.sweep_numerical`: distributions, head-to-head
shares, parameter effects) or a SITL sweep's (`analysis.sweep_sitl`: a table per cell of the varied parameters,
and for a fan study `analysis.fan_study`'s medians, onsets and verdict).

    python -m analysis.sweep_report RUN_DIR [--out DIR]      (default DIR: RUN_DIR/report)
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from analysis.sweep_numerical import write_numerical_report
from analysis.sweep_sitl import completed_flights, write_sitl_report
from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.runlog.sweep import read_manifest, read_rows

__all__ = ["write_report", "completed_flights", "main"]


def write_report(run_dir: str | Path, out: str | Path | None = None, *, plots: bool = True) -> Path:
    """Read a sweep run folder and write its report into `out` (default RUN_DIR/report): a numerical sweep's
    CSVs, PNGs and report.md, or a SITL sweep's summary.csv and report.md. Returns report.md."""
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report"
    manifest = read_manifest(run_dir)
    rows = read_rows(run_dir)
    if manifest["mode"] == "sitl":
        return write_sitl_report(rows, manifest, out, plots=plots, run_dir=run_dir)
    study_text = (run_dir / "study.toml").read_text() if (run_dir / "study.toml").exists() else ""
    return write_numerical_report(rows, manifest, out, plots=plots, study_text=study_text)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m analysis.sweep_report", description=__doc__.split("\n\n")[0])
    parser.add_argument("run_dir", type=Path, help="a sweep's run folder (the --out of etasmc-sitl sweep)")
    parser.add_argument("--out", type=Path, default=None, help="report folder (default: RUN_DIR/report)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        path = write_report(args.run_dir, args.out, plots=not args.no_plots)
    except EtasmcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(path.read_text())
    print(f"written: {path.parent}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
