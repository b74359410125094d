"""The paper's experiment figures from flight records (Figs. 13, 15-20) and the views the paper does not have
(top-down view with the fan jet, event raster with the phases, proposed-vs-Alg 37 overlay).

Every UAV has one colour in every figure (`analysis.figures.follower_color`: UAV1 blue, UAV2 orange, UAV3
green), the virtual leader UAV0 is black; figures comparing the two algorithms share their y axes. The record
columns read are named once, below (`COLUMNS`), so that a rename in `etasmc_sitl.runlog` is one edit here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.figures import (ALG_COLORS, check_format, follower_color, new_figure, save_figure, styled,
                              topology)

# the record columns the figures read (etasmc_sitl.runlog.flight's records.parquet; units and frames in
# etasmc_sitl.runlog.dictionary, docs/records.md)
COLUMNS = {"t": "t_s", "pos": ("pos_x_m", "pos_y_m", "pos_z_m"), "vel": ("vel_x_m_s", "vel_y_m_s", "vel_z_m_s"),
           "xt": ("xt_x_m", "xt_y_m", "xt_z_m"), "leader_pos": ("leader_pos_x_m", "leader_pos_y_m", "leader_pos_z_m"),
           "leader_vel": ("leader_vel_x_m_s", "leader_vel_y_m_s", "leader_vel_z_m_s"),
           "cmd": ("cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s"), "dh": ("dh_x_m_s", "dh_y_m_s", "dh_z_m_s"),
           "rho": "rho_m_s", "K": ("K0_m_s", "K1_1_s", "K2_1_m_s"), "event": "event", "e_norm": "e_norm_m_s"}
# the simulator's truth CSV (world NED)
TRUTH_WIND = ("wind_north_m_s", "wind_east_m_s", "wind_down_m_s")
LABELS = {"proposed": "proposed ET-ASMC", "alg37": "Alg 37"}
SHORT = {"proposed": "proposed", "alg37": "Alg 37"}
PHASE_COLORS = {"form-up": "0.93", "leader moving": "#fff2cc", "hover": "0.86"}


@dataclass(frozen=True)
class Figure_:
    """A figure written: its file name, the paper's figure number ('' for views the paper has not) and caption."""
    name: str
    paper: str
    caption: str


# -- what the records and the mission say ---------------------------------------------------------------

def phases(g: pd.DataFrame) -> list[tuple[str, float, float]]:
    """The law phase's parts, from the leader's velocity in the records: form-up (the leader waits), leader
    moving, hover. [(name, t_start_s, t_end_s)]."""
    one = g[g["follower"] == g["follower"].min()]
    t = one[COLUMNS["t"]].to_numpy()
    if t.size == 0:
        return []
    speed = np.linalg.norm(one[list(COLUMNS["leader_vel"])].to_numpy(), axis=1)
    moving = np.flatnonzero(speed > 1e-6)
    if moving.size == 0:
        return [("form-up", float(t[0]), float(t[-1]))]
    a, b = float(t[moving[0]]), float(t[moving[-1]])
    out = [("form-up", float(t[0]), a), ("leader moving", a, b)]
    if b < t[-1]:
        out.append(("hover", b, float(t[-1])))
    return out


def _shade_phases(ax, spans, *, label: bool = False) -> None:
    for name, a, b in spans:
        ax.axvspan(a, b, color=PHASE_COLORS.get(name, "0.9"), zorder=0, lw=0, label=name if label else None)


def _phase_handles(spans) -> list:
    """Legend entries for the shaded phases (a figure that shades them says what the shades are)."""
    from matplotlib.patches import Patch

    return [Patch(color=PHASE_COLORS.get(n, "0.9"), label=n) for n, _, _ in spans]


def thresholds(mission: Mapping) -> dict[str, float]:
    """The trigger threshold of each algorithm from the run's mission: tau (proposed), rho_b (Alg 37:
    rho_b_fraction (K1 - D) with K1 = k1_factor D)."""
    out = {}
    if "tau" in mission.get("proposed", {}):
        out["proposed"] = float(mission["proposed"]["tau"])
    a = mission.get("alg37", {})
    if {"disturbance_bound", "k1_factor", "rho_b_fraction"} <= set(a):
        D = float(a["disturbance_bound"])
        out["alg37"] = float(a["rho_b_fraction"]) * (float(a["k1_factor"]) - 1.0) * D
    return out


