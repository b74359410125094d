"""The report of a SITL Monte Carlo sweep (`etasmc-sitl sweep` of a SITL study, manifest mode "sitl"):
summary.csv and report.md, per cell of the varied parameters and algorithm: flights, completed, mean events per
follower, mean, fan-zone and max consensus error (completed flights only), and the failed flights with their
reasons; a fan study's section from `analysis.fan_study`. `write_sitl_report` is called by
`analysis.sweep_report`.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from analysis.fan_study import fan_report, is_fan_study


# the row columns a SITL study may vary that a table groups by (spawn distances are drawn per follower)
SITL_PARAMETERS = ("wind", "alg37_D", "rate_hz", "tau", "loss", "latency_ms")


def sitl_varied_columns(rows: pd.DataFrame) -> list[str]:
    return [c for c in SITL_PARAMETERS if c in rows and rows[c].nunique(dropna=False) > 1]


def completed_flights(rows: pd.DataFrame) -> int:
    """(scenario, algorithm) flights in which every follower's row is completed."""
    return int(rows.groupby(["scenario", "algorithm"])["completed"].all().sum())


def sitl_summary(rows: pd.DataFrame, axes: list[str] | None = None) -> pd.DataFrame:
    """Per (varied parameters..., algorithm): flights, completed flights, mean events per follower, mean and
    fan-zone consensus error, max consensus error (completed flights only)."""
    axes = axes if axes is not None else sitl_varied_columns(rows)
    keys = [*axes, "algorithm"]
    flights = rows.groupby(keys, sort=True)["scenario"].nunique().rename("flights")
    whole = rows.groupby(["scenario", "algorithm"])["completed"].transform("all")   # every follower completed
    done = rows[whole]
    completed = done.groupby(keys, sort=True)["scenario"].nunique().rename("completed")
    g = done.groupby(keys, sort=True)
    out = pd.concat([flights, completed, g["events"].mean().rename("events_per_follower"),
                     g["mean_consensus_error_m"].mean().rename("mean_consensus_error_m"),
                     g["fan_zone_mean_error_m"].mean().rename("fan_zone_mean_error_m"),
                     g["max_consensus_error_m"].max().rename("max_consensus_error_m")], axis=1).reset_index()
    out["completed"] = out["completed"].fillna(0).astype(int)
    return out


# [vary] dimensions that are not row columns (runlog.dictionary.SITL_PARAMS): the trigger knobs of a fronts study
FRONT_KNOBS = ("proposed_beta", "alg37_rho_b_fraction", "alg37_k1_factor", "alg37_beta")


def summary_axes(rows: pd.DataFrame) -> list[str]:
    """The varied row columns, with the study's `cell` first when they do not tell its cells apart (a paired
    design's knobs that are not row columns, or a value shared by several cells)."""
    axes = sitl_varied_columns(rows)
    if "cell" in rows and (rows["cell"] >= 0).all() and rows["cell"].nunique() > 1:
        per = rows.groupby(axes)["cell"].nunique() if axes else pd.Series([rows["cell"].nunique()])
        if per.max() > 1:
            axes = ["cell", *axes]
    return axes


def write_sitl_report(rows: pd.DataFrame, manifest: dict, out: Path, *, plots: bool = True,
                      run_dir: Path | None = None) -> Path:
    """summary.csv and report.md of a SITL sweep's rows (per cell of the varied parameters); for a fan study
    also its medians, onsets, verdict and figure (`fan_report`; with `run_dir`, each flight's share of skipped
    ticks from its outcome.json); for a study of the laws' trigger knobs (FRONT_KNOBS), with `run_dir`, its
    equal-events fronts (`analysis.sitl_fronts`, into out/fronts)."""
    table = sitl_summary(rows, summary_axes(rows))
    out.mkdir(parents=True, exist_ok=True)
    table.to_csv(out / "summary.csv", index=False, float_format="%.5g")
    failed = rows[~rows["completed"]].drop_duplicates(["scenario", "algorithm", "reason"])
    flown = completed_flights(rows)
    n_failed = rows.drop_duplicates(["scenario", "algorithm"]).shape[0] - flown
    head = (f"{rows['scenario'].nunique()} scenarios x {len(manifest.get('algorithms', []))} algorithms, "
            f"{flown} flights completed, {n_failed} failed or incomplete. Statistics over completed flights, means over "
            "followers and scenarios.")
    lines = [f"# SITL sweep `{manifest.get('name')}`", "", head, "",
             "| " + " | ".join(table.columns) + " |", "|" + "|".join("---" for _ in table.columns) + "|"]
    for r in table.itertuples(index=False):
        lines.append("| " + " | ".join(f"{v:.4g}" if isinstance(v, float) else str(v) for v in r) + " |")
    if is_fan_study(manifest):
        lines += [""] + fan_report(rows, [a for a in manifest.get("algorithms", []) if a in set(rows["algorithm"])],
                                   out, plots=plots, run_dir=run_dir)
    if run_dir is not None and any(k in manifest.get("varied", ()) for k in FRONT_KNOBS):
        from analysis.sitl_fronts import write_fronts

        write_fronts(run_dir, out / "fronts", plots=plots)
        lines += ["", "## Equal-events fronts", "",
                  "The trigger knobs the rows do not carry are read from each flight's mission: "
                  "[fronts/report.md](fronts/report.md) (`analysis.sitl_fronts`)."]
    if len(failed):
        lines += ["", "## Failed flights", ""]
        lines += [f"- scenario {r.scenario} ({r.flight_dir}), {r.algorithm}, follower {r.follower}: {r.reason}"
                  for r in failed.itertuples()]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"
