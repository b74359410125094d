"""Compare flight runs (SITL or real): the Table 1 statistics per algorithm and follower, messages
sent, error in the fan zone, a Markdown report and the paper's experiment figures (Figs. 15-20,
`analysis.flight_figures`); the proposed law against the baseline the paper flew (the registry's
`flight_baseline`, Alg 37). A run that flew one law alone gets that law's own report: its figures and a written
summary of its events, errors, fan-zone error and observer, with nothing compared.

Reads run folders only (records.parquet/, mission.toml, summary.csv, events.csv; truth-ALG.csv, sim-ALG.json
and wind-ALG.csv of SITL runs for the observer's diagnostics and the wind).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.markdown import markdown_table
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.flight import (SUMMARY_COLUMNS, flight_summary, read_mission, read_records, read_summary,
                                      read_truth, truth_path)

PROPOSED = registry.proposed_law().name
BASELINE = registry.flight_baseline().name


def observer_diagnostics(run_dir: Path, records: pd.DataFrame, mission: dict,
                         truth: pd.DataFrame | None = None) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """(observer_tracking rows, d_wind per truth row, a note) of the proposed law's flight in a SITL run
    folder: the recorded dh against the wind-induced disturbance the simulator applied (runlog.observer).
    Empty frames and the reason when the run cannot say (a real flight, a calm or kinematic simulator).
    `truth`: the proposed flight's truth CSV if the caller has read it already."""
    import json

    from etasmc_sitl.runlog.observer import observer_tracking, wind_disturbance

    empty = pd.DataFrame()
    if PROPOSED not in set(records.get("algorithm", [])):
        return empty, empty, "no proposed-law flight"
    truth_file, sim_file = truth_path(Path(run_dir), PROPOSED), Path(run_dir) / f"sim-{PROPOSED}.json"
    if not truth_file.is_file() or not sim_file.is_file():
        return empty, empty, "no simulator truth (a real flight, or the simulator's record is missing)"
    response = json.loads(sim_file.read_text()).get("wind_response")
    if not response:
        return empty, empty, ("the simulator's record has no wind response (no wind table, a kinematic model, "
                              "or an older run)")
    d_wind = wind_disturbance(read_truth(truth_file) if truth is None else truth, response)
    return observer_tracking(records, d_wind, algorithm=PROPOSED), d_wind, ""


def load_run(run_dir: Path) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """(records, summary, mission as a dict) of one run folder."""
    run_dir = Path(run_dir)
    if not (run_dir / "records.parquet").is_dir():
        raise ConfigError(f"{run_dir}: not a flight run folder (no records.parquet/); expected the --out of "
                          "`etasmc-sitl fly`")
    records = read_records(run_dir)
    mission = read_mission(run_dir)
    if (run_dir / "summary.csv").is_file():
        summary = read_summary(run_dir)
    else:  # an interrupted run: rebuild from what was recorded
        summary = flight_summary(records, None, mission.get("fan_zone") or None)
    return records, summary, mission


def comparison(run_dirs: list[Path]) -> pd.DataFrame:
    """One row per (run, algorithm, follower) with SUMMARY_COLUMNS, plus the error ratio to the baseline
    (`error_vs_alg37`) in the same run."""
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
    df[f"error_vs_{BASELINE}"] = [row / base.get(k, math.nan) for row, k in zip(df["mean_consensus_error_m"], key)]
    return df


def verdicts(df: pd.DataFrame) -> pd.DataFrame:
    """Per run: is the proposed law's mean consensus error below the baseline's (Alg 37) for every follower?"""
    rows = []
    for run, g in df.groupby("run", sort=False):
        p = g[g["algorithm"] == PROPOSED].set_index("follower")
        b = g[g["algorithm"] == BASELINE].set_index("follower")
        if p.empty or b.empty:
            continue
        common = p.index.intersection(b.index)
        better = (p.loc[common, "mean_consensus_error_m"] < b.loc[common, "mean_consensus_error_m"])
        rows.append({"run": run, "mission": g["mission"].iloc[0], "followers": len(common),
                     f"{PROPOSED}_better_for": int(better.sum()), "every_follower": bool(better.all()),
                     f"{PROPOSED}_events": int(p["events"].sum()), f"{BASELINE}_events": int(b["events"].sum()),
                     f"{PROPOSED}_messages": p["setpoint_messages"].sum(),
                     f"{BASELINE}_messages": b["setpoint_messages"].sum(),
                     f"{PROPOSED}_mean_error_m": float(p["mean_consensus_error_m"].mean()),
                     f"{BASELINE}_mean_error_m": float(b["mean_consensus_error_m"].mean())})
    return pd.DataFrame(rows)


