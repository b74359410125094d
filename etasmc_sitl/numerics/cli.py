"""`etasmc-sitl table1`: the paper's numerical study and its Table 1."""

from __future__ import annotations

import argparse
import logging
import math
from pathlib import Path

from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.engine import ENGINES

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
    from etasmc_sitl.numerics.study import default_out_dir, run_study, write_run

    scenario = load_scenario(args.scenario)
    algorithms = tuple(a.strip() for a in args.algorithms.split(",") if a.strip())
    result = run_study(scenario, engine=args.engine, algorithms=algorithms)
    out = args.out or default_out_dir("table1")
    write_run(result, out, plots=not args.no_plots)
    print(format_table1(result.table1_rows, scenario.n_followers == 5))
    print()
    print(f"switching: {scenario.proposed.switching}"
          + (f" (beta = {scenario.proposed.beta:g})" if scenario.proposed.switching == "tanh" else ""),
          f"| Alg 37 designed for D = {scenario.alg37.disturbance_bound:.4g}: K1 = {scenario.alg37.K1:.4g}, "
          f"rho_b = {scenario.alg37.rho_b:.4g} | Theorem 1 omega = {result.theorem1_omega:.4g}")
    if result.zeno_rows:
        z = result.zeno_rows
        print(f"Theorem 2: smallest bound {min(r['inter_event_bound_s'] for r in z):.4g} s; gaps below their bound: "
              f"{sum(r['gaps_below_their_bound'] for r in z)}; smallest gap after 2 s: "
              f"{min(r['min_gap_samples_after_transient'] for r in z)} samples")
    print(f"run folder: {out}")
    return 0


def format_table1(rows: list[dict], with_paper: bool) -> str:
    """Table 1 as text, our numbers and (with_paper) the paper's side by side. Plain string formatting:
    the command prints it without importing pandas (the tables are written by another process)."""
    from etasmc_sitl.numerics.study import PAPER_TABLE1

    cols = [("algorithm", "algorithm", "{}"), ("follower", "i", "{}"), ("events", "events", "{}"),
            ("max_inter_event_s", "max gap s", "{:.4f}"), ("min_inter_event_s", "min gap s", "{:.4f}"),
            ("mean_consensus_error_m", "mean err m", "{:.4f}"), ("inter_event_bound_s", "T2 bound s", "{:.4f}")]
    paper_cols = [("paper ev", "{}"), ("paper max", "{:.4f}"), ("paper min", "{:.4f}"), ("paper err", "{:.4f}")]
    header = [c[1] for c in cols] + ([p[0] for p in paper_cols] if with_paper else [])
    body = []
    for r in rows:
        cells = ["" if isinstance(r[k], float) and math.isnan(r[k]) else fmt.format(r[k]) for k, _, fmt in cols]
        if with_paper:
            paper = PAPER_TABLE1.get(r["algorithm"])
            i = r["follower"] - 1
            cells += [fmt.format(paper[j][i]) if paper and i < len(paper[j]) else ""
                      for j, (_, fmt) in enumerate(paper_cols)]
        body.append(cells)
    widths = [max(len(h), *(len(b[k]) for b in body)) for k, h in enumerate(header)]
    lines = [" ".join(h.rjust(w) for h, w in zip(header, widths))]
    lines += [" ".join(c.rjust(w) for c, w in zip(b, widths)) for b in body]
    return "\n".join(lines)
