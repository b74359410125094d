"""Compare flight runs (SITL or real): the Table 1 statistics per algorithm and follower, messages
sent, error in the fan zone, a Markdown report and the paper's experiment figures (Figs. 15-20).

Reads run folders only (records.parquet/, mission.toml, summary.csv, events.csv; truth-ALG.csv and
sim-ALG.json of SITL runs for the observer's diagnostics).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.markdown import markdown_table
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.flight import (SUMMARY_COLUMNS, flight_summary, read_mission, read_records, read_summary,
                                      read_truth, truth_path)

BASELINE = "alg37"


def observer_diagnostics(run_dir: Path, records: pd.DataFrame, mission: dict,
                         truth: pd.DataFrame | None = None) -> tuple[pd.DataFrame, pd.DataFrame, str]:
    """(observer_tracking rows, d_wind per truth row, a note) of the proposed law's flight in a SITL run
    folder: the recorded dh against the wind-induced disturbance the simulator applied (runlog.observer).
    Empty frames and the reason when the run cannot say (a real flight, a calm or kinematic simulator).
    `truth`: the proposed flight's truth CSV if the caller has read it already."""
    import json

    from etasmc_sitl.runlog.observer import observer_tracking, wind_disturbance

    empty = pd.DataFrame()
    if "proposed" not in set(records.get("algorithm", [])):
        return empty, empty, "no proposed-law flight"
    truth_file, sim_file = truth_path(Path(run_dir), "proposed"), Path(run_dir) / "sim-proposed.json"
    if not truth_file.is_file() or not sim_file.is_file():
        return empty, empty, "no simulator truth (a real flight, or the simulator's record is missing)"
    response = json.loads(sim_file.read_text()).get("wind_response")
    if not response:
        return empty, empty, ("the simulator's record has no wind response (no wind table, a kinematic model, "
                              "or an older run)")
    d_wind = wind_disturbance(read_truth(truth_file) if truth is None else truth, response)
    return observer_tracking(records, d_wind, algorithm="proposed"), d_wind, ""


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
    """The written verdict, from the numbers: per mission, the proposed law against Alg 37 (followers where it
    is lower, mean and fan-zone errors, events) and, with several missions, what the difference of mission does."""
    lines = []
    m = by_mission(df)
    for mission, g in m.groupby("mission", sort=False):
        p, b = g[g["algorithm"] == "proposed"].set_index("follower"), g[g["algorithm"] == BASELINE].set_index("follower")
        if p.empty or b.empty:
            continue
        common = p.index.intersection(b.index)
        lower = int((p.loc[common, "mean_consensus_error_m"] < b.loc[common, "mean_consensus_error_m"]).sum())
        pe, be = p["mean_consensus_error_m"].mean(), b["mean_consensus_error_m"].mean()
        pz, bz = p["fan_zone_mean_error_m"].mean(), b["fan_zone_mean_error_m"].mean()
        pv, bv = p["events"].sum(), b["events"].sum()
        runs = int(g["runs"].max())
        zone = (f" In the fan zone the proposed law's mean error is {pz:.3f} m against Alg 37's {bz:.3f} m "
                f"({_pct(pz, bz)}), lower for {int((p.loc[common, 'fan_zone_mean_error_m'] < b.loc[common, 'fan_zone_mean_error_m']).sum())} "
                f"of {len(common)} followers." if np.isfinite(pz) and np.isfinite(bz) else
                " No follower entered the fan zone (or the mission has none).")
        lines.append(f"- **{mission}** ({runs} run{'s' if runs > 1 else ''}): the proposed law's mean consensus error "
                     f"is lower than Alg 37's for {lower} of {len(common)} followers ({pe:.3f} m against {be:.3f} m "
                     f"on average, {_pct(pe, be)}), with {pv:.0f} events against {bv:.0f} ({_pct(pv, bv)})." + zone)
    d = mission_differences(df)
    if not d.empty:
        for (other, ref, alg), g in d.groupby(["mission", "against", "algorithm"], sort=False):
            z = g["fan_zone_error_change_m"]
            lines.append(f"- **{other} against {ref}**, {LABEL.get(alg, alg)}: mean error changes by "
                         f"{g['mean_error_change_m'].mean():+.3f} m on average over the followers, the fan-zone "
                         f"error by {z.mean():+.3f} m, events by {g['events_change'].sum():+.0f}.")
    if not lines:
        lines.append("- No run has both the proposed law and Alg 37: nothing to compare.")
    return lines