def measured_disturbance(records: pd.DataFrame) -> pd.DataFrame:
    """The follower's effective disturbance as flown, d = v - u (velocity achieved minus commanded,
    paper frame): what the observer estimates and what Alg 37's bound D must cover."""
    out = []
    for (alg, f), g in records.groupby(["algorithm", "follower"]):
        d = np.stack([g[f"vel_{c}_m_s"] - g[f"cmd_{c}_m_s"] for c in "xyz"], axis=1)
        n = np.linalg.norm(d, axis=1)
        out.append({"algorithm": alg, "follower": f, "max_disturbance_m_s": float(n.max()),
                    "p95_disturbance_m_s": float(np.percentile(n, 95))})
    return pd.DataFrame(out)


def by_mission(df: pd.DataFrame) -> pd.DataFrame:
    """One row per (mission, algorithm, follower): the mean over the runs of that mission of events, messages,
    mean, max and fan-zone error (`runs` says how many)."""
    cols = ["events", "setpoint_messages", "mean_consensus_error_m", "max_consensus_error_m", "fan_zone_mean_error_m"]
    g = df.groupby(["mission", "algorithm", "follower"], sort=False)
    out = g[cols].mean().reset_index()
    out.insert(3, "runs", g.size().to_numpy())
    return out


def mission_differences(df: pd.DataFrame) -> pd.DataFrame:
    """Each mission against the first one (the reference, e.g. fan on against fan off): per algorithm and
    follower, the change in events, mean error and fan-zone error. Empty with a single mission."""
    m = by_mission(df)
    missions = list(dict.fromkeys(m["mission"]))
    if len(missions) < 2:
        return pd.DataFrame()
    ref = m[m["mission"] == missions[0]].set_index(["algorithm", "follower"])
    rows = []
    for other in missions[1:]:
        o = m[m["mission"] == other].set_index(["algorithm", "follower"])
        for key in o.index.intersection(ref.index):
            a, b = ref.loc[key], o.loc[key]
            rows.append({"mission": other, "against": missions[0], "algorithm": key[0], "follower": key[1],
                         "events": b["events"], "events_change": b["events"] - a["events"],
                         "mean_error_m": b["mean_consensus_error_m"],
                         "mean_error_change_m": b["mean_consensus_error_m"] - a["mean_consensus_error_m"],
                         "fan_zone_error_m": b["fan_zone_mean_error_m"],
                         "fan_zone_error_change_m": b["fan_zone_mean_error_m"] - a["fan_zone_mean_error_m"]})
    return pd.DataFrame(rows)


def verdict_text(df: pd.DataFrame) -> list[str]:
    """The written verdict, from the numbers: per mission that flew both laws, the proposed law against Alg 37
    (followers where it is lower, mean and fan-zone errors, events) and, with several missions, what the
    difference of mission does to each law; no line for a mission of one law (`single_law_text`)."""
    lines = []
    base = registry.label(BASELINE)
    m = by_mission(df)
    for mission, g in m.groupby("mission", sort=False):
        p, b = g[g["algorithm"] == PROPOSED].set_index("follower"), g[g["algorithm"] == BASELINE].set_index("follower")
        if p.empty or b.empty:
            continue
        common = p.index.intersection(b.index)
        lower = int((p.loc[common, "mean_consensus_error_m"] < b.loc[common, "mean_consensus_error_m"]).sum())
        pe, be = p["mean_consensus_error_m"].mean(), b["mean_consensus_error_m"].mean()
        pz, bz = p["fan_zone_mean_error_m"].mean(), b["fan_zone_mean_error_m"].mean()
        pv, bv = p["events"].sum(), b["events"].sum()
        runs = int(g["runs"].max())
        zone = (f" In the fan zone the proposed law's mean error is {pz:.3f} m against {base}'s {bz:.3f} m "
                f"({_pct(pz, bz)}), lower for {int((p.loc[common, 'fan_zone_mean_error_m'] < b.loc[common, 'fan_zone_mean_error_m']).sum())} "
                f"of {len(common)} followers." if np.isfinite(pz) and np.isfinite(bz) else
                " No follower entered the fan zone (or the mission has none).")
        lines.append(f"- **{mission}** ({runs} run{'s' if runs > 1 else ''}): the proposed law's mean consensus error "
                     f"is lower than {base}'s for {lower} of {len(common)} followers ({pe:.3f} m against {be:.3f} m "
                     f"on average, {_pct(pe, be)}), with {pv:.0f} events against {bv:.0f} ({_pct(pv, bv)})." + zone)
    d = mission_differences(df)
    if not d.empty:
        for (other, ref, alg), g in d.groupby(["mission", "against", "algorithm"], sort=False):
            z = g["fan_zone_error_change_m"]
            lines.append(f"- **{other} against {ref}**, {registry.label(alg)}: mean error changes by "
                         f"{g['mean_error_change_m'].mean():+.3f} m on average over the followers, the fan-zone "
                         f"error by {z.mean():+.3f} m, events by {g['events_change'].sum():+.0f}.")
    return lines


