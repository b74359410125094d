"""The flight report's figures of one run folder: the paper's experiment figures (Figs. 13, 15-20) and, from
`analysis.flight_views`, the views the paper does not have (top-down view with the wind, event raster,
proposed-vs-baseline overlay). `write_all` writes them; `analysis.compare` puts them in its report.

Figures comparing the algorithms share their y axes. The columns read, the phases and the paper's figure
numbers are `analysis.flight_records`'; the trigger's threshold is the records' own (`threshold_m_s`), the wind
the simulator's wind map (`wind-ALG.csv`, runlog.windmap): nothing here reads a wind table or re-derives a law's
parameters.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.flight_records import (COLUMNS, TRUTH_WIND, Figure_, by_algorithm, norm, paper_figure, phase_handles,
                                     phases, shade_phases, thresholds, tracking_stem, uav)
from analysis.flight_views import event_raster, overlay, topdown
from analysis.plotting import check_format, follower_color, new_figure, save_figure, styled, topology
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.windmap import read_wind_map, wind_map_path

__all__ = ["Figure_", "phases", "write_all", "tracking", "gains", "disturbance", "observer_tracking_figure",
           "measurement_error", "control_input", "topdown", "event_raster", "overlay"]


def write_all(records: pd.DataFrame, out: Path, prefix: str, *, mission: Mapping | None = None,
              truth: Mapping[str, pd.DataFrame] | None = None, run_dir: Path | None = None,
              fmt: str = "png", d_wind: pd.DataFrame | None = None) -> list[Figure_]:
    """Every figure of one flight run folder, as `fmt` files named `<prefix>_figNN_...`; returns what was
    written, in report order. `mission`: the run's mission.toml as data (its graph and fan zone); `truth`:
    algorithm -> the simulator's ground-truth CSV as a frame (wind at the vehicles for Fig. 17); `run_dir`: the
    run folder (its wind maps); `d_wind`: the proposed flight's wind-induced disturbance per truth row
    (runlog.observer.wind_disturbance), drawn against the observer's estimate."""
    check_format(fmt)
    mission = mission or {}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Figure_] = []
    by_alg = by_algorithm(records)
    err_max = max(float(np.nanmax(norm(g, "xt"))) for g in by_alg.values())
    maps = {}
    if run_dir is not None:
        maps = {a: m for a in by_alg if (m := read_wind_map(wind_map_path(run_dir, a))) is not None}
    proposed, baseline = registry.proposed_law().name, registry.flight_baseline().name

    def save(fig, stem, paper, caption):
        name = f"{prefix}_{stem}.{fmt}"
        save_figure(fig, out / name)
        written.append(Figure_(name, paper, caption))

    with styled():
        graph = mission.get("graph")
        if graph:
            save(topology(graph["adjacency"], graph["leader"], names=[str(i) for i in range(len(graph["leader"]) + 1)],
                          title="Fig. 13. Communication network in the experiment (0 = UAV0, the virtual leader)"),
                 "fig13_graph", "Fig. 13", "Communication network in the experiment: an arrow from the agent heard "
                 "to the UAV that hears it; UAV0 is the virtual leader.")
        flights = ("Top-down view of each flight" if len(by_alg) > 1 else
                   f"Top-down view of the flight of {registry.title(next(iter(by_alg)))}")
        save(topdown(by_alg, mission, maps), "topdown", "", f"{flights}: paths, the leader, the formation at the "
             "phase changes" + (", the fan zone (dashed)" if mission.get("fan_zone") else "")
             + (" and the wind at the flight height (the simulator's wind map, wind-ALG.csv)" if maps else
                "; this run folder has no wind map (calm air, a real flight or an older run): drawn without the "
                "wind") + ".")
        same_scale = "; the same error scale for every algorithm" if len(by_alg) > 1 else ""
        for alg, g in by_alg.items():
            save(tracking(g, alg, err_max), f"{tracking_stem(alg)}_tracking_{alg}", paper_figure(alg, "tracking"),
                 f"{registry.title(alg)}: (a)-(c) X, Y, Z position (solid) and slot x0 - delta_i (dashed), (d) "
                 f"consensus error |xt_i| (m){same_scale}.")
        if proposed in by_alg:
            g = by_alg[proposed]
            save(gains(g), f"fig16_gains_{proposed}", "Fig. 16", "Adaptive switching gain rho_i (10) and the gains "
                 "K0, K1, K2 (11) of each UAV, proposed law.")
            tr = (truth or {}).get(proposed)
            save(disturbance(g, tr, d_wind=d_wind), f"fig17_disturbance_uav1_{proposed}", "Fig. 17", "Disturbance "
                 "estimation of UAV1: the observer's dh (solid) against the disturbance as flown v - u (grey)"
                 + (" and the wind-induced disturbance the simulator applied (black dashed, runlog.observer)"
                    if d_wind is not None else "") + ", per axis; (d) the wind speed the simulator applied at "
                 "each UAV" + ("" if tr is not None else " (no truth file)") + ".")
            if d_wind is not None:
                save(observer_tracking_figure(g, d_wind), f"observer_tracking_{proposed}", "", "The observer's "
                     "estimate dh (solid) of every UAV against the wind-induced disturbance the simulator applied "
                     "(dashed) on the paper x and y axes, each panel titled with their correlation, or with why "
                     "there is none (no wind on that axis).")
        for alg, g in by_alg.items():
            save(measurement_error(g, alg), f"fig18_measurement_error_{alg}", paper_figure(alg, "measurement_error"),
                 f"{registry.title(alg)}: measurement error |e_i| of the trigger for each UAV against its threshold "
                 "(dashed, as recorded)" + ("" if thresholds(g) is not None else
                                             "; the records carry no threshold (an older run folder)") + ".")
        for alg, g in by_alg.items():
            save(control_input(g, alg), f"fig19_control_input_{alg}", paper_figure(alg, "control_input"),
                 f"{registry.title(alg)}: norm of the control input |u_i| (the commanded velocity sent, held "
                 "between events) of each UAV, and UAV0's speed.")
        titles = [registry.title(a) for a in by_alg]
        under = " and ".join([", ".join(titles[:-1]), titles[-1]] if len(titles) > 1 else titles)
        save(event_raster(by_alg, mission), "event_raster", "", f"Events of every UAV under {under}, the phases shaded"
             + (", the time each UAV spends in the fan zone marked under its row" if mission.get("fan_zone") else
                "; the mission has no fan zone") + ".")
        if proposed in by_alg and baseline in by_alg:
            save(overlay(by_alg[proposed], by_alg[baseline], mission), "consensus_overlay", "",
                 f"Consensus error |xt_i| of each UAV, proposed law against {registry.label(baseline)} on one axis; "
                 "phases shaded.")
    return written


