"""The broadcast threshold's trade-off in the numerical study (issue 14, item 2): messages between the followers
against consensus error and control events, every algorithm, against continuous communication.

The scenario is missions/numerical_study_broadcast.toml (the paper's numerical study, Table 1's scenario, with
event-triggered broadcast: laws.broadcast, docs/broadcast.md). The sweep varies the broadcast trigger's
threshold c0 + c1 exp(-alpha t): c0 over C0_M with c1 = 0 (a fixed threshold), and the same c0 with the
mission's decaying term (c1 = 0.1 m, alpha = 0.5 1/s); each cell runs the three algorithms with the compiled
engine (numerics.batch), 30 s at 1 ms, and continuous communication is the reference. A second coupling,
mu = 1 for every algorithm (the paper's 0.1 x 10), tests why the answer comes out as it does: each law reads
its own relative state xt_i, which every follower computes from the virtual leader's known path, and its
neighbours only through the consensus term weighted mu_i / (n_i + 1); the stronger that weight, the more a
neighbour's broadcast error should cost.

THE QUESTIONS (stated before the first run):
  1. broadcasts per follower-second (the followers someone hears) against the mean consensus error after 5 s
     (the error once the start-up transient is over; Table 1's all-samples mean beside it), per algorithm;
  2. for each algorithm, the largest threshold whose error after 5 s is within 10 % of continuous
     communication's, and how many broadcasts it sends: the saving at (nearly) equal consensus error;
  3. what the broadcasts do to the control events (the paper's measure) and to the smallest inter-broadcast
     gap against the Zeno bound c0 / max |dxt_i/dt|.
Added after the first run (it showed the mean over the followers hiding who pays): question 2 also for the
worst follower's error after 5 s (`largest_c0_within_worst_m`). Follower 1 hears only the leader and is never
affected; the followers without a leader link (2, 3, 5) carry the broadcast error.

Output (--out, default analysis/examples/broadcast/): broadcast_sweep.csv (one row per algorithm and cell),
broadcast_sweep.png (two panels: broadcasts per follower-second against the error after 5 s, log x; events
against c0), README.md (the tables and the answers).

Run: .venv/bin/python missions/broadcast_threshold.py [--out analysis/examples/broadcast] [--duration-s 30]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from analysis.markdown import markdown_table  # noqa: E402
from etasmc_sitl.laws import broadcast  # noqa: E402
from etasmc_sitl.laws.registry import ALGORITHMS  # noqa: E402
from etasmc_sitl.numerics.batch import run_batch  # noqa: E402
from etasmc_sitl.numerics.scenario import CommunicationSpec, load_scenario  # noqa: E402
from etasmc_sitl.runlog.stats import LATE_S  # noqa: E402

MISSION = ROOT / "missions" / "numerical_study_broadcast.toml"
C0_M = (0.001, 0.002, 0.005, 0.01, 0.02, 0.05, 0.1, 0.2)
DECAY = (0.1, 0.5)          # the mission's c1 (m) and alpha (1/s)
WITHIN = 0.10               # question 2: error after 5 s within 10 % of continuous communication's
MUS = (0.1, 1.0)            # the paper's coupling, and ten times it


def cells(scenario) -> list[tuple[str, CommunicationSpec]]:
    out = [("continuous", CommunicationSpec(mode="continuous"))]
    for c1, alpha in ((0.0, 0.0), DECAY):
        for c0 in C0_M:
            name = f"c0={c0:g}" + (f", c1={c1:g}, alpha={alpha:g}" if c1 else "")
            out.append((name, CommunicationSpec(mode="event", c0_m=c0, c1_m=c1, alpha_1_s=alpha)))
    return out


def with_mu(scenario, mu: float):
    return dataclasses.replace(scenario, **{alg: dataclasses.replace(scenario.params(alg), mu=mu)
                                            for alg in ALGORITHMS})


def sweep(scenario) -> pd.DataFrame:
    heard = broadcast.listened(scenario.graph.graph.adjacency)
    duration = scenario.time.n_samples * scenario.time.dt_s
    grid = [(mu, name, comm) for mu in MUS for name, comm in cells(scenario)]
    scenarios = [dataclasses.replace(with_mu(scenario, mu), communication=c) for mu, _, c in grid]
    rows = []
    for alg in ALGORITHMS:
        stats = run_batch(scenarios, alg)
        for k, (mu, name, comm) in enumerate(grid):
            g = stats[stats["scenario"] == k]
            h = g[heard[g["follower"].to_numpy() - 1]]
            rows.append({"algorithm": alg, "mu": mu, "cell": name, "communication": comm.mode,
                         "c0_m": comm.c0_m if comm.event else np.nan, "c1_m": comm.c1_m if comm.event else np.nan,
                         "alpha_1_s": comm.alpha_1_s if comm.event else np.nan,
                         "broadcasts": int(h["broadcasts"].sum()),
                         "broadcast_rate_1_s": float(h["broadcasts"].mean() / duration),
                         "min_inter_broadcast_s": float(h["min_inter_broadcast_s"].min()),
                         "events": int(g["events"].sum()),
                         "mean_consensus_error_m": float(g["mean_consensus_error_m"].mean()),
                         "mean_consensus_error_after_5s_m": float(g["mean_consensus_error_after_5s_m"].mean()),
                         "worst_follower_error_after_5s_m": float(g["mean_consensus_error_after_5s_m"].max()),
                         "max_consensus_error_m": float(g["max_consensus_error_m"].max())})
    return pd.DataFrame(rows)


def answers(df: pd.DataFrame) -> pd.DataFrame:
    """Question 2 per algorithm and threshold family: the largest c0 within WITHIN of continuous."""
    out = []
    for (alg, mu), g in df.groupby(["algorithm", "mu"], sort=False):
        ref = g[g.communication == "continuous"].iloc[0]
        for decay, fam in g[g.communication == "event"].groupby(g["c1_m"] > 0):
            ok = fam[fam["mean_consensus_error_after_5s_m"] <= (1 + WITHIN) * ref["mean_consensus_error_after_5s_m"]]
            best = ok.loc[ok["c0_m"].idxmax()] if len(ok) else None
            worst = fam[fam["worst_follower_error_after_5s_m"]
                        <= (1 + WITHIN) * ref["worst_follower_error_after_5s_m"]]
            best_worst = worst.loc[worst["c0_m"].idxmax()] if len(worst) else None
            out.append({"algorithm": alg, "mu": mu, "threshold": "c0 + c1 exp(-alpha t)" if decay else "c0",
                        "continuous_error_after_5s_m": ref["mean_consensus_error_after_5s_m"],
                        "continuous_broadcast_rate_1_s": ref["broadcast_rate_1_s"],
                        "largest_c0_within_m": np.nan if best is None else best["c0_m"],
                        "error_after_5s_m": np.nan if best is None else best["mean_consensus_error_after_5s_m"],
                        "broadcast_rate_1_s": np.nan if best is None else best["broadcast_rate_1_s"],
                        "events": np.nan if best is None else best["events"],
                        "continuous_events": ref["events"],
                        "largest_c0_within_worst_m": np.nan if best_worst is None else best_worst["c0_m"],
                        "broadcast_rate_within_worst_1_s":
                            np.nan if best_worst is None else best_worst["broadcast_rate_1_s"]})
    return pd.DataFrame(out)


def figure(df: pd.DataFrame, path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4.2))
    for alg, g in df[df.mu != MUS[0]].groupby("algorithm", sort=False):
        ev = g[(g.communication == "event") & (g.c1_m == 0)].sort_values("c0_m")
        line, = c.plot(ev["broadcast_rate_1_s"], ev["mean_consensus_error_after_5s_m"], "o-", label=f"{alg}, c0")
        ref = g[g.communication == "continuous"].iloc[0]
        c.plot(ref["broadcast_rate_1_s"], ref["mean_consensus_error_after_5s_m"], "*", ms=14, color=line.get_color())
    c.set(xscale="log", yscale="log", xlabel="broadcasts per follower-second (star: continuous)",
          ylabel="mean consensus error after 5 s (m)", title=f"mu = {MUS[1]:g} for every law (10 x the paper's)")
    c.legend(fontsize=7)
    for alg, g in df[df.mu == MUS[0]].groupby("algorithm", sort=False):
        ev = g[(g.communication == "event") & (g.c1_m == 0)].sort_values("c0_m")
        line, = a.plot(ev["broadcast_rate_1_s"], ev["mean_consensus_error_after_5s_m"], "o-", label=f"{alg}, c0")
        dec = g[(g.communication == "event") & (g.c1_m > 0)].sort_values("c0_m")
        a.plot(dec["broadcast_rate_1_s"], dec["mean_consensus_error_after_5s_m"], "s--", color=line.get_color(),
               alpha=0.6, label=f"{alg}, c0 + c1 exp(-alpha t)")
        ref = g[g.communication == "continuous"].iloc[0]
        a.plot(ref["broadcast_rate_1_s"], ref["mean_consensus_error_after_5s_m"], "*", ms=14, color=line.get_color())
        b.plot(ev["c0_m"], ev["events"], "o-", color=line.get_color(), label=alg)
        b.axhline(ref["events"], color=line.get_color(), ls=":", lw=1)
    a.set(xscale="log", yscale="log", xlabel="broadcasts per follower-second (star: continuous, 1000)",
          ylabel="mean consensus error after 5 s (m)", title=f"messages against consensus error (mu = {MUS[0]:g})")
    a.legend(fontsize=7)
    b.set(xscale="log", xlabel="broadcast threshold c0 (m), c1 = 0", ylabel="control events (all followers)",
          title=f"control events, mu = {MUS[0]:g} (dotted: continuous)")
    b.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def report(df: pd.DataFrame, ans: pd.DataFrame, scenario, out: Path) -> str:
    cols = ["algorithm", "mu", "cell", "broadcasts", "broadcast_rate_1_s", "min_inter_broadcast_s", "events",
            "mean_consensus_error_m", "mean_consensus_error_after_5s_m", "worst_follower_error_after_5s_m"]
    lines = ["# Event-triggered broadcast: the threshold's trade-off (numerical study)", "",
             f"Made by `.venv/bin/python missions/broadcast_threshold.py --out {_shown(out)}` from "
             f"`{MISSION.relative_to(ROOT)}` ({scenario.time.duration_s:g} s at {scenario.time.dt_s * 1e3:g} ms; "
             "follower 5 is heard by no one and sends nothing). The questions are the script's docstring's.", "",
             "## Every cell", "", markdown_table(df[cols]), "",
             f"## Question 2: the largest threshold within {WITHIN:.0%} of continuous communication's error "
             "after 5 s", "", markdown_table(ans), "",
             "![broadcast sweep](broadcast_sweep.png)", ""]
    return "\n".join(lines)


def _shown(path: Path) -> str:
    """A path as the report names it: relative to the checkout when inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "analysis" / "examples" / "broadcast")
    ap.add_argument("--duration-s", type=float, default=None, help="shorter runs (default: the mission's 30 s)")
    args = ap.parse_args(argv)
    scenario = load_scenario(MISSION)
    if args.duration_s is not None and not args.duration_s > LATE_S + 1.0:
        ap.error(f"--duration-s {args.duration_s:g}: the sweep judges the error after {LATE_S:g} s; give at least "
                 f"{LATE_S + 1.0:g} s (the mission's is {scenario.time.duration_s:g} s)")
    if args.duration_s:
        scenario = dataclasses.replace(scenario, time=dataclasses.replace(scenario.time, duration_s=args.duration_s))
    df = sweep(scenario)
    ans = answers(df)
    out = args.out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    df.to_csv(out / "broadcast_sweep.csv", index=False, float_format="%.6g")
    figure(df, out / "broadcast_sweep.png")
    (out / "README.md").write_text(report(df, ans, scenario, out))
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(ans.to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print(f"written {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
