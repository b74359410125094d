"""`etasmc-sitl table1` (the paper's numerical study and its Table 1) and `etasmc-sitl sensitivity` (how Table 1's
orderings move with the choices the paper leaves open).

The command layer: it runs the study (`numerics`), writes the run folder (`runlog`) and asks `analysis`
for the figures and the printed table or report.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import traceback
from pathlib import Path

from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.engine import ENGINES
from etasmc_sitl.numerics.scenario import NUMERICAL_OBSERVERS
from etasmc_sitl.resources import default_scenario

log = logging.getLogger(__name__)


def register_table1(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("table1", help="run the numerical study (proposed, alg37, alg27) and print Table 1",
                       description="Run the paper's numerical study on a scenario file and write Table 1, the "
                                   "time series, the figures and the resolved configuration into a run folder.")
    p.add_argument("--scenario", type=Path, default=None,
                   help="scenario TOML (default: missions/numerical_study.toml)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: a new folder under runs/)")
    p.add_argument("--engine", choices=ENGINES, default="numba",
                   help="numba (compiled, default) or numpy (the pure law functions stepped from Python)")
    p.add_argument("--algorithms", default=",".join(ALGORITHMS),
                   help=f"comma-separated subset of {','.join(ALGORITHMS)}")
    p.add_argument("--observer", choices=(*NUMERICAL_OBSERVERS, "all"), default=None,
                   help="the proposed law's disturbance observer: paper (as printed), off, floor (gains from "
                        "max(G, G_floor)), or all three in turn (a sub-folder each); default: the scenario's")
    p.add_argument("--format", choices=("png", "svg", "pdf"), default="png", dest="fmt",
                   help="file format of the figures (150 dpi)")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.set_defaults(func=run_table1)


def register_sensitivity(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sensitivity", help="the sensitivity study of the numerical study (report and figures)",
                       description="Run the numerical study's sensitivity study (beta x tau, Alg 37 against its "
                                   "disturbance bound and design factors, events against error, sign() "
                                   "chattering), write its tables, figures and report.md into a run folder.")
    p.add_argument("--scenario", type=Path, default=None,
                   help="scenario TOML (default: missions/numerical_study.toml)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: a new folder under runs/)")
    p.add_argument("--grid", choices=("full", "quick"), default="full",
                   help="full (the study, ~300 runs) or quick (a few runs per part, for a smoke test)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNGs")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run_sensitivity)


def run_table1(args: argparse.Namespace) -> int:
    import dataclasses

    from etasmc_sitl.numerics.scenario import load_scenario
    from etasmc_sitl.runlog.folders import default_out_dir

    scenario = load_scenario(args.scenario or default_scenario())
    algorithms = tuple(a.strip() for a in args.algorithms.split(",") if a.strip())
    out = args.out or default_out_dir("table1")
    if args.observer is None:
        _table1_once(scenario, algorithms, args, out)
        return 0
    variants = NUMERICAL_OBSERVERS if args.observer == "all" else (args.observer,)
    for k, observer in enumerate(variants):
        sc = dataclasses.replace(scenario, proposed=dataclasses.replace(scenario.proposed, observer=observer))
        if len(variants) > 1:
            print(("\n" if k else "") + f"== observer = {observer!r}")
        _table1_once(sc, algorithms, args, out / f"observer-{observer}" if len(variants) > 1 else out)
    return 0


def _table1_once(scenario, algorithms: tuple[str, ...], args: argparse.Namespace, out: Path) -> None:
    from analysis.paper_table1 import format_table1
    from etasmc_sitl.numerics.study import run_study

    result = run_study(scenario, engine=args.engine, algorithms=algorithms)
    write_study_run(result, out, plots=not args.no_plots, fmt=args.fmt)
    print(format_table1(result.table1_rows, scenario.n_followers == 5))
    print()
    p = scenario.proposed
    print(f"switching: {p.switching}" + (f" (beta = {p.beta:g})" if p.switching == "tanh" else ""),
          f"| Alg 37 designed for D = {scenario.alg37.disturbance_bound:.4g}: K1 = {scenario.alg37.K1:.4g}, "
          f"rho_b = {scenario.alg37.rho_b:.4g} | Theorem 1 omega = {result.theorem1_omega:.4g}")
    if result.zeno_rows:
        z = result.zeno_rows
        print(f"Theorem 2: smallest bound {min(r['inter_event_bound_s'] for r in z):.4g} s; gaps below their bound: "
              f"{sum(r['gaps_below_their_bound'] for r in z)}; smallest gap after 2 s: "
              f"{min(r['min_gap_samples_after_transient'] for r in z)} samples")
    if result.observer_rows:
        o = result.observer_rows
        mean = sum(r["mean_abs_d_minus_dh_m_s"] for r in o) / len(o)
        print(f"observer ({p.observer}" + (f", G_floor = {p.G_floor:g}" if p.observer == "floor" else "")
              + f"): after 2 s |d - dh| mean {mean:.3f}, max {max(r['max_abs_d_minus_dh_m_s'] for r in o):.3f} "
              f"against |d| mean {o[0]['mean_abs_d_m_s']:.3f}")
    late = {}
    for r in result.table1_rows:
        late.setdefault(r["algorithm"], []).append(r["mean_consensus_error_after_5s_m"])
    print("mean consensus error after 5 s: " + ", ".join(f"{a} {sum(v) / len(v):.4f} m" for a, v in late.items()))
    if result.alg37_design_rows:
        print(_alg37_designs_line(result))
    print(_broadcast_line(result))
    print(f"run folder: {out}")


def _broadcast_line(result) -> str:
    """Messages to the neighbours per algorithm (broadcast.csv has them per follower)."""
    comm = result.scenario.communication
    how = "continuous (every sample)" if not comm.event else (
        f"event, |xt_i - xb_i| > {comm.c0_m:g} + {comm.c1_m:g} exp(-{comm.alpha_1_s:g} t) m")
    parts = []
    for alg in dict.fromkeys(r["algorithm"] for r in result.broadcast_rows):
        rows = [r for r in result.broadcast_rows if r["algorithm"] == alg and r["heard"]]
        text = f"{alg} {sum(r['broadcasts'] for r in rows)}"
        gaps = [r["min_inter_broadcast_s"] for r in rows if r["min_inter_broadcast_s"] == r["min_inter_broadcast_s"]]
        bounds = [r["zeno_bound_s"] for r in rows if r["zeno_bound_s"] == r["zeno_bound_s"]]
        if comm.event and gaps:
            text += f" (smallest gap {min(gaps):.4g} s" + (f", Zeno bound {min(bounds):.4g} s)" if bounds else ")")
        parts.append(text)
    return f"broadcasts to neighbours, {how}: " + ", ".join(parts)


def _alg37_designs_line(result) -> str:
    """Alg 37 at its two design points, totals over the followers (alg37_designs.csv has them per follower)."""
    parts = []
    for design in dict.fromkeys(r["design"] for r in result.alg37_design_rows):
        rows = [r for r in result.alg37_design_rows if r["design"] == design]
        n = len(rows)
        parts.append(f"{design} = {rows[0]['alg37_D']:.4g} (K1 {rows[0]['alg37_K1']:.4g}, rho_b "
                     f"{rows[0]['alg37_rho_b']:.4g}): {sum(r['events'] for r in rows)} events, error "
                     f"{sum(r['mean_consensus_error_m'] for r in rows) / n:.4f} m (after 5 s "
                     f"{sum(r['mean_consensus_error_after_5s_m'] for r in rows) / n:.4f})")
    return "Alg 37 at " + "; at ".join(parts)


def write_study_run(result, out: Path, *, plots: bool = True, fmt: str = "png") -> None:
    """The study's run folder (`runlog.study`) and, with `plots`, its figures (`analysis.study_figures`).

    With figures the work is spread over the two cores: the parquet file and the tables (pandas' import
    included) are written by a forked child process (a thread would fight matplotlib for the GIL) while
    the figures are drawn here. If the child fails, its work is redone here: the files never depend on
    the fork having worked."""
    import numpy as np

    from etasmc_sitl.runlog import study as study_files
    from etasmc_sitl.runlog.records import write_timeseries

    study_files.write_config_and_summary(out, result.scenario.to_toml(), result.summary())
    delta = np.asarray(result.scenario.followers.delta, float)

    def files() -> None:
        write_timeseries(out / study_files.TIMESERIES, list(result.records.values()), delta)
        study_files.write_tables(out, result.table1_rows, result.zeno_rows, result.observer_rows,
                                 result.alg37_design_rows, result.broadcast_rows)

    if not plots:
        files()
        return
    from analysis.study_figures import study_figures

    writer = _fork_call(files)
    try:
        study_figures(result.records, delta, result.scenario, out, fmt=fmt)
    finally:
        if not _join(writer):
            log.warning("the process writing timeseries.parquet and the tables failed; writing them here")
            files()


def run_sensitivity(args: argparse.Namespace) -> int:
    from analysis.sensitivity import report, write_report
    from etasmc_sitl.numerics import sensitivity
    from etasmc_sitl.numerics.scenario import load_scenario
    from etasmc_sitl.runlog.folders import default_out_dir
    from etasmc_sitl.runlog.sensitivity import read_sensitivity_run, write_sensitivity_run

    scenario = load_scenario(args.scenario or default_scenario())
    grids = sensitivity.Grids() if args.grid == "full" else sensitivity.QUICK
    result = sensitivity.run_sensitivity(scenario, grids, progress=False if args.no_progress else None)
    out = args.out or default_out_dir("sensitivity")
    write_sensitivity_run(out, result.tables(), result.summary(), scenario.to_toml())
    write_report(out, plots=not args.no_plots)
    print(report(read_sensitivity_run(out)))
    print(f"\nrun folder: {out}")
    return 0


def _fork_call(fn) -> int | None:
    """Run fn() in a forked child (its exit code says whether it worked); None where fork is missing."""
    if not hasattr(os, "fork"):
        fn()
        return None
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            fn()
            code = 0
        except BaseException:
            traceback.print_exc()
            sys.stderr.flush()
        finally:
            os._exit(code)
    return pid


def _join(pid: int | None) -> bool:
    if pid is None:
        return True
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status) == 0