def tracking(g: pd.DataFrame, alg: str, err_max: float | None = None):
    """Figs. 15 / 20: X, Y, Z of the UAVs and their slots, and the consensus error |xt_i|."""
    fig = new_figure(7.5, 6.4)
    axes = fig.subplots(4, 1, sharex=True)
    fig.subplots_adjust(left=0.1, right=0.82, top=0.92, bottom=0.07, hspace=0.3)
    spans = phases(g)
    for ax in axes:
        shade_phases(ax, spans)
    for f, h in g.groupby("follower"):
        c = follower_color(int(f))
        t = h[COLUMNS["t"]]
        for k, col in enumerate(COLUMNS["pos"]):
            axes[k].plot(t, h[col], color=c, lw=1.0, label=uav(f))
            axes[k].plot(t, h[col] - h[COLUMNS["xt"][k]], ls="--", color=c, lw=0.8)
        axes[3].plot(t, norm(h, "xt"), color=c, lw=0.9, label=uav(f))
    lead = g[g["follower"] == g["follower"].min()]
    for k, col in enumerate(COLUMNS["leader_pos"]):
        axes[k].plot(lead[COLUMNS["t"]], lead[col], color="k", lw=0.8, ls=":", label="UAV0")
    for k, c in enumerate("XYZ"):
        axes[k].set_ylabel(f"{c} (m)")
        axes[k].set_title(y=1.0, loc="left", label=f"({'abc'[k]}) {c} position")
    axes[3].set_ylabel("|xt_i| (m)")
    axes[3].set_title(y=1.0, loc="left", label="(d) consensus error")
    if err_max:
        axes[3].set_ylim(0, 1.05 * err_max)
    axes[3].set_xlabel("mission time (s)")
    handles, labels = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + phase_handles(spans), loc="upper left", bbox_to_anchor=(1.01, 1.0),
                   borderaxespad=0.0)
    for ax in axes:
        ax.grid(alpha=0.3)
    num = paper_figure(alg, "tracking")
    fig.suptitle(f"{num + '. ' if num else ''}Formation tracking, {registry.title(alg)}: solid UAVs, dashed their "
                 "slots x0 - delta_i")
    return fig


