"""`etasmc-sitl table1`: the paper's numerical study and its Table 1."""

from __future__ import annotations

import argparse
import logging
from pathlib import Path

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd

from etasmc_sitl.numerics.engine import ALGORITHMS, ENGINES

log = logging.getLogger(__name__)
DEFAULT_SCENARIO = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("table1", help="run the numerical study (proposed, alg37, alg27) and print Table 1",
                       description="Run the paper's numerical study on a scenario file and write Table 1, the "
                                   "time series, the figures and the resolved configuration into a run folder.")
    p.add_argument("--scenario", type=Path, default=DEFAULT_SCENARIO,
                   help="scenario TOML (default: missions/numerical_study.toml)")
    p.add_argument("--out", type=Path, default=None, help="run folder (default: a new folder under runs/)")
    p.add_argument("--engine", choices=ENGINES, default="numba",
                   help="numba (compiled, default) or numpy (the pure law functions stepped from Python)")
    p.add_argument("--algorithms", default=",".join(ALGORITHMS),
                   help=f"comma-separated subset of {','.join(ALGORITHMS)}")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG figures")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from etasmc_sitl.numerics.scenario import load_scenario
    from etasmc_sitl.numerics.study import default_out_dir, run_study, side_by_side, write_run

    scenario = load_scenario(args.scenario)
    algorithms = tuple(a.strip() for a in args.algorithms.split(",") if a.strip())
    result = run_study(scenario, engine=args.engine, algorithms=algorithms)
    out = args.out or default_out_dir("table1")
    write_run(result, out, plots=not args.no_plots)
    print(format_table1(side_by_side(result.table1), scenario.n_followers == 5))
    print()
    print(f"switching: {scenario.proposed.switching}"
          + (f" (beta = {scenario.proposed.beta:g})" if scenario.proposed.switching == "tanh" else ""),
          f"| Alg 37 designed for D = {scenario.alg37.disturbance_bound:.4g}: K1 = {scenario.alg37.K1:.4g}, "
          f"rho_b = {scenario.alg37.rho_b:.4g} | Theorem 1 omega = {result.theorem1_omega:.4g}")
    if not result.zeno.empty:
        z = result.zeno
        print(f"Theorem 2: smallest bound {z['inter_event_bound_s'].min():.4g} s; gaps below their bound: "
              f"{int(z['gaps_below_their_bound'].sum())}; smallest gap after 2 s: "
              f"{int(z['min_gap_samples_after_transient'].min())} samples")
    print(f"run folder: {out}")
    return 0


def format_table1(df: pd.DataFrame, with_paper: bool) -> str:
    cols = {"algorithm": "algorithm", "follower": "i", "events": "events", "max_inter_event_s": "max gap s",
            "min_inter_event_s": "min gap s", "mean_consensus_error_m": "mean err m",
            "inter_event_bound_s": "T2 bound s"}
    if with_paper:
        cols |= {"paper_events": "paper ev", "paper_max_inter_event_s": "paper max",
                 "paper_min_inter_event_s": "paper min", "paper_mean_consensus_error_m": "paper err"}
    view = df[[c for c in cols if c in df]].rename(columns=cols)
    return view.to_string(index=False, float_format=lambda v: f"{v:.4f}", na_rep="")