@dataclass(frozen=True)
class FanJet:
    """The fan's jet of a wind table, in the paper frame (the same model as `etasmc_sitl.plant.wind.FanJet`,
    which analysis may not import: speed = U(s) exp(-ln 2 (r / b(s))^2) at axial distance s, radius r)."""
    origin_m: np.ndarray
    direction: np.ndarray
    distance_m: np.ndarray
    centre_speed_m_s: np.ndarray
    half_width_m: np.ndarray

    def speed(self, pts_m: np.ndarray) -> np.ndarray:
        rel = np.asarray(pts_m, float) - self.origin_m
        s = rel @ self.direction
        r2 = np.maximum(np.einsum("...i,...i", rel, rel) - s * s, 0.0)
        ds, us, bs = self.distance_m, self.centre_speed_m_s, self.half_width_m
        slope = (bs[-1] - bs[-2]) / (ds[-1] - ds[-2])
        sp = np.maximum(s, 1e-9)
        u = np.where(s > ds[-1], us[-1] * ds[-1] / sp, np.interp(s, ds, us))
        b = np.where(s > ds[-1], bs[-1] + slope * (s - ds[-1]), np.interp(s, ds, bs))
        return np.where(s > 0.0, u * np.exp(-np.log(2.0) * r2 / (b * b)), 0.0)


def fan_jet(wind_file: str | Path) -> FanJet | None:
    """The [fan] of a wind table (None when it has none), read with the project's TOML reader."""
    from etasmc_sitl.config import read_toml
    from etasmc_sitl.frames import ned_to_paper

    data = read_toml(wind_file)
    fan = data.get("fan")
    if not fan:
        return None
    pos = np.asarray(fan["position_m"], float)
    d = np.asarray(fan["direction"], float)
    if data.get("frame", "ned") == "ned":
        pos, d = ned_to_paper(pos), ned_to_paper(d)
    origin = pos + np.array([0.0, 0.0, float(fan.get("outlet_height_m", 0.0))])
    return FanJet(origin, d / np.linalg.norm(d), np.asarray(fan["distance_m"], float),
                  np.asarray(fan["centre_speed_m_s"], float), np.asarray(fan["half_width_m"], float))


def mission_fan(mission: Mapping, run_dir: Path | None = None) -> FanJet | None:
    wind = (mission.get("sim") or {}).get("wind") or ""
    if not wind:
        return None
    path = Path(wind)
    if not path.is_absolute() and run_dir is not None:
        path = run_dir / path
    return fan_jet(path) if path.is_file() else None


def _norm(h: pd.DataFrame, key: str) -> np.ndarray:
    return np.linalg.norm(h[list(COLUMNS[key])].to_numpy(float), axis=1)


def _uav(f) -> str:
    return f"UAV{int(f)}"


# -- the figures -----------------------------------------------------------------------------------------

