"""Report of a Monte Carlo sweep (`etasmc-sitl sweep`): distributions, head-to-head shares, parameter effects;
for a SITL sweep, a table per cell of the varied parameters. Run folders are read through
`etasmc_sitl.runlog.sweep` only.

    python -m analysis.sweep_report RUN_DIR [--out DIR]      (default DIR: RUN_DIR/report)

A numerical sweep:

Per scenario and algorithm, two numbers: events per follower (the scenario's events summed over its followers,
divided by N, so that follower counts compare) and the mean consensus error (the mean over followers of the
time mean of |xt_i|, Table 1's measure). From them:
- distribution.csv: per algorithm, 5 %, median and 95 % (and mean) of both;
- head_to_head.csv: the share of scenarios in which the proposed law beats each baseline on events, on error,
  and on both (the paper's claim), with the share in which the whole paper ordering holds;
- parameter_effects.csv: the same medians and shares per value (or quantile bin) of each varied parameter;
- per_scenario.csv: the two numbers (and the worst follower's error) per scenario and algorithm, with the
  varied parameters;
- distributions.png (violin + box per algorithm), parameter_effects.png (one column per varied parameter),
  report.md (the numbers and the answer they give; nothing is tuned to make one law win).

A SITL sweep (manifest mode "sitl"): summary.csv and report.md, per cell of the varied parameters and algorithm:
flights, completed, mean events per follower, mean, fan-zone and max consensus error (completed flights only),
and the failed flights with their reasons.

A SITL fan study (`[vary] fan_outlet_speed_m_s` / `fan_outlet_diameter_m`; the rows' `wind` label `fan_12ms_1m`
carries the outlet speed and diameter, `calm` is outlet speed 0) adds, per (outlet speed, diameter, algorithm),
the medians over repeats (fan_summary.csv), the outlet speed at which each law degrades (fan_onsets.csv: its
fan-zone error above FAN_RELATIVE_LIMIT x its calm-air value or above FAN_ABSOLUTE_LIMIT_M, its events above
FAN_RELATIVE_LIMIT x calm), the verdict on which law degrades first, and fan_study.png (error and events
against outlet speed, one line per law and diameter, repeats as dots).
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import re
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from etasmc_sitl.errors import EtasmcError
from analysis.markdown import markdown_table
from etasmc_sitl.runlog.sweep import STAT_COLUMNS, read_manifest, read_rows

log = logging.getLogger(__name__)

METRICS = {"events_per_follower": "events per follower", "mean_consensus_error_m": "mean consensus error (m)"}
LABELS = {"proposed": "proposed", "alg37": "Alg 37", "alg27": "Alg 27"}
COLORS = {"proposed": "tab:red", "alg37": "tab:blue", "alg27": "tab:green"}
# The row columns that may be varied, in the order they are reported; derived columns (K1, rho_b, seed) are not.
PARAMETERS = ("n_followers", "edges", "leader_links", "extra_edges", "initial_distance_m", "tau", "beta",
              "amplitude", "w1_rad_s", "w2_rad_s", "alg37_D_factor", "alg37_D", "alg37_k1_factor",
              "alg37_rho_b_fraction", "alg27_eps")
PARAM_LABELS = {"n_followers": "followers N", "edges": "graph edges", "leader_links": "followers hearing the leader",
                "extra_edges": "extra edges (beyond the tree)", "initial_distance_m": "mean initial distance (m)",
                "alg37_D_factor": "Alg 37's D / true max |d|", "alg37_D": "Alg 37's D",
                "alg37_k1_factor": "Alg 37's K1 / D", "alg37_rho_b_fraction": "Alg 37's rho_b / (K1 - D)",
                "alg27_eps": "Alg 27's eps", "w1_rad_s": "w1 (rad/s)", "w2_rad_s": "w2 (rad/s)"}
MAX_LEVELS = 8      # a parameter with more distinct values is cut into QUANTILE_BINS bins
QUANTILE_BINS = 5


# -- tables ----------------------------------------------------------------------------------------------

def per_scenario(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (scenario, algorithm): the scenario's parameters and its two summary numbers."""
    params = [c for c in rows.columns if c not in ("chunk", "algorithm", "follower", *STAT_COLUMNS)]
    g = rows.groupby(["scenario", "algorithm"], sort=False)
    out = g[params].first().drop(columns="scenario", errors="ignore")
    out["total_events"] = g["events"].sum()
    out["events_per_follower"] = out["total_events"] / out["n_followers"]
    out["mean_consensus_error_m"] = g["mean_consensus_error_m"].mean()
    out["worst_follower_error_m"] = g["mean_consensus_error_m"].max()
    out["min_inter_event_s"] = g["min_inter_event_s"].min()
    return out.reset_index()


def distribution(ps: pd.DataFrame, algorithms: list[str]) -> pd.DataFrame:
    rows = []
    for alg in algorithms:
        part = ps[ps["algorithm"] == alg]
        for metric in METRICS:
            v = part[metric].to_numpy(float)
            rows.append({"algorithm": alg, "metric": metric, "scenarios": v.size, "p5": np.percentile(v, 5),
                         "median": np.median(v), "p95": np.percentile(v, 95), "mean": v.mean()})
    return pd.DataFrame(rows)