def single_law_text(df: pd.DataFrame, tracking: pd.DataFrame, fan_zones: dict[str, bool]) -> list[str]:
    """The written summary of each law a mission's runs flew without the other law of the comparison (the
    proposed law without Alg 37, or one of them alone), from the numbers: events and gaps, mean and largest
    consensus error, the fan-zone error (`fan_zones`: mission -> has it a fan zone) and, for a law with an
    observer, how it followed the wind-induced disturbance (`tracking`: observer_tracking rows with `run`)."""
    lines = []
    for mission, g in df.groupby("mission", sort=False):
        flown = registry.in_registry_order(sorted(set(g["algorithm"])))
        if PROPOSED in flown and BASELINE in flown:
            continue            # the verdict compares them
        for alg in flown:
            a = g[g["algorithm"] == alg]
            runs, followers = a["run"].nunique(), a["follower"].nunique()
            per_run = a.groupby("run")["events"].sum()
            events = (f"{int(per_run.iloc[0])} events" if runs == 1 else
                      f"{per_run.mean():.0f} events per run on average")
            text = (f"- **{mission}** ({runs} run{'s' if runs > 1 else ''}, {followers} followers), only "
                    f"{registry.title(alg)} flown: {events} ({_span(a['events'], '{:.0f}')} per follower"
                    f"{' and run' if runs > 1 else ''}), gaps between events from "
                    f"{_span(a['min_inter_event_s'], '{:.3g}', lowest=True)} to "
                    f"{_span(a['max_inter_event_s'], '{:.3g}', highest=True)} s; mean consensus error "
                    f"{_mean(a['mean_consensus_error_m'])} ({_span(a['mean_consensus_error_m'], '{:.3f}')} m per "
                    f"follower), the largest {_span(a['max_consensus_error_m'], '{:.3f}', highest=True)} m.")
            zone = a["fan_zone_mean_error_m"].dropna()
            if not fan_zones.get(mission):
                text += " The mission has no fan zone."
            elif zone.empty:
                text += " No follower entered the fan zone."
            else:
                text += (f" In the fan zone the mean error is {zone.mean():.3f} m ({_span(zone, '{:.3f}')} m; "
                         f"{zone.size} of {len(a)} followers{' and runs' if runs > 1 else ''} entered it).")
            if len(tracking):
                rows = tracking[tracking["run"].isin(a["run"]) & (tracking["algorithm"] == alg)]
                text += " " + _observer_summary(rows) if len(rows) else ""
            lines.append(text)
    return lines


def _observer_summary(rows: pd.DataFrame) -> str:
    """One sentence on observer_tracking rows: the correlation on each axis with wind, the axes without."""
    parts, calm = [], []
    for c in "xyz":
        corr = rows[f"corr_d_dh_{c}"].dropna()
        if not corr.empty:
            parts.append(f"corr {_span(corr, '{:.2f}')} on {c}")
        elif (rows[f"rms_d_{c}_m_s"] == 0).all():
            calm.append(c)
        else:
            parts.append(f"no correlation on {c} (dh constant)")
    if calm:
        parts.append(f"no wind on {', '.join(calm)}")
    return (f"Its observer against the wind-induced disturbance the simulator applied: {'; '.join(parts)}; mean "
            f"|d - dh| {_mean(rows['mean_abs_d_minus_dh_m_s'], unit='m/s')} against mean |d| "
            f"{_mean(rows['mean_abs_d_m_s'], unit='m/s')}.")


def _span(values: pd.Series, fmt: str, *, lowest: bool = False, highest: bool = False) -> str:
    """The range of the finite values, "a to b" (one value if they agree; only the lowest or the highest if
    asked), "n/a" if there is none."""
    v = values.dropna().astype(float)
    if v.empty:
        return "n/a"
    lo, hi = fmt.format(v.min()), fmt.format(v.max())
    if lowest or highest:
        return lo if lowest else hi
    return lo if lo == hi else f"{lo} to {hi}"


def _mean(values: pd.Series, unit: str = "m") -> str:
    v = values.dropna()
    return f"{v.mean():.3f} {unit}" if len(v) else "n/a"


