"""`etasmc-sitl sweep STUDY.toml`: a Monte Carlo study (numerical or SITL), on Dask; then its report."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep", help="run a Monte Carlo study (many scenarios, batched, on Dask) into a parquet dataset",
        description="Draw the study's scenarios (per-scenario seeds), run them in chunks of batched numerics on "
                    "a Dask LocalCluster (default) or a remote scheduler, and write one parquet part per chunk "
                    "into OUT/rows. A rerun with the same --out resumes, skipping finished chunks. "
                    "See docs/sweep.md.")
    p.add_argument("study", type=Path, help="study TOML (e.g. missions/study_robustness.toml; "
                   "mode = \"sitl\": one SITL flight per scenario, e.g. missions/study_sitl.toml)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="a running `dask scheduler` (its workers must import etasmc_sitl); default: a LocalCluster")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster worker processes, one thread each (default: one per core; a SITL study: "
                        "one per two cores, each flight runs a simulator)")
    p.add_argument("--in-process", action="store_true", help="no Dask: run every chunk in this process")
    p.add_argument("--out", type=Path, default=None,
                   help="run folder (default: runs/sweep-<study name>; an earlier run's folder resumes)")
    p.add_argument("--max-chunks", type=int, default=None, metavar="K",
                   help="compute at most K missing chunks, then stop (a rerun continues)")
    p.add_argument("--report", action="store_true",
                   help="when complete, write the analysis (analysis.sweep_report) into OUT/report")
    p.add_argument("--retry-failed", action="store_true",
                   help="SITL studies: also fly again the scenarios whose flights did not complete")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    # imported here, not at the top: `etasmc-sitl --help` imports every subcommand's module
    from analysis.sweep_report import completed_flights, write_report
    from etasmc_sitl.runlog.sweep import FLIGHTS, default_run_dir, read_rows
    from etasmc_sitl.sweep.runner import run_sweep
    from etasmc_sitl.sweep.study import load_study

    study, raw = load_study(args.study)
    out = args.out or default_run_dir(study.name)
    outcome = run_sweep(study, raw, out, scheduler=args.scheduler, workers=args.workers,
                        in_process=args.in_process, max_chunks=args.max_chunks,
                        progress=False if args.no_progress else None, retry_failed=args.retry_failed)
    rate = f", {outcome.scenarios_per_s:.1f} scenarios/s" if outcome.scenarios_computed else ""
    print(f"sweep {study.name}: {len(outcome.computed)} chunks computed ({outcome.where}), "
          f"{len(outcome.skipped)} already written, {len(outcome.remaining)} left; "
          f"{outcome.scenarios_computed} scenarios in {outcome.wall_s:.1f} s{rate}")
    print(f"rows: {out / 'rows'}  (pandas.read_parquet)")
    if not outcome.complete:
        print(f"incomplete: rerun with --out {out} to compute the remaining {len(outcome.remaining)} chunks")
        return 0
    if study.mode == "sitl":
        print(f"flights: {out / FLIGHTS}  ({completed_flights(read_rows(out))} completed of "
              f"{study.scenarios * len(study.algorithms)})")
    if args.report:
        print(f"report: {write_report(out, out / 'report')}")
    else:
        print(f"report: python -m analysis.sweep_report {out}")
    return 0