def wide(ps: pd.DataFrame) -> pd.DataFrame:
    """Per scenario: one column per (metric, algorithm), e.g. `events_per_follower_proposed`."""
    w = ps.pivot(index="scenario", columns="algorithm", values=list(METRICS))
    w.columns = [f"{m}_{a}" for m, a in w.columns]
    return w


def comparisons(ps: pd.DataFrame, algorithms: list[str]) -> pd.DataFrame:
    """Per scenario: does the proposed law beat each baseline on events (fewer), error (lower), both; and
    does the paper's whole ordering (proposed better than Alg 37 better than Alg 27 on both) hold."""
    w = wide(ps)
    out = pd.DataFrame(index=w.index)
    pairs = [("proposed", b) for b in ("alg37", "alg27") if "proposed" in algorithms and b in algorithms]
    if "alg37" in algorithms and "alg27" in algorithms:
        pairs.append(("alg37", "alg27"))
    for a, b in pairs:
        ev = w[f"events_per_follower_{a}"] < w[f"events_per_follower_{b}"]
        er = w[f"mean_consensus_error_m_{a}"] < w[f"mean_consensus_error_m_{b}"]
        out[f"{a}_vs_{b}_events"], out[f"{a}_vs_{b}_error"], out[f"{a}_vs_{b}_both"] = ev, er, ev & er
    if {"proposed", "alg37", "alg27"} <= set(algorithms):
        out["paper_ordering"] = out["proposed_vs_alg37_both"] & out["alg37_vs_alg27_both"]
    return out


def head_to_head(comp: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for col in comp.columns:
        if col == "paper_ordering":
            rows.append({"winner": "all", "loser": "", "metric": "paper ordering", "share": comp[col].mean(),
                         "scenarios": int(comp[col].size)})
            continue
        a, rest = col.split("_vs_")
        b, metric = rest.rsplit("_", 1)
        rows.append({"winner": a, "loser": b, "metric": metric, "share": comp[col].mean(),
                     "scenarios": int(comp[col].size)})
    return pd.DataFrame(rows)


def varied_parameters(ps: pd.DataFrame, manifest: dict | None = None) -> list[str]:
    """The parameters that take more than one value in the data (the graph's realised edge count stands in
    for the requested extra edges, which it contains)."""
    out = [p for p in PARAMETERS if p in ps and ps[p].nunique(dropna=True) > 1]
    if "edges" in out and "extra_edges" in out:
        out.remove("extra_edges")
    if "alg37_D_factor" in out and "alg37_D" in out and manifest and "alg37_D_factor" in manifest.get("varied", ()):
        out.remove("alg37_D")
    return out


def levels(values: pd.Series) -> tuple[pd.Series, list]:
    """The level of each scenario: the value itself (few distinct values) or its quantile bin, labelled by the
    bin's median value."""
    uniq = np.sort(values.dropna().unique())
    if uniq.size <= MAX_LEVELS:
        return values, list(uniq)
    bins = pd.qcut(values, QUANTILE_BINS, duplicates="drop")
    centre = values.groupby(bins, observed=True).median()
    lab = bins.map(centre).astype(float)
    return lab, sorted(lab.dropna().unique())


def parameter_effects(ps: pd.DataFrame, comp: pd.DataFrame, params: list[str], algorithms: list[str]) -> pd.DataFrame:
    first = ps.drop_duplicates("scenario").set_index("scenario")
    rows = []
    for p in params:
        lev, order = levels(first[p])
        for value in order:
            scen = lev.index[lev == value]
            row = {"parameter": p, "level": float(value), "binned": len(order) < first[p].nunique(),
                   "scenarios": int(scen.size)}
            for alg in algorithms:
                part = ps[(ps["algorithm"] == alg) & ps["scenario"].isin(scen)]
                for m in METRICS:
                    v = part[m].to_numpy(float)
                    row[f"{alg}_{m}_median"] = np.median(v)
                    row[f"{alg}_{m}_p5"] = np.percentile(v, 5)
                    row[f"{alg}_{m}_p95"] = np.percentile(v, 95)
            for col in comp.columns:
                row[f"share_{col}"] = float(comp.loc[scen, col].mean())
            rows.append(row)
    return pd.DataFrame(rows)


# -- figures ---------------------------------------------------------------------------------------------

def distribution_figure(ps: pd.DataFrame, algorithms: list[str], out: Path) -> Path:
    from analysis.figures import new_figure, save_png

    fig = new_figure(9.0, 3.8)
    axes = fig.subplots(1, 2)
    for ax, (metric, label) in zip(axes, METRICS.items()):
        data = [ps.loc[ps["algorithm"] == a, metric].to_numpy(float) for a in algorithms]
        if metric == "mean_consensus_error_m":
            data = [np.log10(d) for d in data]
            label = "log10 " + label
        parts = ax.violinplot(data, showextrema=False, widths=0.8)
        for body, alg in zip(parts["bodies"], algorithms):
            body.set_facecolor(COLORS.get(alg, "0.5"))
            body.set_alpha(0.35)
        ax.boxplot(data, widths=0.18, whis=(5, 95), showfliers=False, medianprops={"color": "k"})
        ax.set_xticks(range(1, len(algorithms) + 1), [LABELS.get(a, a) for a in algorithms])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Per-scenario distributions over {ps['scenario'].nunique()} scenarios "
                 "(violin; box: quartiles, whiskers 5-95 %)", fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.1, top=0.88, wspace=0.28)
    path = out / "distributions.png"
    save_png(fig, path)
    return path