def write_all(records: pd.DataFrame, out: Path, prefix: str, *, mission: Mapping | None = None,
              truth: Mapping[str, pd.DataFrame] | None = None, run_dir: Path | None = None,
              fmt: str = "png", d_wind: pd.DataFrame | None = None) -> list[Figure_]:
    """Every figure of one flight run folder, as `fmt` files named `<prefix>_figNN_...`; returns what was
    written, in report order. `truth`: algorithm -> the simulator's ground-truth CSV as a frame (wind at the
    vehicles for Fig. 17); `d_wind`: the proposed flight's wind-induced disturbance per truth row
    (runlog.observer.wind_disturbance), drawn against the observer's estimate."""
    check_format(fmt)
    mission = mission or {}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Figure_] = []
    algs = [a for a in ("proposed", "alg37") if a in set(records["algorithm"])]
    algs += sorted(set(records["algorithm"]) - set(algs))
    by_alg = {a: records[records["algorithm"] == a] for a in algs}
    thr = thresholds(mission)
    err_max = max(float(np.nanmax(_norm(g, "xt"))) for g in by_alg.values())
    fan = mission_fan(mission, run_dir)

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
        save(topdown(by_alg, mission, fan), "topdown", "", "Top-down view of each flight: paths, the leader, the "
             "formation at the phase changes and the fan's jet at the flight height (wind speed from the wind table)"
             + ("" if fan else "; no fan in this mission") + ".")
        for alg, g in by_alg.items():
            num = "Fig. 15" if alg == "proposed" else ("Fig. 20" if alg == "alg37" else "")
            save(tracking(g, alg, err_max), f"{'fig15' if alg == 'proposed' else 'fig20'}_tracking_{alg}", num,
                 f"{LABELS.get(alg, alg)}: (a)-(c) X, Y, Z position (solid) and slot x0 - delta_i (dashed), (d) "
                 "consensus error |xt_i| (m); the same error scale for both algorithms.")
        if "proposed" in by_alg:
            g = by_alg["proposed"]
            save(gains(g), "fig16_gains_proposed", "Fig. 16", "Adaptive switching gain rho_i (10) and the gains "
                 "K0, K1, K2 (11) of each UAV, proposed law.")
            tr = (truth or {}).get("proposed")
            save(disturbance(g, tr, d_wind=d_wind), "fig17_disturbance_uav1_proposed", "Fig. 17", "Disturbance "
                 "estimation of UAV1: the observer's dh (solid) against the disturbance as flown v - u (grey)"
                 + (" and the wind-induced disturbance the simulator applied (black dashed, runlog.observer)"
                    if d_wind is not None else "") + ", per axis; (d) the wind speed the simulator applied at "
                 "each UAV" + ("" if tr is not None else " (no truth file)") + ".")
            if d_wind is not None:
                save(observer_tracking_figure(g, d_wind), "observer_tracking_proposed", "", "The observer's "
                     "estimate dh (solid) of every UAV against the wind-induced disturbance the simulator applied "
                     "(dashed) on the fan's axis (paper y) and along the path (x), with the correlation.")
        for alg, g in by_alg.items():
            save(measurement_error(g, alg, thr.get(alg)), f"fig18_measurement_error_{alg}",
                 "Fig. 18" if alg == "proposed" else "", f"{LABELS.get(alg, alg)}: measurement error |e_i| of the "
                 "trigger for each UAV against its threshold (dashed).")
        for alg, g in by_alg.items():
            save(control_input(g, alg), f"fig19_control_input_{alg}", "Fig. 19" if alg == "proposed" else "",
                 f"{LABELS.get(alg, alg)}: norm of the control input |u_i| (the commanded velocity sent, held "
                 "between events) of each UAV, and UAV0's speed.")
        save(event_raster(by_alg, mission), "event_raster", "", "Events of every UAV under both algorithms, the "
             "phases shaded, the time each UAV spends in the fan zone marked under its row.")
        if {"proposed", "alg37"} <= set(by_alg):
            save(overlay(by_alg["proposed"], by_alg["alg37"], mission), "consensus_overlay", "",
                 "Consensus error |xt_i| of each UAV, proposed law against Alg 37 on one axis; phases shaded.")
    return written