def gains(g: pd.DataFrame):
    """Fig. 16: the adaptive switching gain rho_i (10) and K_0, K_1, K_2 (11), one line per UAV in its colour."""
    fig = new_figure(7.5, 4.6)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    fig.subplots_adjust(left=0.09, right=0.98, top=0.88, bottom=0.1, wspace=0.28, hspace=0.32)
    panels = [(COLUMNS["rho"], "(a) rho_i (10)", "rho_i (m/s)"), (COLUMNS["K"][0], "(b) K0 (11)", "K0 (m/s)"),
              (COLUMNS["K"][1], "(c) K1 (11)", "K1 (1/s)"), (COLUMNS["K"][2], "(d) K2 (11)", "K2 (1/(m s))")]
    for f, h in g.groupby("follower"):
        for ax, (col, _, _) in zip(axes, panels):
            ax.plot(h[COLUMNS["t"]], h[col], color=follower_color(int(f)), lw=1.0, label=uav(f))
    for ax, (_, title, ylabel) in zip(axes, panels):
        ax.set_title(y=1.0, loc="left", label=title)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    for ax in axes[2:]:
        ax.set_xlabel("mission time (s)")
    fig.suptitle("Fig. 16. The adaptive switching gain, proposed law")
    return fig


def _d_wind_of(h: pd.DataFrame, d_wind: pd.DataFrame) -> np.ndarray:
    from etasmc_sitl.runlog.observer import d_wind_at_ticks

    return d_wind_at_ticks(h, d_wind)