def effects_figure(effects: pd.DataFrame, params: list[str], algorithms: list[str], out: Path) -> Path:
    from analysis.figures import new_figure, save_png

    ncol = max(1, len(params))
    fig = new_figure(2.6 * ncol + 0.6, 7.2)
    axes = np.atleast_2d(fig.subplots(3, ncol, squeeze=False))
    share_cols = [c for c in ("share_proposed_vs_alg37_events", "share_proposed_vs_alg37_error",
                              "share_proposed_vs_alg37_both", "share_paper_ordering") if c in effects]
    share_names = {"share_proposed_vs_alg37_events": "fewer events than Alg 37",
                   "share_proposed_vs_alg37_error": "lower error than Alg 37",
                   "share_proposed_vs_alg37_both": "both", "share_paper_ordering": "paper's full ordering"}
    for j, p in enumerate(params):
        e = effects[effects["parameter"] == p].sort_values("level")
        x = e["level"].to_numpy(float)
        for i, metric in enumerate(METRICS):
            ax = axes[i, j]
            for alg in algorithms:
                c = COLORS.get(alg, "0.5")
                ax.plot(x, e[f"{alg}_{metric}_median"], "o-", color=c, ms=3, lw=1, label=LABELS.get(alg, alg))
                ax.fill_between(x, e[f"{alg}_{metric}_p5"], e[f"{alg}_{metric}_p95"], color=c, alpha=0.12, lw=0)
            if metric == "mean_consensus_error_m":
                ax.set_yscale("log")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(METRICS[metric], fontsize=8)
        ax = axes[2, j]
        for col, style in zip(share_cols, ("s-", "^-", "o-", "x--")):
            ax.plot(x, e[col], style, ms=3, lw=1, color="k" if col.endswith("both") else None,
                    label=share_names[col])
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.set_xlabel(PARAM_LABELS.get(p, p) + (" (bin medians)" if e["binned"].any() else ""), fontsize=8)
        if j == 0:
            ax.set_ylabel("share: proposed ...", fontsize=8)
    if params:
        axes[0, 0].legend(fontsize=7)
        axes[2, 0].legend(fontsize=6)
    fig.suptitle("Effect of each varied parameter (lines: medians; bands: 5-95 %; bottom: shares of scenarios)",
                 fontsize=10)
    fig.subplots_adjust(left=0.07 if ncol > 2 else 0.15, right=0.99, bottom=0.08, top=0.93, wspace=0.3,
                        hspace=0.2)
    path = out / "parameter_effects.png"
    save_png(fig, path)
    return path


# -- report ----------------------------------------------------------------------------------------------

def _pct(x: float) -> str:
    return f"{100 * x:.0f} %" if np.isfinite(x) else "n/a"




def answer_on_D(effects: pd.DataFrame) -> list[str]:
    """The D question: per level of Alg 37's D factor, who wins; where the paper's claim stops holding."""
    e = effects[effects["parameter"] == "alg37_D_factor"].sort_values("level")
    if e.empty or "share_proposed_vs_alg37_both" not in e:
        return []
    holds = e[e["share_proposed_vs_alg37_both"] >= 0.5]["level"].to_numpy()
    fails = e[e["share_proposed_vs_alg37_both"] < 0.5]["level"].to_numpy()
    lines = []
    for r in e.itertuples():
        lines.append(f"- D = {r.level:g} x max |d|: the proposed law beats Alg 37 on events in "
                     f"{_pct(r.share_proposed_vs_alg37_events)}, on error in {_pct(r.share_proposed_vs_alg37_error)}, "
                     f"on both in **{_pct(r.share_proposed_vs_alg37_both)}** of {r.scenarios} scenarios "
                     f"(Alg 37 median: {r.alg37_events_per_follower_median:.0f} events per follower, error "
                     f"{r.alg37_mean_consensus_error_m_median:.4f} m; proposed: "
                     f"{r.proposed_events_per_follower_median:.0f}, {r.proposed_mean_consensus_error_m_median:.4f} m)")
    if fails.size == 0:
        summary = "The paper's claim (better on both) holds in most scenarios at every D tried."
    elif holds.size == 0:
        summary = "The paper's claim (better on both) fails in most scenarios at every D tried."
    else:
        summary = (f"The paper's claim (better on both) holds in most scenarios for D in "
                   f"{', '.join(f'{v:g}' for v in holds)} x max |d| and fails for D in "
                   f"{', '.join(f'{v:g}' for v in fails)} x max |d|.")
    return [summary, ""] + lines


