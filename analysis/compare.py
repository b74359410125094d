"""Compare flight runs (SITL or real): the Table 1 statistics per algorithm and follower, messages
sent, error in the fan zone, a Markdown report and the paper's experiment figures (Figs. 15-20).

Reads run folders only (records.parquet/, mission.toml, summary.csv, events.csv).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.flight import SUMMARY_COLUMNS, flight_summary, read_mission, read_records

BASELINE = "alg37"


def load_run(run_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """(records, summary, mission as a dict) of one run folder."""
    run_dir = Path(run_dir)
    if not (run_dir / "records.parquet").is_dir():
        raise ConfigError(f"{run_dir}: not a flight run folder (no records.parquet/); expected the --out of "
                          "`etasmc-sitl fly`")
    records = read_records(run_dir)
    mission = read_mission(run_dir)
    if (run_dir / "summary.csv").is_file():
        summary = pd.read_csv(run_dir / "summary.csv")
    else:  # an interrupted run: rebuild from what was recorded
        summary = flight_summary(records, None, mission.get("fan_zone") or None)
    return records, summary, mission


def comparison(run_dirs: list[Path]) -> pd.DataFrame:
    """One row per (run, algorithm, follower) with SUMMARY_COLUMNS, plus the error ratio to Alg 37 in the
    same run and whether the proposed law is better there."""
    frames = []
    for d in run_dirs:
        _, summary, mission = load_run(d)
        s = summary.copy()
        s.insert(0, "run", Path(d).name)
        s.insert(1, "mission", mission.get("name", ""))
        frames.append(s)
    df = pd.concat(frames, ignore_index=True)
    base = df[df["algorithm"] == BASELINE].set_index(["run", "follower"])["mean_consensus_error_m"]
    key = list(zip(df["run"], df["follower"]))
    df["error_vs_alg37"] = [row / base.get(k, math.nan) for row, k in zip(df["mean_consensus_error_m"], key)]
    return df


def verdicts(df: pd.DataFrame) -> pd.DataFrame:
    """Per run: is the proposed law's mean consensus error below Alg 37's for every follower?"""
    rows = []
    for run, g in df.groupby("run", sort=False):
        p = g[g["algorithm"] == "proposed"].set_index("follower")
        b = g[g["algorithm"] == BASELINE].set_index("follower")
        if p.empty or b.empty:
            continue
        common = p.index.intersection(b.index)
        better = (p.loc[common, "mean_consensus_error_m"] < b.loc[common, "mean_consensus_error_m"])
        rows.append({"run": run, "mission": g["mission"].iloc[0], "followers": len(common),
                     "proposed_better_for": int(better.sum()), "every_follower": bool(better.all()),
                     "proposed_events": int(p["events"].sum()), "alg37_events": int(b["events"].sum()),
                     "proposed_messages": p["setpoint_messages"].sum(), "alg37_messages": b["setpoint_messages"].sum(),
                     "proposed_mean_error_m": float(p["mean_consensus_error_m"].mean()),
                     "alg37_mean_error_m": float(b["mean_consensus_error_m"].mean())})
    return pd.DataFrame(rows)


def measured_disturbance(records: pd.DataFrame) -> pd.DataFrame:
    """The follower's effective disturbance as flown, d = v - u (velocity achieved minus commanded,
    paper frame): what the observer estimates and what Alg 37's bound D must cover."""
    out = []
    for (alg, f), g in records.groupby(["algorithm", "follower"]):
        d = np.stack([g[f"v{c}"] - g[f"cmd_{c}"] for c in "xyz"], axis=1)
        n = np.linalg.norm(d, axis=1)
        out.append({"algorithm": alg, "follower": f, "max_disturbance_m_s": float(n.max()),
                    "p95_disturbance_m_s": float(np.percentile(n, 95))})
    return pd.DataFrame(out)


def write_report(run_dirs: list[Path], out: Path, *, figures: bool = True) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    df = comparison(run_dirs)
    df.to_csv(out / "comparison.csv", index=False)
    v = verdicts(df)
    v.to_csv(out / "verdicts.csv", index=False)
    lines = ["# Flight comparison: proposed ET-ASMC vs Algorithm 37", ""]
    for d in run_dirs:
        records, _, mission = load_run(d)
        lines += [f"## {Path(d).name} ({mission.get('name', '?')})", "",
                  mission.get("description", ""), ""]
        alg37 = mission.get("alg37", {})
        if alg37:
            D = alg37.get("disturbance_bound")
            lines += [f"Alg 37 designed for D = {D} m/s: K1 = {alg37.get('k1_factor', 0) * D:.3g}, "
                      f"rho_b = {alg37.get('rho_b_fraction', 0) * (alg37.get('k1_factor', 0) - 1) * D:.3g}.", ""]
        sub = df[df["run"] == Path(d).name][SUMMARY_COLUMNS + ["error_vs_alg37"]]
        lines += [_markdown(sub), ""]
        if not records.empty:
            lines += ["Disturbance as flown (|v - u|, m/s):", "", _markdown(measured_disturbance(records)), ""]
        if figures:
            from analysis import flight_figures

            truth = {alg: pd.read_csv(f) for alg in records["algorithm"].unique()
                     if (f := Path(d) / f"truth-{alg}.csv").is_file()}
            names = flight_figures.write_all(records, out, prefix=Path(d).name, truth=truth)
            lines += [f"![{n}]({n})" for n in names] + [""]
    lines += ["## Verdicts", "", _markdown(v) if not v.empty else "(no run with both algorithms)", ""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


def _markdown(df: pd.DataFrame) -> str:
    cols = list(df.columns)
    fmt = lambda x: f"{x:.4g}" if isinstance(x, float) else str(x)  # noqa: E731
    rows = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    rows += ["| " + " | ".join(fmt(x) for x in r) + " |" for r in df.itertuples(index=False)]
    return "\n".join(rows)