def _pct(a: float, b: float) -> str:
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return "n/a"
    return f"{100.0 * (a - b) / b:+.0f} %"


def write_report(run_dirs: list[Path], out: Path, *, figures: bool = True, fmt: str = "png") -> Path:
    """comparison.csv, verdicts.csv, by_mission.csv, mission_differences.csv (with several missions), the
    figures (as `fmt`: png, svg or pdf) and report.md with numbered, captioned figures and a written verdict
    (the proposed law against Alg 37 where a mission flew both; a summary of each law a mission flew alone)."""
    if figures:
        from analysis.plotting import check_format

        check_format(fmt)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    df = comparison(run_dirs)
    df.to_csv(out / "comparison.csv", index=False)
    v = verdicts(df)
    v.to_csv(out / "verdicts.csv", index=False)
    bm = by_mission(df)
    bm.to_csv(out / "by_mission.csv", index=False)
    diff = mission_differences(df)
    if not diff.empty:
        diff.to_csv(out / "mission_differences.csv", index=False)
    flown = registry.in_registry_order(sorted(set(df["algorithm"])))
    both = bm.groupby("mission")["algorithm"].agg(lambda a: {PROPOSED, BASELINE} <= set(a))
    compared = bool(both.any())
    if not compared:     # no mission flew both laws: a report of each law flown, nothing to compare
        lines = [f"# Flight report: {', '.join(registry.title(a) for a in flown)}", "",
                 f"No mission here was flown with both {registry.title(PROPOSED)} and {registry.title(BASELINE)}: "
                 f"the report gives each law's own statistics, events, errors"
                 f"{' and observer' if PROPOSED in flown else ''}, and compares no two laws.", ""]
    else:
        lines = [f"# Flight comparison: {registry.title(PROPOSED)} vs {registry.title(BASELINE)}", ""]
    number = 0

    def figure_lines(fig) -> list[str]:
        nonlocal number
        number += 1
        paper = f" (paper {fig.paper})" if fig.paper else ""
        return [f"![Figure {number}]({fig.name})", "", f"*Figure {number}{paper}.* {fig.caption}", ""]

    missions = list(dict.fromkeys(df["mission"]))
    tracked: list[pd.DataFrame] = []
    fan_zones: dict[str, bool] = {}          # mission -> has it a fan zone
    for mission in missions:
        dirs = [d for d in run_dirs if df.loc[df["run"] == Path(d).name, "mission"].eq(mission).any()]
        lines += [f"## Mission {mission} ({len(dirs)} run{'s' if len(dirs) > 1 else ''})", ""]
        for d in dirs:
            records, _, m = load_run(d)
            fan_zones[mission] = fan_zones.get(mission, False) or bool(m.get("fan_zone"))
            lines += [f"### {Path(d).name}", "", m.get("description", ""), ""]
            wind = (m.get("sim") or {}).get("wind") or ""
            lines += [f"Wind: {Path(wind).name if wind else 'none (calm air)'}; fan zone (x, y box, m): "
                      f"{m.get('fan_zone') or 'none'}.", ""]
            lines += design_lines(records, m)
            sub = df[df["run"] == Path(d).name][SUMMARY_COLUMNS + [f"error_vs_{BASELINE}"]]
            if not sub[f"error_vs_{BASELINE}"].notna().any():      # the run has not flown both laws
                sub = sub.drop(columns=[f"error_vs_{BASELINE}"])
            lines += [markdown_table(sub), ""]
            d_wind = pd.DataFrame()
            truth = {alg: read_truth(f) for alg in records["algorithm"].unique()
                     if (f := truth_path(Path(d), alg)).is_file()} if not records.empty else {}
            if not records.empty:
                lines += ["Disturbance as flown (|v - u|, m/s):", "", markdown_table(measured_disturbance(records)), ""]
                tracking, d_wind, why = observer_diagnostics(Path(d), records, m, truth.get(PROPOSED))
                p = m.get(registry.law(PROPOSED).section) or {}
                if not tracking.empty:
                    tracking.insert(0, "run", Path(d).name)
                    tracked.append(tracking)
                    lines += [f"The proposed law's observer (`{p.get('observer', 'paper')}`) against the wind-induced "
                              "disturbance the simulator applied (the ground velocity the wind put on each vehicle "
                              "through its velocity loop, from the identified wind-step response; runlog.observer): "
                              "correlation and RMS residual per paper-frame axis over the law phase (no "
                              "correlation where the axis has no wind, rms_d 0, or dh is constant); "
                              "`observer_tracking.csv`:", "",
                              markdown_table(tracking.drop(columns=["run"])), ""]
                elif why:
                    lines += [f"Observer diagnostics: none ({why}).", ""]
            if figures and not records.empty:
                from analysis import flight_figures

                for fig in flight_figures.write_all(records, out, prefix=Path(d).name, mission=m, truth=truth,
                                                    run_dir=Path(d), fmt=fmt,
                                                    d_wind=d_wind if not d_wind.empty else None):
                    lines += figure_lines(fig)
    tracked_all = pd.concat(tracked, ignore_index=True) if tracked else pd.DataFrame()
    if tracked:
        from etasmc_sitl.runlog.observer import write_observer_tracking

        write_observer_tracking(tracked_all, out / "observer_tracking.csv")
    lines += ["## By mission", "", "Means over the runs of each mission.", "", markdown_table(bm), ""]
    if not diff.empty:
        lines += [f"## Missions compared (each against {missions[0]})", "", markdown_table(diff), ""]
    if figures:
        from analysis.flight_records import Figure_
        from analysis.plotting import save_figure, styled

        name = f"events_vs_error.{fmt}"
        with styled():
            save_figure(events_vs_error(df), out / name)
        zone = df["fan_zone_mean_error_m"].notna().any()
        lines += figure_lines(Figure_(
            name, "", "Events against mean consensus error (a) over the law phase"
            + (" and (b) inside the fan zone" if zone else "") + ", one point per UAV of every run; marker: "
            f"algorithm ({', '.join(registry.title(a) for a in flown)}), colour: mission."))
    if not v.empty:
        lines += ["## Verdicts", "", markdown_table(v), ""]
    written = verdict_text(df) + single_law_text(df, tracked_all, fan_zones)
    lines += ["## Verdict" if compared else "## Summary", ""]
    lines += (written or ["- No follower's statistics in these runs."]) + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path