def tracking(g: pd.DataFrame, alg: str, err_max: float | None = None):
    """Figs. 15 / 20: X, Y, Z of the UAVs and their slots, and the consensus error |xt_i|."""
    fig = new_figure(7.5, 6.4)
    axes = fig.subplots(4, 1, sharex=True)
    fig.subplots_adjust(left=0.1, right=0.82, top=0.92, bottom=0.07, hspace=0.3)
    spans = phases(g)
    for ax in axes:
        _shade_phases(ax, spans)
    for f, h in g.groupby("follower"):
        c = follower_color(int(f))
        t = h[COLUMNS["t"]]
        for k, col in enumerate(COLUMNS["pos"]):
            axes[k].plot(t, h[col], color=c, lw=1.0, label=_uav(f))
            axes[k].plot(t, h[col] - h[COLUMNS["xt"][k]], ls="--", color=c, lw=0.8)
        axes[3].plot(t, _norm(h, "xt"), color=c, lw=0.9, label=_uav(f))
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
    axes[0].legend(handles=handles + _phase_handles(spans), loc="upper left", bbox_to_anchor=(1.01, 1.0),
                   borderaxespad=0.0)
    for ax in axes:
        ax.grid(alpha=0.3)
    num = "Fig. 15" if alg == "proposed" else "Fig. 20" if alg == "alg37" else alg
    fig.suptitle(f"{num}. Formation tracking, {LABELS.get(alg, alg)}: solid UAVs, dashed their slots x0 - delta_i")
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
            ax.plot(h[COLUMNS["t"]], h[col], color=follower_color(int(f)), lw=1.0, label=_uav(f))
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
            ok = np.isfinite(dw[:, k]).all() and np.std(dw[:, k]) > 0 and np.std(dh) > 0
            corr = float(np.corrcoef(dw[:, k], dh)[0, 1]) if ok else float("nan")
            ax.plot(t, dw[:, k], color="k", ls="--", lw=0.9, label="d_wind (simulator)")
            ax.plot(t, dh, color=follower_color(int(f)), lw=1.1, label="dh (observer)")
            ax.set_title(y=1.0, loc="left", label=f"{_uav(f)}, {'xy'[k]}: corr {corr:.2f}", fontsize=8)
            ax.grid(alpha=0.3)
        row[0].set_ylabel("m/s")
    axes[0, 0].legend(fontsize=6.5, loc="upper left")
    for ax in axes[-1]:
        ax.set_xlabel("mission time (s)")
    fig.suptitle("The observer against the wind-induced disturbance, proposed law")
    return fig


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
        ax.set_title(y=1.0, loc="left", label=f"({'abc'[k]}) {'XYZ'[k]} disturbance of {_uav(follower)}")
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
                    label=_uav(f))
        ax.legend(ncol=3, loc="upper right")
    else:
        ax.text(0.5, 0.5, "no ground-truth file in the run folder", transform=ax.transAxes, ha="center")
    ax.set_ylabel("|wind| (m/s)")
    ax.set_title(y=1.0, loc="left", label="(d) wind speed at each UAV (simulator truth)")
    ax.grid(alpha=0.3)
    ax.set_xlabel("mission time (s)")
    ax.set_xlim(float(g[COLUMNS["t"]].min()), float(g[COLUMNS["t"]].max()))
    fig.suptitle(f"Fig. 17. Disturbance estimation of {_uav(follower)}, proposed law")
    return fig