LABEL = {"proposed": "proposed law", "alg37": "Alg 37"}


def _pct(a: float, b: float) -> str:
    if not (np.isfinite(a) and np.isfinite(b)) or b == 0:
        return "n/a"
    return f"{100.0 * (a - b) / b:+.0f} %"


def write_report(run_dirs: list[Path], out: Path, *, figures: bool = True, fmt: str = "png") -> Path:
    """comparison.csv, verdicts.csv, by_mission.csv, mission_differences.csv (with several missions), the
    figures (as `fmt`: png, svg or pdf) and report.md with numbered, captioned figures and a written verdict."""
    if figures:
        from analysis.figures import check_format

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
    lines = ["# Flight comparison: proposed ET-ASMC vs Algorithm 37", ""]
    number = 0

    def figure_lines(fig) -> list[str]:
        nonlocal number
        number += 1
        paper = f" (paper {fig.paper})" if fig.paper else ""
        return [f"![Figure {number}]({fig.name})", "", f"*Figure {number}{paper}.* {fig.caption}", ""]

    missions = list(dict.fromkeys(df["mission"]))
    tracked: list[pd.DataFrame] = []
    for mission in missions:
        dirs = [d for d in run_dirs if df.loc[df["run"] == Path(d).name, "mission"].eq(mission).any()]
        lines += [f"## Mission {mission} ({len(dirs)} run{'s' if len(dirs) > 1 else ''})", ""]
        for d in dirs:
            records, _, m = load_run(d)
            lines += [f"### {Path(d).name}", "", m.get("description", ""), ""]
            wind = (m.get("sim") or {}).get("wind") or ""
            lines += [f"Wind: {Path(wind).name if wind else 'none (calm air)'}; fan zone (x, y box, m): "
                      f"{m.get('fan_zone') or 'none'}.", ""]
            alg37 = m.get("alg37", {})
            if alg37:
                D = alg37.get("disturbance_bound")
                lines += [f"Alg 37 designed for D = {D} m/s: K1 = {alg37.get('k1_factor', 0) * D:.3g}, "
                          f"rho_b = {alg37.get('rho_b_fraction', 0) * (alg37.get('k1_factor', 0) - 1) * D:.3g}.", ""]
            sub = df[df["run"] == Path(d).name][SUMMARY_COLUMNS + ["error_vs_alg37"]]
            lines += [markdown_table(sub), ""]
            d_wind = pd.DataFrame()
            truth = {alg: read_truth(f) for alg in records["algorithm"].unique()
                     if (f := truth_path(Path(d), alg)).is_file()} if not records.empty else {}
            if not records.empty:
                lines += ["Disturbance as flown (|v - u|, m/s):", "", markdown_table(measured_disturbance(records)), ""]
                tracking, d_wind, why = observer_diagnostics(Path(d), records, m, truth.get("proposed"))
                p = m.get("proposed") or {}
                if not tracking.empty:
                    tracking.insert(0, "run", Path(d).name)
                    tracked.append(tracking)
                    lines += [f"The proposed law's observer (`{p.get('observer', 'paper')}`) against the wind-induced "
                              "disturbance the simulator applied (the ground velocity the wind put on each vehicle "
                              "through its velocity loop, from the identified wind-step response; runlog.observer): "
                              "correlation and RMS residual per paper-frame axis over the law phase; "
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
    if tracked:
        from etasmc_sitl.runlog.observer import write_observer_tracking

        write_observer_tracking(pd.concat(tracked, ignore_index=True), out / "observer_tracking.csv")
    lines += ["## By mission", "", "Means over the runs of each mission.", "", markdown_table(bm), ""]
    if not diff.empty:
        lines += [f"## Missions compared (each against {missions[0]})", "", markdown_table(diff), ""]
    if figures:
        from analysis import flight_figures
        from analysis.figures import save_figure, styled

        name = f"events_vs_error.{fmt}"
        with styled():
            save_figure(flight_figures.events_vs_error(df), out / name)
        lines += figure_lines(flight_figures.Figure_(
            name, "", "Events against mean consensus error (a) over the law phase and (b) inside the fan zone, "
            "one point per UAV of every run; marker: algorithm, colour: mission."))
    lines += ["## Verdicts", "", markdown_table(v) if not v.empty else "(no run with both algorithms)", "",
              "## Verdict", ""] + verdict_text(df) + [""]
    path = out / "report.md"
    path.write_text("\n".join(lines))
    return path