def design_lines(records: pd.DataFrame, mission: dict) -> list[str]:
    """For each law flown whose design needs a bound D (Alg 37): the D its mission section states, and the
    gains the law used as its records carry them (K1 in `rho_m_s`, rho_b in `threshold_m_s`)."""
    out = []
    for alg in registry.in_registry_order(records["algorithm"].unique() if not records.empty else []):
        law = registry.known(alg)
        if law is None or not law.needs_disturbance_bound:
            continue
        g = records[records["algorithm"] == alg]
        D = (mission.get(law.section) or {}).get("disturbance_bound")
        stated = f"designed for D = {D} m/s" if D is not None else "(the run's mission states no D)"
        gains = []
        for name, col in (("K1", "rho_m_s"), ("rho_b", "threshold_m_s")):
            v = g[col] if col in g else pd.Series(dtype=float)
            gains.append(f"{name} = {float(v.median()):.3g}" if v.notna().any() else f"{name} not recorded")
        out += [f"{law.label} {stated}: {', '.join(gains)} (as flown).", ""]
    return out


def events_vs_error(df: pd.DataFrame):
    """Across runs: events (x) against mean consensus error (y), one point per (run, algorithm, UAV); marker
    per algorithm, colour per mission; the right panel the same against the fan-zone mean error."""
    from matplotlib import colormaps

    from analysis.plotting import new_figure, suptitle_within

    missions = list(dict.fromkeys(df["mission"]))
    cmap = colormaps["Dark2"]
    has_zone = "fan_zone_mean_error_m" in df and df["fan_zone_mean_error_m"].notna().any()
    rows = (df.groupby(["mission", "algorithm"]).ngroups + 1) // 2
    fig = new_figure(7.5 if has_zone else 4.6, 3.2 + 0.16 * rows, layout="constrained")  # labels kept on it
    axes = np.atleast_1d(fig.subplots(1, 2 if has_zone else 1, sharex=True, sharey=True))
    cols = ["mean_consensus_error_m"] + (["fan_zone_mean_error_m"] if has_zone else [])
    titles = {"mean_consensus_error_m": "(a) whole law phase", "fan_zone_mean_error_m": "(b) inside the fan zone"}
    for ax, col in zip(axes, cols):
        for (m, alg), g in df.groupby(["mission", "algorithm"], sort=False):
            law = registry.known(alg)
            ax.scatter(g["events"], g[col], marker=law.marker if law is not None else "^", s=22,
                       color=cmap(missions.index(m) % 8), edgecolor="k", linewidth=0.4,
                       label=f"{registry.title(alg)}, {m}")
        ax.set_xlabel("events per UAV")
        ax.set_title(y=1.0, loc="left", label=titles[col])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean |xt_i| (m)")
    axes[0].set_ylim(0, None)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=2, fontsize=6.5, frameon=False)
    suptitle_within(fig, "Events against consensus error, every UAV of every run")
    return fig
