"""The report of a SITL fan study (a SITL sweep with `[vary] fan_outlet_speed_m_s` / `fan_outlet_diameter_m`):
the rows' `wind` label `fan_12ms_1m` carries the outlet speed and diameter, `calm` is outlet speed 0. Per
(outlet speed, diameter, algorithm), the medians over repeats (fan_summary.csv), the outlet speed at which each
law degrades (fan_onsets.csv: its fan-zone error above FAN_RELATIVE_LIMIT x its calm-air value or above
FAN_ABSOLUTE_LIMIT_M, its events above FAN_RELATIVE_LIMIT x calm), the verdict on which of the proposed law
and the baseline the paper flew (Alg 37) degrades first, and fan_study.png (error and events against outlet
speed, one line per law and diameter, repeats as dots). `fan_report` is called by `analysis.sweep_sitl`.
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.markdown import markdown_table
from etasmc_sitl.laws import registry

PROPOSED, BASELINE = registry.proposed_law().name, registry.flight_baseline().name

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
    outlet), `fan_12ms_1m` -> (12, 1); anything else -> (nan, nan). A study's turbulence (`sweep.flights`) adds
    `_turbulence` to the label: `calm_turbulence` and `fan_12ms_1m_turbulence` read as calm and (12, 1)."""
    wind = wind.removesuffix("_turbulence")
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
    """Does the baseline (Alg 37) degrade first? The answer ("yes", "no", "neither", "mixed") on the absolute
    criterion for every outlet diameter, and one line per diameter and criterion with the numbers."""
    base = registry.label(BASELINE)
    present = set(onsets["algorithm"])
    if PROPOSED not in present or BASELINE not in present:
        return "n/a", [f"The verdict needs both the proposed law and {base}."]
    lines, answers = [], []
    names = {"error_over_absolute": f"fan-zone error above {onsets['absolute_limit_m'].iloc[0]:g} m",
             "error_over_relative": f"fan-zone error above {onsets['relative_limit'].iloc[0]:g} x calm",
             "events_over_relative": f"events above {onsets['relative_limit'].iloc[0]:g} x calm"}
    for d in sorted(onsets["fan_outlet_diameter_m"].unique()):
        o = onsets[onsets["fan_outlet_diameter_m"] == d].set_index("algorithm")
        top = o["max_speed_m_s"].max()
        for crit, name in names.items():
            col = f"speed_{crit}_m_s"
            a, p = o.loc[BASELINE, col], o.loc[PROPOSED, col]
            first = _first(a, p)
            say = {"a": f"{base} first", "b": "the proposed law first", "same": "both at the same outlet speed",
                   "neither": f"neither up to {top:g} m/s"}[first]
            at = ", ".join(f"{registry.label(k)} at {'-' if np.isnan(v) else f'{v:g} m/s'}"
                           for k, v in ((BASELINE, a), (PROPOSED, p)))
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

    from analysis.plotting import new_figure, save_png

    metrics = ("fan_zone_mean_error_m", "mean_consensus_error_m", "events_per_follower")
    fig = new_figure(12.0, 4.0)
    axes = fig.subplots(1, len(metrics))
    diameters = sorted(flights["fan_outlet_diameter_m"].dropna().unique())
    width = max(0.15, 0.04 * float(flights["fan_outlet_speed_m_s"].max() or 1.0))
    for ax, metric in zip(axes, metrics):
        for alg in algorithms:
            c = registry.colour(alg)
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
                        label=f"{registry.label(alg)}, outlet {d:g} m")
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
    base = registry.label(BASELINE)
    say = {"yes": f"**Yes**: {base}'s fan-zone error passes the absolute limit at a lower outlet speed than the "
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
    shown["algorithm"] = shown["algorithm"].map(registry.label)
    ons = onsets.assign(algorithm=onsets["algorithm"].map(registry.label))[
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
             f"### Does {base} become unacceptably high first?", "", say, "", *verdict, ""]
    if n_incomplete:
        lines += [f"{n_incomplete} flight(s) did not complete (below). With them left out instead of counted as "
                  f"above every limit, the answer is **{check}**:", "", *check_lines, ""]
    if "skipped_tick_share" in flights and flights["skipped_tick_share"].notna().any():
        share = flights.groupby("algorithm")["skipped_tick_share"]
        lines += ["Ticks the ground station skipped (outcome.json, `skipped_tick_share` in fan_flights.csv): "
                  + "; ".join(f"{registry.label(a)} median {100 * share.median()[a]:.1f} %, max "
                              f"{100 * share.max()[a]:.1f} %" for a in algorithms if a in share.groups) + ".", ""]
    if plots:
        lines += ["![fan study](fan_study.png)", "", fan_caption(flights, algorithms), ""]
    return lines


def fan_caption(flights: pd.DataFrame, algorithms: list[str]) -> str:
    """The caption of fan_study.png, with the numbers it shows named by their files."""
    diameters = sorted(flights["fan_outlet_diameter_m"].dropna().unique())
    styles = {"-": "solid", "--": "dashed", ":": "dotted", "-.": "dash-dotted"}
    lines_for = ", ".join(f"{styles.get(DIAMETER_STYLES[k % len(DIAMETER_STYLES)], '?')} the {d:g} m outlet"
                          for k, d in enumerate(diameters))
    laws = ", ".join(f"{registry.label(a)} {registry.colour(a).removeprefix('tab:')}" for a in algorithms)
    return (f"*Figure 1 (fan_study.png): against the fan's outlet speed (0 = calm air), left the fan-zone mean "
            f"consensus error (log scale), middle the mean consensus error (log scale), right the events per "
            f"follower; each law one colour ({laws}), {lines_for}; lines: medians over the completed repeats, dots: "
            f"single flights, x: flights that did not complete. Dotted: the {FAN_ABSOLUTE_LIMIT_M:g} m limit "
            f"(black) and {FAN_RELATIVE_LIMIT:g} x each law's calm-air fan-zone error (its colour). The medians "
            "are fan_summary.csv, the onsets fan_onsets.csv, every dot a row of fan_flights.csv.*")