def report(ps: pd.DataFrame, dist: pd.DataFrame, h2h: pd.DataFrame, effects: pd.DataFrame, params: list[str],
           algorithms: list[str], manifest: dict, study_text: str) -> str:
    n = ps["scenario"].nunique()
    total = manifest.get("scenarios", n)
    lines = [f"# Sweep report: `{manifest.get('name', 'study')}`", "",
             f"{n} scenarios{'' if n == total else f' of {total} (the run is incomplete)'}, algorithms: "
             f"{', '.join(LABELS.get(a, a) for a in algorithms)}; study seed {manifest.get('seed')}. "
             "Per scenario: events per follower (summed over followers / N) and the mean consensus error "
             "(mean over followers of the time mean of |xt_i|, Table 1's measure). Varied: "
             + (", ".join(PARAM_LABELS.get(p, p) for p in params) or "nothing") + ".", ""]

    comp_share = {(r.winner, r.loser, r.metric): r.share for r in h2h.itertuples()}
    lines += ["## Answer", ""]
    if ("proposed", "alg37", "both") in comp_share:
        ev, er, both = (comp_share[("proposed", "alg37", m)] for m in ("events", "error", "both"))
        lines.append(f"Over all scenarios, the proposed law fires fewer events than Alg 37 in **{_pct(ev)}**, has the "
                     f"lower mean consensus error in **{_pct(er)}**, and both (the paper's claim) in "
                     f"**{_pct(both)}**.")
        if ("all", "", "paper ordering") in comp_share:
            a37 = [comp_share.get(("alg37", "alg27", m), np.nan) for m in ("events", "error")]
            lines.append(f"Alg 37 beats Alg 27 on events in {_pct(a37[0])} and on error in {_pct(a37[1])}; the "
                         f"paper's whole ordering (proposed < Alg 37 < Alg 27 on both) holds in "
                         f"**{_pct(comp_share[('all', '', 'paper ordering')])}**.")
        lines.append("")
        d_lines = answer_on_D(effects)
        if d_lines:
            lines += ["How wrong may Alg 37's D be? " + d_lines[0], ""] + d_lines[2:] + [""]
    lines += ["## Distributions (per scenario)", "", markdown_table(dist.assign(
        algorithm=dist["algorithm"].map(lambda a: LABELS.get(a, a)), metric=dist["metric"].map(METRICS))), "",
              "![distributions](distributions.png)", "",
              "## Head to head: share of scenarios", "", markdown_table(h2h.assign(
                  winner=h2h["winner"].map(lambda a: LABELS.get(a, a)),
                  loser=h2h["loser"].map(lambda a: LABELS.get(a, a)))), ""]
    lines += ["## Effect of each varied parameter", "",
              ("Medians per value (or per quantile bin, labelled by its median) and the share of those scenarios "
               "in which the proposed law beats Alg 37 on both metrics."), "",
              "![parameter effects](parameter_effects.png)", ""]
    for p in params:
        e = effects[effects["parameter"] == p]
        cols = {"level": PARAM_LABELS.get(p, p), "scenarios": "scenarios"}
        for alg in algorithms:
            cols[f"{alg}_events_per_follower_median"] = f"{LABELS.get(alg, alg)} events"
            cols[f"{alg}_mean_consensus_error_m_median"] = f"{LABELS.get(alg, alg)} error m"
        for c, name in (("share_proposed_vs_alg37_both", "proposed beats Alg 37 (both)"),
                        ("share_paper_ordering", "paper ordering")):
            if c in e:
                cols[c] = name
        lines += [f"### {PARAM_LABELS.get(p, p)}", "", markdown_table(e[list(cols)].rename(columns=cols)), ""]
    lines += ["## The study", "", "```toml", study_text.strip(), "```", ""]
    return "\n".join(lines)


def write_report(run_dir: str | Path, out: str | Path | None = None, *, plots: bool = True) -> Path:
    """Read a sweep run folder and write its report into `out` (default RUN_DIR/report): a numerical sweep's
    CSVs, PNGs and report.md, or a SITL sweep's summary.csv and report.md. Returns report.md."""
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report"
    manifest = read_manifest(run_dir)
    rows = read_rows(run_dir)
    if manifest["mode"] == "sitl":
        return write_sitl_report(rows, manifest, out, plots=plots, run_dir=run_dir)
    algorithms = [a for a in manifest["algorithms"] if a in set(rows["algorithm"])]
    ps = per_scenario(rows)
    dist = distribution(ps, algorithms)
    comp = comparisons(ps, algorithms)
    h2h = head_to_head(comp)
    params = varied_parameters(ps, manifest)
    effects = parameter_effects(ps, comp, params, algorithms)
    out.mkdir(parents=True, exist_ok=True)
    dist.to_csv(out / "distribution.csv", index=False, float_format="%.6g")
    h2h.to_csv(out / "head_to_head.csv", index=False, float_format="%.6g")
    effects.to_csv(out / "parameter_effects.csv", index=False, float_format="%.6g")
    keep = ["scenario", "algorithm", *params, "total_events", "events_per_follower", "mean_consensus_error_m",
            "worst_follower_error_m", "min_inter_event_s"]
    ps[keep].to_csv(out / "per_scenario.csv", index=False, float_format="%.5g")
    if plots:
        distribution_figure(ps, algorithms, out)
        effects_figure(effects, params, algorithms, out)
    study_text = (run_dir / "study.toml").read_text() if (run_dir / "study.toml").exists() else ""
    (out / "report.md").write_text(report(ps, dist, h2h, effects, params, algorithms, manifest, study_text))
    (out / "summary.json").write_text(json.dumps(
        {"scenarios": int(ps["scenario"].nunique()), "algorithms": algorithms, "varied": params,
         "head_to_head": h2h.to_dict(orient="records")}, indent=1))
    return out / "report.md"