def measurement_error(g: pd.DataFrame, alg: str, threshold: float | None = None):
    """Fig. 18: |e_i| of the trigger, one panel per UAV on one scale, the threshold dashed; the scale is set
    by the threshold (2x), not by the first sample (which always fires, nothing being held yet)."""
    followers = sorted(g["follower"].unique())
    fig = new_figure(7.5, 1.2 * len(followers) + 0.9)
    axes = np.atleast_1d(fig.subplots(len(followers), 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.6 / (1.2 * len(followers) + 0.9),
                        bottom=0.45 / (1.2 * len(followers) + 0.9), hspace=0.25)
    spans = phases(g)
    top = None
    for ax, f in zip(axes, followers):
        h = g[g["follower"] == f]
        e = h[COLUMNS["e_norm"]].to_numpy(float)
        _shade_phases(ax, spans)
        ax.plot(h[COLUMNS["t"]], e, color=follower_color(int(f)), lw=0.7)
        if threshold is not None:
            ax.axhline(threshold, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"|e_{int(f)}| (m/s)")
        ax.grid(alpha=0.3)
        later = e[1:] if e.size > 1 else e
        top = max(top or 0.0, float(np.nanpercentile(later, 99.5)) if later.size else 0.0)
    ymax = 1.05 * max(2.0 * threshold, top or 0.0) if threshold else 1.1 * (top or 1.0)
    axes[0].set_ylim(0, ymax)
    what = {"proposed": "tau", "alg37": "rho_b"}.get(alg, "threshold")
    note = (f"dashed: {what} = {threshold:g} m/s; " if threshold is not None else "") + \
        "the scale ends at the 99.5th percentile of |e| (the first sample of each UAV is off it)"
    axes[0].text(1.0, 1.02, note, transform=axes[0].transAxes, ha="right", va="bottom", fontsize=7)
    axes[0].legend(handles=_phase_handles(spans), loc="upper right", ncol=len(spans), fontsize=6.5)
    axes[-1].set_xlabel("mission time (s)")
    num = "Fig. 18. " if alg == "proposed" else ""
    fig.suptitle(f"{num}Measurement error of the event trigger, {LABELS.get(alg, alg)}")
    return fig


def control_input(g: pd.DataFrame, alg: str):
    """Fig. 19: the norm of the control input |u_i| of each UAV, i.e. the velocity setpoint sent (cmd_x_m_s,
    cmd_y_m_s, cmd_z_m_s, paper frame), held between events (steps), and the leader's speed |u0|."""
    fig = new_figure(7.5, 3.2)
    ax = fig.subplots()
    fig.subplots_adjust(left=0.09, right=0.81, top=0.88, bottom=0.14)
    spans = phases(g)
    _shade_phases(ax, spans)
    for f, h in g.groupby("follower"):
        ax.plot(h[COLUMNS["t"]], _norm(h, "cmd"), color=follower_color(int(f)), lw=0.9, drawstyle="steps-post",
                label=_uav(f))
    lead = g[g["follower"] == g["follower"].min()]
    ax.plot(lead[COLUMNS["t"]], _norm(lead, "leader_vel"), "k--", lw=1.0, label="UAV0 (leader)")
    ax.set_ylabel("|u_i| (m/s)")
    ax.set_xlabel("mission time (s)")
    ax.grid(alpha=0.3)
    handles, _ = ax.get_legend_handles_labels()
    ax.legend(handles=handles + _phase_handles(spans), loc="upper left", bbox_to_anchor=(1.01, 1.0),
              borderaxespad=0.0)
    num = "Fig. 19. " if alg == "proposed" else ""
    fig.suptitle(f"{num}Norm of the control input (velocity setpoint sent), {LABELS.get(alg, alg)}")
    return fig


def topdown(by_alg: Mapping[str, pd.DataFrame], mission: Mapping, fan: FanJet | None, snapshots: int = 5):
    """Top-down (x-y) view of each algorithm's flight on shared axes: the fan jet's speed at the flight height
    as a filled contour, the fan and its direction, the mission's fan zone (dashed box), every UAV's path, the
    leader's path, and the formation (UAVs joined, leader star) at `snapshots` instants spread over the law."""
    algs = list(by_alg)
    allg = pd.concat(by_alg.values())
    xs, ys = allg[COLUMNS["pos"][0]].to_numpy(float), allg[COLUMNS["pos"][1]].to_numpy(float)
    x0, x1 = float(np.nanmin(xs)) - 0.8, float(np.nanmax(xs)) + 0.8
    y0, y1 = float(np.nanmin(ys)) - 0.8, float(np.nanmax(ys)) + 0.8
    if fan is not None:
        y1 = max(y1, float(fan.origin_m[1]) + 0.4)
        y0, x0, x1 = min(y0, float(fan.origin_m[1]) - 0.4), min(x0, float(fan.origin_m[0]) - 0.4), \
            max(x1, float(fan.origin_m[0]) + 0.4)
    fig = new_figure(3.9 * len(algs) + 0.9, 4.8)
    axes = np.atleast_1d(fig.subplots(1, len(algs), sharex=True, sharey=True))
    fig.subplots_adjust(left=0.07, right=0.88 if fan is not None else 0.98, top=0.88, bottom=0.2, wspace=0.08)
    cs = None
    height = float(np.nanmedian(allg[COLUMNS["pos"][2]]))
    for ax, alg in zip(axes, algs):
        g = by_alg[alg]
        if fan is not None:
            gx, gy = np.meshgrid(np.linspace(x0, x1, 120), np.linspace(y0, y1, 120))
            pts = np.stack((gx, gy, np.full_like(gx, height)), axis=-1)
            speed = fan.speed(pts)
            top = max(1.0, float(np.ceil(speed.max())))
            levels = [0.25, 0.5] + list(np.arange(1.0, top + 0.01, 1.0 if top <= 8 else 2.0))
            cs = ax.contourf(gx, gy, speed, levels=levels, cmap="Blues", alpha=0.6)
            o, d = fan.origin_m, fan.direction
            ax.plot(o[0], o[1], "s", color="navy", ms=7)
            ax.annotate("", xy=(o[0] + 0.7 * d[0], o[1] + 0.7 * d[1]), xytext=(o[0], o[1]),
                        arrowprops={"arrowstyle": "->", "color": "navy", "lw": 1.4})
            ax.text(o[0] + 0.15, o[1] + 0.1, "fan", color="navy", fontsize=7)
        zone = mission.get("fan_zone")
        if zone:
            (zx0, zx1), (zy0, zy1) = zone
            ax.plot([zx0, zx1, zx1, zx0, zx0], [zy0, zy0, zy1, zy1, zy0], ls="--", color="0.35", lw=0.8,
                    label="fan zone")
        lead = g[g["follower"] == g["follower"].min()]
        lx, ly = lead[COLUMNS["leader_pos"][0]].to_numpy(), lead[COLUMNS["leader_pos"][1]].to_numpy()
        ax.plot(lx, ly, color="k", lw=1.2, ls=":", label="UAV0")
        for f, h in g.groupby("follower"):
            ax.plot(h[COLUMNS["pos"][0]], h[COLUMNS["pos"][1]], color=follower_color(int(f)), lw=1.0, label=_uav(f))
        t = lead[COLUMNS["t"]].to_numpy()
        spans = phases(g)
        marks = [spans[0][1]] + [b for _, _, b in spans]
        if len(spans) > 1:      # and the middle of the leader's move
            marks.insert(2, 0.5 * (spans[1][1] + spans[1][2]))
        last_leader = None
        for k, ts in enumerate(marks[:snapshots]):
            pts = []
            for f, h in g.groupby("follower"):
                j = int(np.searchsorted(h[COLUMNS["t"]].to_numpy(), ts).clip(0, len(h) - 1))
                pts.append((h[COLUMNS["pos"][0]].iloc[j], h[COLUMNS["pos"][1]].iloc[j], int(f)))
            j = int(np.searchsorted(t, ts).clip(0, t.size - 1))
            px = [p[0] for p in pts] + [pts[0][0]]
            py = [p[1] for p in pts] + [pts[0][1]]
            ax.plot(px, py, color="0.3", lw=0.6, alpha=0.8)
            for x, y, f in pts:
                ax.plot(x, y, "o", ms=3.5, color=follower_color(f), mec="k", mew=0.4)
            ax.plot(lx[j], ly[j], "*", color="k", ms=6)
            # the time under the formation's lowest UAV; above its highest when the leader has not moved
            # since the last snapshot (the hover's end: the two formations overlap, and so would the labels)
            here = np.array((lx[j], ly[j]))
            over = last_leader is not None and float(np.linalg.norm(here - last_leader)) < 1.0
            last_leader = here
            at = max(pts, key=lambda p: p[1]) if over else min(pts, key=lambda p: p[1])
            ax.text(at[0], at[1] + (0.3 if over else -0.3), f"{ts:.1f} s", fontsize=6, ha="center",
                    va="bottom" if over else "top", color="0.15",
                    bbox={"fc": "white", "ec": "none", "alpha": 0.7, "pad": 0.3})
        ax.set_aspect("equal", adjustable="box")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_xlabel("x (m)")
        ax.set_title(y=1.0, label=LABELS.get(alg, alg))
        ax.grid(alpha=0.25)
    axes[0].set_ylabel("y (m)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=len(labels), fontsize=7, frameon=False)
    if cs is not None:
        cax = fig.add_axes([0.9, 0.2, 0.015, 0.68])
        fig.colorbar(cs, cax=cax, format="%g", label=f"fan jet speed at z = {height:.2f} m (m/s)")
    fig.suptitle("Top-down view: paths, the formation at the phase changes (joined dots, * leader) and the fan jet"
                 if fan is not None else "Top-down view: paths and the formation at the phase changes (no fan)")
    return fig


def event_raster(by_alg: Mapping[str, pd.DataFrame], mission: Mapping):
    """Every event of every UAV, one row per (algorithm, UAV) with its count; the phases shaded; a thin bar
    under each row where that UAV was inside the mission's fan zone."""
    from etasmc_sitl.runlog.flight import in_zone

    rows = []
    for alg, g in by_alg.items():
        for f, h in g.groupby("follower"):
            rows.append((alg, int(f), h))
    n = len(rows)
    height = 0.3 * n + 1.3
    fig = new_figure(7.5, height)
    ax = fig.subplots()
    fig.subplots_adjust(left=0.16, right=0.8, top=1 - 0.55 / height, bottom=0.45 / height)
    spans = phases(next(iter(by_alg.values())))
    _shade_phases(ax, spans, label=True)
    labels = []
    for k, (alg, f, h) in enumerate(rows):
        y = n - 1 - k
        t = h[COLUMNS["t"]].to_numpy()
        ev = t[h[COLUMNS["event"]].to_numpy(bool)]
        ax.vlines(ev, y - 0.3, y + 0.3, color=ALG_COLORS.get(alg, "k"), lw=0.6)
        zone = in_zone(h[COLUMNS["pos"][0]].to_numpy(), h[COLUMNS["pos"][1]].to_numpy(), mission.get("fan_zone"))
        if zone.any():
            ax.fill_between(t, y - 0.42, y - 0.34, where=zone, color=follower_color(f), lw=0, step="post")
        labels.append(f"{SHORT.get(alg, alg)} {_uav(f)} ({ev.size})")
    ax.set_yticks(np.arange(n)[::-1], labels, fontsize=7)
    ax.set_ylim(-0.6, n - 0.4)
    ax.set_xlabel("mission time (s)")
    ax.set_ylabel("algorithm, UAV (events)")
    if mission.get("fan_zone"):
        from matplotlib.patches import Patch
        handles, names = ax.get_legend_handles_labels()
        handles.append(Patch(color="0.5", label="UAV in the fan zone\n(bar under its row)"))
        ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=6.5)
    else:
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=6.5)
    fig.suptitle("Events of every UAV, phases shaded")
    return fig


