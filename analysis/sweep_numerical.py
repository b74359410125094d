"""The report of a numerical Monte Carlo sweep (`etasmc-sitl sweep` of a numerical study): distributions,
head-to-head shares, parameter effects. `write_numerical_report` is called by `analysis.sweep_report`.

Per scenario and algorithm, two numbers: events per follower (the scenario's events summed over its followers,
divided by N, so that follower counts compare) and the mean consensus error (the mean over followers of the
time mean of |xt_i|, Table 1's measure). From them:
- distribution.csv: per algorithm, 5 %, median and 95 % (and mean) of both;
- head_to_head.csv: for every two algorithms (in the registry's order), the share of scenarios in which the
  first beats the second on events, on error, and on both (the paper's claim), with the share in which the
  paper's whole ordering (`registry.claimed_ordering`) holds;
- parameter_effects.csv: the same medians and shares per value (or quantile bin) of each varied parameter;
- per_scenario.csv: the two numbers (and the worst follower's error) per scenario and algorithm, with the
  varied parameters;
- distributions.png (violin + box per algorithm), parameter_effects.png (one column per varied parameter),
  report.md (the numbers and the answer they give; nothing is tuned to make one law win).
"""

from __future__ import annotations

import functools
import json
import operator
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.markdown import markdown_table
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.sweep import STAT_COLUMNS

METRICS = {"events_per_follower": "events per follower", "mean_consensus_error_m": "mean consensus error (m)"}
# the paper's claim is first of all the proposed law against the next law of its ordering (Alg 37)
LEAD, RIVAL = registry.claimed_ordering()[:2]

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
    """Per scenario: does each algorithm beat each later one (in the registry's order: the proposed law first)
    on events (fewer), error (lower), both; and, with every law of the paper's claim, does its whole ordering
    (proposed better than Alg 37 better than Alg 27 on both) hold."""
    w = wide(ps)
    out = pd.DataFrame(index=w.index)
    algs = registry.in_registry_order(algorithms)
    pairs = [(a, b) for k, a in enumerate(algs) for b in algs[k + 1:]]
    for a, b in pairs:
        ev = w[f"events_per_follower_{a}"] < w[f"events_per_follower_{b}"]
        er = w[f"mean_consensus_error_m_{a}"] < w[f"mean_consensus_error_m_{b}"]
        out[f"{a}_vs_{b}_events"], out[f"{a}_vs_{b}_error"], out[f"{a}_vs_{b}_both"] = ev, er, ev & er
    claim = registry.claimed_ordering()
    if set(claim) <= set(algorithms):
        out["paper_ordering"] = functools.reduce(operator.and_, [out[f"{a}_vs_{b}_both"]
                                                                 for a, b in zip(claim, claim[1:])])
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
    from analysis.plotting import new_figure, save_png

    fig = new_figure(9.0, 3.8)
    axes = fig.subplots(1, 2)
    for ax, (metric, label) in zip(axes, METRICS.items()):
        data = [ps.loc[ps["algorithm"] == a, metric].to_numpy(float) for a in algorithms]
        if metric == "mean_consensus_error_m":
            data = [np.log10(d) for d in data]
            label = "log10 " + label
        parts = ax.violinplot(data, showextrema=False, widths=0.8)
        for body, alg in zip(parts["bodies"], algorithms):
            body.set_facecolor(registry.colour(alg))
            body.set_alpha(0.35)
        ax.boxplot(data, widths=0.18, whis=(5, 95), showfliers=False, medianprops={"color": "k"})
        ax.set_xticks(range(1, len(algorithms) + 1), [registry.label(a) for a in algorithms])
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, axis="y")
    fig.suptitle(f"Per-scenario distributions over {ps['scenario'].nunique()} scenarios "
                 "(violin; box: quartiles, whiskers 5-95 %)", fontsize=10)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.1, top=0.88, wspace=0.28)
    path = out / "distributions.png"
    save_png(fig, path)
    return path


def effects_figure(effects: pd.DataFrame, params: list[str], algorithms: list[str], out: Path) -> Path:
    from analysis.plotting import new_figure, save_png

    ncol = max(1, len(params))
    fig = new_figure(2.6 * ncol + 0.6, 7.2)
    axes = np.atleast_2d(fig.subplots(3, ncol, squeeze=False))
    pair, rival = f"share_{LEAD}_vs_{RIVAL}", registry.label(RIVAL)
    share_names = {f"{pair}_events": f"fewer events than {rival}", f"{pair}_error": f"lower error than {rival}",
                   f"{pair}_both": "both", "share_paper_ordering": "paper's full ordering"}
    share_cols = [c for c in share_names if c in effects]
    for j, p in enumerate(params):
        e = effects[effects["parameter"] == p].sort_values("level")
        x = e["level"].to_numpy(float)
        for i, metric in enumerate(METRICS):
            ax = axes[i, j]
            for alg in algorithms:
                c = registry.colour(alg)
                ax.plot(x, e[f"{alg}_{metric}_median"], "o-", color=c, ms=3, lw=1, label=registry.label(alg))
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
            ax.set_ylabel(f"share: {registry.label(LEAD)} ...", fontsize=8)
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


def _share(row, metric: str) -> float:
    """A parameter-effects row's share of scenarios in which LEAD beats RIVAL on `metric`."""
    return getattr(row, f"share_{LEAD}_vs_{RIVAL}_{metric}")