# -- SITL sweeps ----------------------------------------------------------------------------------------------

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


def write_sitl_report(rows: pd.DataFrame, manifest: dict, out: Path, *, plots: bool = True,
                      run_dir: Path | None = None) -> Path:
    """summary.csv and report.md of a SITL sweep's rows (per cell of the varied parameters); for a fan study
    also its medians, onsets, verdict and figure (`fan_report`; with `run_dir`, each flight's share of skipped
    ticks from its outcome.json)."""
    table = sitl_summary(rows)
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
    if len(failed):
        lines += ["", "## Failed flights", ""]
        lines += [f"- scenario {r.scenario} ({r.flight_dir}), {r.algorithm}, follower {r.follower}: {r.reason}"
                  for r in failed.itertuples()]
    (out / "report.md").write_text("\n".join(lines) + "\n")
    return out / "report.md"


# -- SITL fan studies -------------------------------------------------------------------------------------------

FAN_DIMENSIONS = ("fan_outlet_speed_m_s", "fan_outlet_diameter_m")
# the row's wind label of a scaled fan table (etasmc_sitl.sweep.fanjet.table_name): BASE_<speed>ms_<diameter>m
_NUMBER = r"[0-9]+(?:\.[0-9]*)?(?:e[+-]?[0-9]+)?"
FAN_LABEL = re.compile(rf"^(?P<base>.+)_(?P<speed>{_NUMBER})ms_(?P<diameter>{_NUMBER})m$")
# stated in missions/study_fan.toml before the study was run: a law's error has degraded where the median over
# repeats of its fan-zone error exceeds FAN_RELATIVE_LIMIT x its calm-air median or FAN_ABSOLUTE_LIMIT_M; its
# events, where their median exceeds FAN_RELATIVE_LIMIT x calm. A flight that did not complete counts as above.
FAN_RELATIVE_LIMIT = 2.0
FAN_ABSOLUTE_LIMIT_M = 0.5
FAN_METRICS = {"fan_zone_mean_error_m": "fan-zone mean error (m)", "mean_consensus_error_m": "mean consensus error (m)",
               "max_consensus_error_m": "max consensus error (m)", "events_per_follower": "events per follower"}
DIAMETER_STYLES = ("-", "--", ":", "-.")


def is_fan_study(manifest: dict) -> bool:
    """A SITL study that scaled the fan per scenario (the manifest's varied dimensions say so)."""
    return any(d in manifest.get("varied", ()) for d in FAN_DIMENSIONS)


def fan_outlet(wind: str) -> tuple[float, float]:
    """The (outlet speed m/s, outlet diameter m) a row's `wind` label names: `calm` -> (0, nan) (no fan, any
    outlet), `fan_12ms_1m` -> (12, 1); anything else -> (nan, nan)."""
    if wind == "calm":
        return 0.0, math.nan
    m = FAN_LABEL.match(wind)
    return (float(m["speed"]), float(m["diameter"])) if m else (math.nan, math.nan)


def skipped_tick_share(flight_dir: Path) -> float:
    """The share of the law's ticks the ground station skipped in one flight (outcome.json's `ticks`, summed
    over followers and the flights in the folder); NaN without them."""
    try:
        outcomes = json.loads((Path(flight_dir) / "outcome.json").read_text())
    except (OSError, ValueError):
        return math.nan
    served = skipped = 0
    for o in outcomes if isinstance(outcomes, list) else [outcomes]:
        for t in (o.get("ticks") or {}).values():
            served, skipped = served + int(t.get("served", 0)), skipped + int(t.get("skipped", 0))
    return skipped / (served + skipped) if served + skipped else math.nan


def fan_flights(rows: pd.DataFrame, run_dir: Path | None = None) -> pd.DataFrame:
    """One row per flight (scenario, algorithm): its outlet, repeat, whether every follower completed and why
    not, and its statistics (mean over followers; the max error: the worst follower's). A flight cut short keeps
    the statistics of what it flew. With the sweep's `run_dir`: its `skipped_tick_share` (a loaded ground
    station's, which the proposed law is sensitive to)."""
    g = rows.groupby(["scenario", "algorithm"], sort=True)
    out = g[["wind", "repeat", "flight_dir"]].first()
    out["completed"] = g["completed"].all()
    why = rows[~rows["completed"]].groupby(["scenario", "algorithm"])["reason"].first()
    out["reason"] = why.reindex(out.index).fillna("completed")
    out["events_per_follower"] = g["events"].mean()
    out["mean_consensus_error_m"] = g["mean_consensus_error_m"].mean()
    out["fan_zone_mean_error_m"] = g["fan_zone_mean_error_m"].mean()
    out["max_consensus_error_m"] = g["max_consensus_error_m"].max()
    outlet = np.array([fan_outlet(w) for w in out["wind"]], float).reshape(-1, 2)
    out.insert(0, "fan_outlet_speed_m_s", outlet[:, 0])
    out.insert(1, "fan_outlet_diameter_m", outlet[:, 1])
    if run_dir is not None:
        out["skipped_tick_share"] = [skipped_tick_share(Path(run_dir) / d) for d in out["flight_dir"]]
    return out.reset_index()