def observer_tracking_figure(g: pd.DataFrame, d_wind: pd.DataFrame):
    """dh against d_wind for every UAV, on the paper x and y axes (the jet blows along -y)."""
    followers = sorted(g["follower"].unique())
    fig = new_figure(7.5, 1.6 * len(followers) + 0.9)
    axes = np.atleast_2d(fig.subplots(len(followers), 2, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.6 / (1.6 * len(followers) + 0.9),
                        bottom=0.45 / (1.6 * len(followers) + 0.9), hspace=0.4, wspace=0.08)
    for row, f in zip(axes, followers):
        h = g[g["follower"] == f]
        dw = _d_wind_of(h, d_wind)
        t = h[COLUMNS["t"]].to_numpy()
        for k, ax in zip((0, 1), row):
            dh = h[COLUMNS["dh"][k]].to_numpy(float)
            ax.plot(t, dw[:, k], color="k", ls="--", lw=0.9, label="d_wind (simulator)")
            ax.plot(t, dh, color=follower_color(int(f)), lw=1.1, label="dh (observer)")
            ax.set_title(y=1.0, loc="left", label=f"{uav(f)}, {'xy'[k]}: {correlation_text(dw[:, k], dh)}",
                         fontsize=8)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("m/s")
    axes[0, 0].legend(fontsize=6.5, loc="upper left")
    for ax in axes[-1]:
        ax.set_xlabel("mission time (s)")
    fig.suptitle("The observer against the wind-induced disturbance, proposed law")
    return fig


def correlation_text(d_wind: np.ndarray, dh: np.ndarray) -> str:
    """"corr 0.78" of the applied wind-induced disturbance and the observer's estimate on one axis, or why there is
    no correlation: no wind record, no wind on the axis (or a constant one), dh constant or not recorded. The
    condition is runlog.observer.observer_tracking's (a standard deviation of 0), so the figure and
    observer_tracking.csv agree."""
    if d_wind.size == 0 or not np.isfinite(d_wind).all():
        return "no wind record of this UAV"
    if not np.std(d_wind) > 0:
        return "no wind on this axis" if not np.any(d_wind) else "the wind is constant on this axis"
    if not np.isfinite(dh).all():
        return "no dh recorded"
    if not np.std(dh) > 0:
        return "dh constant"
    return f"corr {float(np.corrcoef(d_wind, dh)[0, 1]):.2f}"


def disturbance(g: pd.DataFrame, truth: pd.DataFrame | None = None, follower: int = 1,
                d_wind: pd.DataFrame | None = None):
    """Fig. 17: UAV1's observer estimate dh against the disturbance as flown, d = v - u (velocity achieved
    minus commanded, paper frame), per axis; below, the wind speed the simulator applied at each UAV (from the
    ground-truth file), which shows when and where each one was in the jet. One y axis per panel."""
    from etasmc_sitl.frames import ned_to_paper

    h = g[g["follower"] == follower]
    fig = new_figure(7.5, 6.0)
    axes = fig.subplots(4, 1, sharex=True)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.92, bottom=0.07, hspace=0.35)
    t = h[COLUMNS["t"]]
    c = follower_color(follower)
    for k, ax in enumerate(axes[:3]):
        ax.plot(t, h[COLUMNS["vel"][k]] - h[COLUMNS["cmd"][k]], color="0.55", lw=0.8, label="v - u (as flown)")
        ax.plot(t, h[COLUMNS["dh"][k]], color=c, lw=1.2, label="dh (observer)")
        if d_wind is not None:
            ax.plot(t, _d_wind_of(h, d_wind)[:, k], color="k", ls="--", lw=0.9, label="d_wind (simulator)")
        ax.set_ylabel(f"d_{'xyz'[k]} (m/s)")
        ax.set_title(y=1.0, loc="left", label=f"({'abc'[k]}) {'XYZ'[k]} disturbance of {uav(follower)}")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=3, loc="upper right")
    ax = axes[3]
    if truth is not None and not truth.empty:
        t0 = float(h["vehicle_time_s"].iloc[0] - h[COLUMNS["t"]].iloc[0])
        for sysid, tr in truth.groupby("sysid"):
            if "follower" in tr and int(tr["follower"].iloc[0]) > 0:       # fly's truth files name the follower
                f = int(tr["follower"].iloc[0])
            else:
                f = int(g.loc[g["sysid"] == sysid, "follower"].iloc[0]) if (g["sysid"] == sysid).any() else int(sysid)
            wind = ned_to_paper(tr[list(TRUTH_WIND)].to_numpy(float))
            ax.plot(tr["vehicle_time_s"] - t0, np.linalg.norm(wind, axis=1), color=follower_color(f), lw=1.0,
                    label=uav(f))
        ax.legend(ncol=3, loc="upper right")
    else:
        ax.text(0.5, 0.5, "no ground-truth file in the run folder", transform=ax.transAxes, ha="center")
    ax.set_ylabel("|wind| (m/s)")
    ax.set_title(y=1.0, loc="left", label="(d) wind speed at each UAV (simulator truth)")
    ax.grid(alpha=0.3)
    ax.set_xlabel("mission time (s)")
    ax.set_xlim(float(g[COLUMNS["t"]].min()), float(g[COLUMNS["t"]].max()))
    fig.suptitle(f"Fig. 17. Disturbance estimation of {uav(follower)}, proposed law")
    return fig