def overlay(prop: pd.DataFrame, alg37: pd.DataFrame, mission: Mapping):
    """|xt_i| of each UAV under the proposed law and Alg 37 on one axis per UAV, one scale for all; the
    phases shaded; the mean of each law in the panel's title."""
    followers = sorted(set(prop["follower"]) | set(alg37["follower"]))
    fig = new_figure(7.5, 1.5 * len(followers) + 0.9)
    axes = np.atleast_1d(fig.subplots(len(followers), 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.6 / (1.5 * len(followers) + 0.9),
                        bottom=0.45 / (1.5 * len(followers) + 0.9), hspace=0.35)
    spans = phases(prop)
    for ax, f in zip(axes, followers):
        _shade_phases(ax, spans)
        parts = []
        for alg, g in (("proposed", prop), ("alg37", alg37)):
            h = g[g["follower"] == f]
            if h.empty:
                continue
            e = _norm(h, "xt")
            ax.plot(h[COLUMNS["t"]], e, color=ALG_COLORS[alg], lw=0.9, label=LABELS[alg])
            parts.append(f"{LABELS[alg]} mean {e.mean():.3f} m")
        ax.set_ylabel(f"|xt_{int(f)}| (m)")
        ax.set_title(y=1.0, loc="left", label=f"{_uav(f)}: " + ", ".join(parts))
        ax.grid(alpha=0.3)
    axes[0].set_ylim(0, None)
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + _phase_handles(spans), loc="upper right", ncol=len(handles) + len(spans),
                   fontsize=6.5)
    axes[-1].set_xlabel("mission time (s)")
    fig.suptitle("Consensus error, proposed law against Alg 37")
    return fig