def fan_summary(flights: pd.DataFrame, algorithms: list[str]) -> pd.DataFrame:
    """Per (outlet speed, diameter, algorithm): flights, completed, and the medians over the completed flights
    of each FAN_METRICS. Calm air (speed 0) is one row per algorithm, diameter empty: every calm flight."""
    rows = []
    keys = flights[["fan_outlet_speed_m_s", "fan_outlet_diameter_m"]].drop_duplicates()
    keys = keys.sort_values(["fan_outlet_speed_m_s", "fan_outlet_diameter_m"], na_position="first")
    for speed, diameter in keys.itertuples(index=False):
        for alg in algorithms:
            f = flights[(flights["algorithm"] == alg) & (flights["fan_outlet_speed_m_s"] == speed)
                        & (flights["fan_outlet_diameter_m"].isna() if np.isnan(diameter)
                           else flights["fan_outlet_diameter_m"] == diameter)]
            done = f[f["completed"]]
            row = {"fan_outlet_speed_m_s": speed, "fan_outlet_diameter_m": diameter, "algorithm": alg,
                   "flights": len(f), "completed": len(done)}
            row |= {f"{m}_median": float(done[m].median()) if len(done) else math.nan for m in FAN_METRICS}
            rows.append(row)
    return pd.DataFrame(rows)


INCOMPLETE = ("above", "excluded")     # how fan_onsets counts a flight that did not complete


def _degraded_median(f: pd.DataFrame, metric: str, incomplete: str = "above") -> float:
    """The median over flights, an incomplete flight counted as above any limit ("above") or left out
    ("excluded"); NaN when no flight is left."""
    ok = f["completed"].to_numpy(bool)
    v = f[metric].to_numpy(float)
    v = np.where(ok & ~np.isnan(v), v, math.inf) if incomplete == "above" else v[ok & ~np.isnan(v)]
    return float(np.median(v)) if v.size else math.nan


def fan_onsets(flights: pd.DataFrame, algorithms: list[str], *, relative: float = FAN_RELATIVE_LIMIT,
               absolute_m: float = FAN_ABSOLUTE_LIMIT_M, incomplete: str = "above") -> pd.DataFrame:
    """Per (algorithm, outlet diameter): its calm-air medians (every calm flight) and the lowest outlet speed
    at which the median over repeats (an incomplete flight counted as above any limit) of its fan-zone error
    exceeds `relative` x calm and `absolute_m`, and of its events `relative` x calm; NaN: not up to the largest
    speed flown (`max_speed_m_s`). `incomplete`: "above" (the stated rule) or "excluded" (the check of how much
    the incomplete flights decide)."""
    if incomplete not in INCOMPLETE:
        raise ValueError(f"incomplete = {incomplete!r}: accepted: {', '.join(INCOMPLETE)}")
    rows = []
    diameters = sorted(flights["fan_outlet_diameter_m"].dropna().unique())
    for alg in algorithms:
        a = flights[flights["algorithm"] == alg]
        calm = a[(a["fan_outlet_speed_m_s"] == 0) & a["completed"]]
        calm_err = float(calm["fan_zone_mean_error_m"].median()) if len(calm) else math.nan
        calm_ev = float(calm["events_per_follower"].median()) if len(calm) else math.nan
        for d in diameters:
            fd = a[(a["fan_outlet_diameter_m"] == d) & (a["fan_outlet_speed_m_s"] > 0)]
            speeds = sorted(fd["fan_outlet_speed_m_s"].unique())
            limits = {"error_over_relative": ("fan_zone_mean_error_m", relative * calm_err),
                      "error_over_absolute": ("fan_zone_mean_error_m", absolute_m),
                      "events_over_relative": ("events_per_follower", relative * calm_ev)}
            row = {"algorithm": alg, "fan_outlet_diameter_m": d, "calm_flights": len(calm),
                   "calm_fan_zone_mean_error_m": calm_err, "calm_events_per_follower": calm_ev,
                   "relative_limit": relative, "absolute_limit_m": absolute_m,
                   "max_speed_m_s": max(speeds) if speeds else math.nan}
            for name, (metric, limit) in limits.items():
                row[f"speed_{name}_m_s"] = next(
                    (s for s in speeds
                     if _degraded_median(fd[fd["fan_outlet_speed_m_s"] == s], metric, incomplete) > limit),
                    math.nan)
            rows.append(row)
    return pd.DataFrame(rows)


def _first(a: float, b: float) -> str:
    """Which of two onset speeds comes first (NaN: never, within the speeds flown)."""
    a, b = (math.inf if np.isnan(x) else x for x in (a, b))
    if a == b:
        return "neither" if math.isinf(a) else "same"
    return "a" if a < b else "b"


