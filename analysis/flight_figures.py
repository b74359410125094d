"""The paper's experiment figures from flight records (Figs. 15-20), as PNG."""

from __future__ import annotations

import numpy as np
import pandas as pd
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

DPI = 90


def _save(fig: Figure, path) -> None:
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=DPI)


def write_all(records: pd.DataFrame, out, prefix: str, truth: dict[str, pd.DataFrame] | None = None) -> list[str]:
    """Figs. 15-20 per algorithm; `truth` (algorithm -> the simulator's ground-truth CSV as a frame) adds
    the wind force actually applied to Fig. 17."""
    names = []
    for alg, g in records.groupby("algorithm"):
        for name, fn in (("tracking", tracking), ("gains", gains), ("disturbance", disturbance),
                         ("measurement_error", measurement_error), ("velocity", velocity)):
            if name in ("gains", "disturbance") and alg != "proposed":
                continue
            fname = f"{prefix}_{alg}_{name}.png"
            fig = fn(g, alg, (truth or {}).get(alg)) if name == "disturbance" else fn(g, alg)
            _save(fig, out / fname)
            names.append(fname)
    return names


def tracking(g: pd.DataFrame, alg: str) -> Figure:
    """Figs. 15/20: X, Y, Z of leader slots and followers, and the consensus error |xt_i|."""
    fig = Figure(figsize=(9, 8))
    axes = fig.subplots(4, 1, sharex=True)
    for f, h in g.groupby("follower"):
        for k, c in enumerate("xyz"):
            line, = axes[k].plot(h["t_s"], h[c], label=f"UAV{f}")
            # the slot x0 - delta_i = x_i - xt_i
            axes[k].plot(h["t_s"], h[c] - h[f"xt_{c}"], ls="--", color=line.get_color(), lw=0.8)
        err = np.sqrt(h["xt_x"] ** 2 + h["xt_y"] ** 2 + h["xt_z"] ** 2)
        axes[3].plot(h["t_s"], err, label=f"UAV{f}")
    for k, c in enumerate("XYZ"):
        axes[k].set_ylabel(f"{c} (m)")
    axes[3].set_ylabel("|xt| (m)")
    axes[3].set_xlabel("mission time (s)")
    axes[0].legend(ncol=4, fontsize=7)
    axes[0].set_title(f"{alg}: tracking (solid) of the formation slots x0 - delta (dashed)")
    return fig


def gains(g: pd.DataFrame, alg: str) -> Figure:
    """Fig. 16: the adaptive switching gain rho_i and K_j."""
    fig = Figure(figsize=(8, 5))
    a1, a2 = fig.subplots(2, 1, sharex=True)
    for f, h in g.groupby("follower"):
        a1.plot(h["t_s"], h["rho"], label=f"UAV{f}")
        for j in range(3):
            a2.plot(h["t_s"], h[f"K{j}"], lw=0.8, label=f"UAV{f} K{j}")
    a1.set_ylabel("rho (m/s)")
    a2.set_ylabel("K_j")
    a2.set_xlabel("mission time (s)")
    a1.legend(fontsize=7)
    a1.set_title(f"{alg}: adaptive switching gain")
    return fig


def disturbance(g: pd.DataFrame, alg: str, truth: pd.DataFrame | None = None) -> Figure:
    """Fig. 17: the observer's estimate dh against the disturbance as flown, d = v - u, and (right axis,
    dashed) the wind's drag force the simulator actually applied to the vehicle (paper frame)."""
    fig = Figure(figsize=(9, 7))
    axes = fig.subplots(3, 1, sharex=True)
    twins = [ax.twinx() for ax in axes] if truth is not None else None
    for f, h in g.groupby("follower"):
        for k, c in enumerate("xyz"):
            line, = axes[k].plot(h["t_s"], h[f"dh_{c}"], label=f"UAV{f} estimate")
            axes[k].plot(h["t_s"], h[f"v{c}"] - h[f"cmd_{c}"], ls=":", color=line.get_color(), lw=0.8,
                         label=f"UAV{f} v - u")
            if twins is not None:
                tr = truth[truth["sysid"] == f]
                if not tr.empty:
                    t0 = h["vehicle_time_s"].iloc[0] - h["t_s"].iloc[0]
                    force = _paper_force(tr)[:, k]
                    twins[k].plot(tr["vehicle_time_s"] - t0, force, ls="--", color=line.get_color(), lw=0.8)
    for k, c in enumerate("xyz"):
        axes[k].set_ylabel(f"d_{c} (m/s)")
        if twins is not None:
            twins[k].set_ylabel(f"F_{c} wind (N)")
    axes[2].set_xlabel("mission time (s)")
    axes[0].legend(ncol=3, fontsize=7)
    axes[0].set_title(f"{alg}: disturbance estimate (solid), flown v - u (dotted)"
                      + (", wind force applied (dashed, right)" if twins is not None else ""))
    lo, hi = g["t_s"].min(), g["t_s"].max()
    axes[2].set_xlim(lo, hi)
    return fig


def _paper_force(tr: pd.DataFrame) -> np.ndarray:
    from etasmc_sitl.frames import ned_to_paper

    return ned_to_paper(tr[["force_n_n", "force_e_n", "force_d_n"]].to_numpy())


def measurement_error(g: pd.DataFrame, alg: str) -> Figure:
    """Fig. 18: |e_i| of the trigger."""
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    for f, h in g.groupby("follower"):
        ax.plot(h["t_s"], h["e_norm"], lw=0.8, label=f"UAV{f}")
    ax.set_ylabel("|e| (m/s)")
    ax.set_xlabel("mission time (s)")
    ax.legend(fontsize=7)
    ax.set_title(f"{alg}: event-trigger measurement error")
    return fig


def velocity(g: pd.DataFrame, alg: str) -> Figure:
    """Fig. 19: velocity norm of each follower and of the leader."""
    fig = Figure(figsize=(8, 4))
    ax = fig.subplots()
    for f, h in g.groupby("follower"):
        ax.plot(h["t_s"], np.sqrt(h["vx"] ** 2 + h["vy"] ** 2 + h["vz"] ** 2), lw=0.9, label=f"UAV{f}")
    h = g[g["follower"] == g["follower"].min()]
    ax.plot(h["t_s"], np.sqrt(h["leader_vx"] ** 2 + h["leader_vy"] ** 2 + h["leader_vz"] ** 2), "k--", label="UAV0")
    ax.set_ylabel("|v| (m/s)")
    ax.set_xlabel("mission time (s)")
    ax.legend(fontsize=7)
    ax.set_title(f"{alg}: velocity norm")
    return fig