def measurement_error(g: pd.DataFrame, alg: str):
    """Fig. 18: |e_i| of the trigger, one panel per UAV on one scale, the threshold the records carry dashed
    (`threshold_m_s`: a constant for the proposed law's tau and Alg 37's rho_b, a curve for a threshold that
    follows the state); the scale is set by the threshold (2x), not by the first sample (which always fires,
    nothing being held yet)."""
    followers = sorted(g["follower"].unique())
    fig = new_figure(7.5, 1.2 * len(followers) + 0.9)
    axes = np.atleast_1d(fig.subplots(len(followers), 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.6 / (1.2 * len(followers) + 0.9),
                        bottom=0.45 / (1.2 * len(followers) + 0.9), hspace=0.25)
    spans = phases(g)
    top, recorded = None, []
    for ax, f in zip(axes, followers):
        h = g[g["follower"] == f]
        e = h[COLUMNS["e_norm"]].to_numpy(float)
        thr = thresholds(h)
        shade_phases(ax, spans)
        ax.plot(h[COLUMNS["t"]], e, color=follower_color(int(f)), lw=0.7)
        if thr is not None:
            ax.plot(h[COLUMNS["t"]], thr, color="k", ls="--", lw=0.8)
            recorded.append(thr[np.isfinite(thr)])
        ax.set_ylabel(f"|e_{int(f)}| (m/s)")
        ax.grid(alpha=0.3)
        later = e[1:] if e.size > 1 else e
        top = max(top or 0.0, float(np.nanpercentile(later, 99.5)) if later.size else 0.0)
    values = np.concatenate(recorded) if recorded else np.array([])
    scale = float(np.percentile(values, 99.5)) if values.size else 0.0
    ymax = 1.05 * max(2.0 * scale, top or 0.0) if scale else 1.1 * (top or 1.0)
    axes[0].set_ylim(0, ymax)
    law = registry.known(alg)
    what = law.threshold_symbol if law is not None else "threshold"
    if not values.size:
        note = "no threshold in the records (an older run folder); "
    elif np.unique(values).size == 1:
        note = f"dashed: {what} = {values[0]:g} m/s; "
    else:
        note = f"dashed: the threshold {what}, as recorded; "
    note += "the scale ends at the 99.5th percentile of |e| (the first sample of each UAV is off it)"
    axes[0].text(1.0, 1.02, note, transform=axes[0].transAxes, ha="right", va="bottom", fontsize=7)
    axes[0].legend(handles=phase_handles(spans), loc="upper right", ncol=len(spans), fontsize=6.5)
    axes[-1].set_xlabel("mission time (s)")
    num = paper_figure(alg, "measurement_error")
    fig.suptitle(f"{num + '. ' if num else ''}Measurement error of the event trigger, {registry.title(alg)}")
    return fig


def control_input(g: pd.DataFrame, alg: str):
    """Fig. 19: the norm of the control input |u_i| of each UAV, i.e. the velocity setpoint sent (cmd_x_m_s,
    cmd_y_m_s, cmd_z_m_s, paper frame), held between events (steps), and the leader's speed |u0|."""
    fig = new_figure(7.5, 3.2)
    ax = fig.subplots()
    fig.subplots_adjust(left=0.09, right=0.81, top=0.88, bottom=0.14)
    spans = phases(g)
    shade_phases(ax, spans)
    for f, h in g.groupby("follower"):
        ax.plot(h[COLUMNS["t"]], norm(h, "cmd"), color=follower_color(int(f)), lw=0.9, drawstyle="steps-post",
                label=uav(f))
    lead = g[g["follower"] == g["follower"].min()]
    ax.plot(lead[COLUMNS["t"]], norm(lead, "leader_vel"), "k--", lw=1.0, label="UAV0 (leader)")
    ax.set_ylabel("|u_i| (m/s)")
    ax.set_xlabel("mission time (s)")
    ax.grid(alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + phase_handles(spans), loc="upper left", bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0)
    num = paper_figure(alg, "control_input")
    fig.suptitle(f"{num + '. ' if num else ''}Norm of the control input (velocity setpoint sent), "
                 f"{registry.title(alg)}")
    return fig