def fan_verdict(onsets: pd.DataFrame) -> tuple[str, list[str]]:
    """Does Alg 37 degrade first? The answer ("yes", "no", "neither", "mixed") on the absolute criterion for
    every outlet diameter, and one line per diameter and criterion with the numbers."""
    if not {"proposed", "alg37"} <= set(onsets["algorithm"]):
        return "n/a", ["The verdict needs both the proposed law and Alg 37."]
    lines, answers = [], []
    names = {"error_over_absolute": f"fan-zone error above {onsets['absolute_limit_m'].iloc[0]:g} m",
             "error_over_relative": f"fan-zone error above {onsets['relative_limit'].iloc[0]:g} x calm",
             "events_over_relative": f"events above {onsets['relative_limit'].iloc[0]:g} x calm"}
    for d in sorted(onsets["fan_outlet_diameter_m"].unique()):
        o = onsets[onsets["fan_outlet_diameter_m"] == d].set_index("algorithm")
        top = o["max_speed_m_s"].max()
        for crit, name in names.items():
            col = f"speed_{crit}_m_s"
            a, p = o.loc["alg37", col], o.loc["proposed", col]
            first = _first(a, p)
            say = {"a": "Alg 37 first", "b": "the proposed law first", "same": "both at the same outlet speed",
                   "neither": f"neither up to {top:g} m/s"}[first]
            at = ", ".join(f"{LABELS.get(k, k)} at {'-' if np.isnan(v) else f'{v:g} m/s'}"
                           for k, v in (("alg37", a), ("proposed", p)))
            lines.append(f"- outlet {d:g} m, {name}: **{say}** ({at})")
            if crit == "error_over_absolute":
                answers.append(first)
    if all(x == "a" for x in answers):
        answer = "yes"
    elif all(x == "b" for x in answers):
        answer = "no"
    elif all(x == "neither" for x in answers):
        answer = "neither"
    else:
        answer = "mixed"
    return answer, lines


def fan_figure(flights: pd.DataFrame, onsets: pd.DataFrame, algorithms: list[str], out: Path) -> Path:
    """Fan-zone error, mean error and events per follower against outlet speed: one line (medians over the
    completed repeats) per law and outlet diameter, each flight a dot (x: did not complete), the limits dotted."""
    from matplotlib.ticker import FuncFormatter

    from analysis.figures import new_figure, save_png

    metrics = ("fan_zone_mean_error_m", "mean_consensus_error_m", "events_per_follower")
    fig = new_figure(12.0, 4.0)
    axes = fig.subplots(1, len(metrics))
    diameters = sorted(flights["fan_outlet_diameter_m"].dropna().unique())
    width = max(0.15, 0.04 * float(flights["fan_outlet_speed_m_s"].max() or 1.0))
    for ax, metric in zip(axes, metrics):
        for alg in algorithms:
            c = COLORS.get(alg, "0.5")
            a = flights[flights["algorithm"] == alg]
            calm = a[a["fan_outlet_speed_m_s"] == 0]
            calm_med = float(calm.loc[calm["completed"], metric].median()) if len(calm) else math.nan
            for k, d in enumerate(diameters):
                fd = a[a["fan_outlet_diameter_m"] == d]
                dx = (k - (len(diameters) - 1) / 2) * width
                med = fd[fd["completed"]].groupby("fan_outlet_speed_m_s")[metric].median()
                x = np.concatenate(([0.0], med.index.to_numpy(float))) if len(calm) else med.index.to_numpy(float)
                y = np.concatenate(([calm_med], med.to_numpy(float))) if len(calm) else med.to_numpy(float)
                ax.plot(x + dx, y, DIAMETER_STYLES[k % len(DIAMETER_STYLES)], color=c, lw=1.3, marker="o", ms=3,
                        label=f"{LABELS.get(alg, alg)}, outlet {d:g} m")
                for done, mk in ((True, "."), (False, "x")):
                    pts = fd[fd["completed"] == done]
                    ax.plot(pts["fan_outlet_speed_m_s"] + dx, pts[metric], mk, color=c, ms=5 if done else 6,
                            alpha=0.55, ls="none")
            for done, mk in ((True, "."), (False, "x")):
                pts = calm[calm["completed"] == done]
                ax.plot(np.zeros(len(pts)), pts[metric], mk, color=c, ms=5, alpha=0.55, ls="none")
            if metric == "fan_zone_mean_error_m" and np.isfinite(calm_med):
                ax.axhline(FAN_RELATIVE_LIMIT * calm_med, color=c, ls=":", lw=0.9)
        if metric == "fan_zone_mean_error_m":
            ax.axhline(FAN_ABSOLUTE_LIMIT_M, color="k", ls=":", lw=0.9)
            ax.text(0.01, FAN_ABSOLUTE_LIMIT_M, f" {FAN_ABSOLUTE_LIMIT_M:g} m", fontsize=7, va="bottom",
                    transform=ax.get_yaxis_transform())
        if metric != "events_per_follower":
            ax.set_yscale("log")
            for axis_set in (ax.yaxis.set_major_formatter, ax.yaxis.set_minor_formatter):
                axis_set(FuncFormatter(lambda y, _: f"{y:g}"))
        ax.set_xlabel("fan outlet speed (m/s; 0 = calm air)")
        ax.set_ylabel(FAN_METRICS[metric])
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Fan strength: medians over repeats (lines; dots: flights, x: did not complete); dotted: "
                 f"{FAN_ABSOLUTE_LIMIT_M:g} m and {FAN_RELATIVE_LIMIT:g} x each law's calm-air fan-zone error",
                 fontsize=9)
    fig.subplots_adjust(left=0.06, right=0.99, bottom=0.13, top=0.9, wspace=0.28)
    path = out / "fan_study.png"
    save_png(fig, path)
    return path