def answer_on_D(effects: pd.DataFrame) -> list[str]:
    """The D question: per level of Alg 37's D factor, who wins; where the paper's claim stops holding."""
    e = effects[effects["parameter"] == "alg37_D_factor"].sort_values("level")
    both = f"share_{LEAD}_vs_{RIVAL}_both"
    if e.empty or both not in e:
        return []
    holds = e[e[both] >= 0.5]["level"].to_numpy()
    fails = e[e[both] < 0.5]["level"].to_numpy()
    lead, rival = registry.label(LEAD), registry.label(RIVAL)
    lines = []
    for r in e.itertuples():
        med = {(a, m): getattr(r, f"{a}_{m}_median") for a in (LEAD, RIVAL) for m in METRICS}
        lines.append(f"- D = {r.level:g} x max |d|: the {lead} law beats {rival} on events in "
                     f"{_pct(_share(r, 'events'))}, on error in {_pct(_share(r, 'error'))}, "
                     f"on both in **{_pct(_share(r, 'both'))}** of {r.scenarios} scenarios "
                     f"({rival} median: {med[(RIVAL, 'events_per_follower')]:.0f} events per follower, error "
                     f"{med[(RIVAL, 'mean_consensus_error_m')]:.4f} m; {lead}: "
                     f"{med[(LEAD, 'events_per_follower')]:.0f}, {med[(LEAD, 'mean_consensus_error_m')]:.4f} m)")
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
    lead, rival = registry.label(LEAD), registry.label(RIVAL)
    lines = [f"# Sweep report: `{manifest.get('name', 'study')}`", "",
             f"{n} scenarios{'' if n == total else f' of {total} (the run is incomplete)'}, algorithms: "
             f"{', '.join(registry.label(a) for a in algorithms)}; study seed {manifest.get('seed')}. "
             "Per scenario: events per follower (summed over followers / N) and the mean consensus error "
             "(mean over followers of the time mean of |xt_i|, Table 1's measure). Varied: "
             + (", ".join(PARAM_LABELS.get(p, p) for p in params) or "nothing") + ".", ""]

    comp_share = {(r.winner, r.loser, r.metric): r.share for r in h2h.itertuples()}
    lines += ["## Answer", ""]
    if (LEAD, RIVAL, "both") in comp_share:
        ev, er, both = (comp_share[(LEAD, RIVAL, m)] for m in ("events", "error", "both"))
        lines.append(f"Over all scenarios, the {lead} law fires fewer events than {rival} in **{_pct(ev)}**, has the "
                     f"lower mean consensus error in **{_pct(er)}**, and both (the paper's claim) in "
                     f"**{_pct(both)}**.")
        if ("all", "", "paper ordering") in comp_share:
            claim = registry.claimed_ordering()
            later = [comp_share.get((claim[1], claim[2], m), np.nan) for m in ("events", "error")]
            lines.append(f"{rival} beats {registry.label(claim[2])} on events in {_pct(later[0])} and on error in "
                         f"{_pct(later[1])}; the paper's whole ordering ("
                         + " < ".join(registry.label(a) for a in claim) + " on both) holds in "
                         f"**{_pct(comp_share[('all', '', 'paper ordering')])}**.")
        lines.append("")
        d_lines = answer_on_D(effects)
        if d_lines:
            lines += [f"How wrong may {rival}'s D be? " + d_lines[0], ""] + d_lines[2:] + [""]
    lines += ["## Distributions (per scenario)", "", markdown_table(dist.assign(
        algorithm=dist["algorithm"].map(registry.label), metric=dist["metric"].map(METRICS))), "",
              "![distributions](distributions.png)", "",
              "## Head to head: share of scenarios", "", markdown_table(h2h.assign(
                  winner=h2h["winner"].map(registry.label), loser=h2h["loser"].map(registry.label))), ""]
    lines += ["## Effect of each varied parameter", "",
              ("Medians per value (or per quantile bin, labelled by its median) and the share of those scenarios "
               f"in which the {lead} law beats {rival} on both metrics."), "",
              "![parameter effects](parameter_effects.png)", ""]
    for p in params:
        e = effects[effects["parameter"] == p]
        cols = {"level": PARAM_LABELS.get(p, p), "scenarios": "scenarios"}
        for alg in algorithms:
            cols[f"{alg}_events_per_follower_median"] = f"{registry.label(alg)} events"
            cols[f"{alg}_mean_consensus_error_m_median"] = f"{registry.label(alg)} error m"
        for c, name in ((f"share_{LEAD}_vs_{RIVAL}_both", f"{lead} beats {rival} (both)"),
                        ("share_paper_ordering", "paper ordering")):
            if c in e:
                cols[c] = name
        lines += [f"### {PARAM_LABELS.get(p, p)}", "", markdown_table(e[list(cols)].rename(columns=cols)), ""]
    lines += ["## The study", "", "```toml", study_text.strip(), "```", ""]
    return "\n".join(lines)


def write_numerical_report(rows: pd.DataFrame, manifest: dict, out: Path, *, plots: bool = True,
                           study_text: str = "") -> Path:
    """A numerical sweep's CSVs, PNGs and report.md from its rows, into `out`; returns report.md."""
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
    (out / "report.md").write_text(report(ps, dist, h2h, effects, params, algorithms, manifest, study_text))
    (out / "summary.json").write_text(json.dumps(
        {"scenarios": int(ps["scenario"].nunique()), "algorithms": algorithms, "varied": params,
         "head_to_head": h2h.to_dict(orient="records")}, indent=1))
    return out / "report.md"