def events_vs_error(df: pd.DataFrame):
    """Across runs: events (x) against mean consensus error (y), one point per (run, algorithm, UAV); marker
    per algorithm, colour per mission; the right panel the same against the fan-zone mean error."""
    missions = list(dict.fromkeys(df["mission"]))
    from matplotlib import colormaps
    cmap = colormaps["Dark2"]
    has_zone = "fan_zone_mean_error_m" in df and df["fan_zone_mean_error_m"].notna().any()
    rows = (df.groupby(["mission", "algorithm"]).ngroups + 1) // 2
    height = 3.2 + 0.16 * rows
    fig = new_figure(7.5 if has_zone else 4.6, height)
    axes = np.atleast_1d(fig.subplots(1, 2 if has_zone else 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.45 / height, bottom=(0.55 + 0.16 * rows) / height,
                        wspace=0.08)
    markers = {"proposed": "o", "alg37": "s"}
    cols = ["mean_consensus_error_m"] + (["fan_zone_mean_error_m"] if has_zone else [])
    titles = {"mean_consensus_error_m": "(a) whole law phase", "fan_zone_mean_error_m": "(b) inside the fan zone"}
    for ax, col in zip(axes, cols):
        for (m, alg), g in df.groupby(["mission", "algorithm"], sort=False):
            ax.scatter(g["events"], g[col], marker=markers.get(alg, "^"), s=22,
                       color=cmap(missions.index(m) % 8), edgecolor="k", linewidth=0.4,
                       label=f"{LABELS.get(alg, alg)}, {m}")
        ax.set_xlabel("events per UAV")
        ax.set_title(y=1.0, loc="left", label=titles[col])
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("mean |xt_i| (m)")
    axes[0].set_ylim(0, None)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=2, fontsize=6.5, frameon=False)
    fig.suptitle("Events against consensus error, every UAV of every run")
    return fig