def fan_report(rows: pd.DataFrame, algorithms: list[str], out: Path, *, plots: bool = True,
               run_dir: Path | None = None) -> list[str]:
    """A fan study's tables (fan_flights.csv, fan_summary.csv, fan_onsets.csv), figure and report section."""
    flights = fan_flights(rows, run_dir)
    table = fan_summary(flights, algorithms)
    onsets = fan_onsets(flights, algorithms)
    answer, verdict = fan_verdict(onsets)
    check, check_lines = fan_verdict(fan_onsets(flights, algorithms, incomplete="excluded"))
    n_incomplete = int((~flights["completed"]).sum())
    flights.to_csv(out / "fan_flights.csv", index=False, float_format="%.5g")
    table.to_csv(out / "fan_summary.csv", index=False, float_format="%.5g")
    onsets.to_csv(out / "fan_onsets.csv", index=False, float_format="%.5g")
    if plots:
        fan_figure(flights, onsets, algorithms, out)
    say = {"yes": "**Yes**: Alg 37's fan-zone error passes the absolute limit at a lower outlet speed than the "
                  "proposed law's, for every outlet diameter.",
           "no": "**No**: the proposed law's fan-zone error passes the absolute limit first, for every outlet "
                 "diameter.",
           "neither": "**Neither** law's fan-zone error passes the absolute limit at the outlet speeds flown.",
           "mixed": "**Mixed**: which law passes the absolute limit first depends on the outlet diameter (or they "
                    "pass it together).",
           "n/a": "No verdict."}[answer]
    shown = table.rename(columns={"fan_outlet_speed_m_s": "outlet m/s", "fan_outlet_diameter_m": "outlet m",
                                  **{f"{m}_median": f"{n} (median)" for m, n in FAN_METRICS.items()}})
    shown["outlet m"] = shown["outlet m"].map(lambda d: "calm" if np.isnan(d) else f"{d:g}")
    shown["algorithm"] = shown["algorithm"].map(lambda a: LABELS.get(a, a))
    ons = onsets.assign(algorithm=onsets["algorithm"].map(lambda a: LABELS.get(a, a)))[
        ["algorithm", "fan_outlet_diameter_m", "calm_flights", "calm_fan_zone_mean_error_m",
         "calm_events_per_follower", "speed_error_over_relative_m_s", "speed_error_over_absolute_m_s",
         "speed_events_over_relative_m_s", "max_speed_m_s"]].rename(columns={
             "fan_outlet_diameter_m": "outlet m", "calm_fan_zone_mean_error_m": "calm fan-zone error m",
             "calm_events_per_follower": "calm events", "calm_flights": "calm flights",
             "speed_error_over_relative_m_s": f"error > {FAN_RELATIVE_LIMIT:g} x calm at m/s",
             "speed_error_over_absolute_m_s": f"error > {FAN_ABSOLUTE_LIMIT_M:g} m at m/s",
             "speed_events_over_relative_m_s": f"events > {FAN_RELATIVE_LIMIT:g} x calm at m/s",
             "max_speed_m_s": "fastest flown m/s"})
    lines = ["## Fan strength", "",
             ("Per flight: the mean over followers of each statistic (the max error: the worst follower's); per "
              "(outlet speed, outlet diameter, algorithm): the median over the completed repeats. At outlet speed 0 "
              "(calm air) the outlet size means nothing: every calm flight is one reference. fan_flights.csv holds "
              "every flight."), "", markdown_table(shown), "",
             "### Where each law degrades", "",
             (f"The lowest outlet speed at which the median over repeats of a law's fan-zone error exceeds "
              f"{FAN_RELATIVE_LIMIT:g} x its calm-air value, or {FAN_ABSOLUTE_LIMIT_M:g} m, and its events "
              f"{FAN_RELATIVE_LIMIT:g} x calm (a flight that did not complete counts as above every limit; empty: "
              "not up to the fastest outlet flown). The limits were stated in the study file before the run."), "",
             markdown_table(ons), "",
             "### Does Alg 37 become unacceptably high first?", "", say, "", *verdict, ""]
    if n_incomplete:
        lines += [f"{n_incomplete} flight(s) did not complete (below). With them left out instead of counted as "
                  f"above every limit, the answer is **{check}**:", "", *check_lines, ""]
    if "skipped_tick_share" in flights and flights["skipped_tick_share"].notna().any():
        share = flights.groupby("algorithm")["skipped_tick_share"]
        lines += ["Ticks the ground station skipped (outcome.json, `skipped_tick_share` in fan_flights.csv): "
                  + "; ".join(f"{LABELS.get(a, a)} median {100 * share.median()[a]:.1f} %, max "
                              f"{100 * share.max()[a]:.1f} %" for a in algorithms if a in share.groups) + ".", ""]
    if plots:
        lines += ["![fan study](fan_study.png)", ""]
    return lines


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
