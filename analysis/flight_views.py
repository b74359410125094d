"""The flight report's views the paper does not have (`analysis.flight_figures.write_all` writes them): the
top-down view of each flight with the wind the simulator blew (its wind map, runlog.windmap), the event raster
with the phases and the fan zone, and the consensus error of the proposed law against the baseline on one axis.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import pandas as pd

from analysis.flight_records import COLUMNS, norm, phase_handles, phases, shade_phases, uav
from analysis.plotting import follower_color, new_figure, suptitle_within
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.windmap import at_height


WIND_FLOOR_M_S = 0.25     # the top-down view draws the wind from this speed on (its lowest contour, its arrows)
ARROWS = 14               # arrows of the wind's direction across a panel


def _strong(sl, share: float) -> np.ndarray | None:
    """Where the wind blows at least `share` of its peak speed, when it is not the same everywhere (None)."""
    speed = sl.speed_m_s
    if float(np.nanmax(speed) - np.nanmin(speed)) < WIND_FLOOR_M_S:
        return None
    return speed >= share * float(np.nanmax(speed))


def _wind_box(sl) -> tuple[float, float, float, float] | None:
    """The box (x0, x1, y0, y1) of the strong wind (half its peak speed and more: a fan's jet), or None."""
    strong = _strong(sl, 0.5)
    if strong is None:
        return None
    xs, ys = sl.x_m[strong], sl.y_m[strong]
    return float(xs.min()), float(xs.max()), float(ys.min()), float(ys.max())


def _wind_source(sl) -> tuple[float, float] | None:
    """The upwind end of the strongest wind (90 % of its peak and more): a fan's outlet; None for a wind that is
    the same everywhere."""
    strong = _strong(sl, 0.9)
    if strong is None:
        return None
    wx, wy = float(np.mean(sl.wind_x_m_s[strong])), float(np.mean(sl.wind_y_m_s[strong]))
    if np.hypot(wx, wy) < 1e-9:         # no horizontal direction to go upwind along: the fastest point
        k = int(np.argmax(sl.speed_m_s[strong]))
        return float(sl.x_m[strong][k]), float(sl.y_m[strong][k])
    along = np.round((sl.x_m[strong] * wx + sl.y_m[strong] * wy) / np.hypot(wx, wy), 6)
    k = int(np.lexsort((-sl.speed_m_s[strong], along))[0])        # furthest upwind, then the fastest there
    return float(sl.x_m[strong][k]), float(sl.y_m[strong][k])


def _draw_wind(ax, sl):
    """The wind speed as a filled contour, arrows of its direction, its strongest point; the contour set (None
    in air calmer than WIND_FLOOR_M_S everywhere)."""
    speed = sl.speed_m_s[np.isfinite(sl.speed_m_s)]
    peak = float(speed.max()) if speed.size else 0.0
    if peak < WIND_FLOOR_M_S:
        return None
    top = max(1.0, float(np.ceil(peak)))
    levels = [WIND_FLOOR_M_S, 0.5] + list(np.arange(1.0, top + 0.01, 1.0 if top <= 8 else 2.0))
    cs = ax.contourf(sl.x_m, sl.y_m, sl.speed_m_s, levels=levels, cmap="Blues", alpha=0.6)
    ny, nx = sl.speed_m_s.shape
    step = max(1, max(nx, ny) // ARROWS)
    sub = (slice(step // 2, None, step), slice(step // 2, None, step))
    x, y, s = sl.x_m[sub], sl.y_m[sub], sl.speed_m_s[sub]
    length = 0.7 * step * float(sl.x_m[0, 1] - sl.x_m[0, 0]) if nx > 1 else 0.3
    keep = s >= WIND_FLOOR_M_S          # arrows of one length: the direction (the contour says the speed)
    u, v = sl.wind_x_m_s[sub][keep] / s[keep] * length, sl.wind_y_m_s[sub][keep] / s[keep] * length
    ax.quiver(x[keep], y[keep], u, v, angles="xy", scale_units="xy", scale=1.0, width=0.004, color="navy",
              alpha=0.5)
    source = _wind_source(sl)
    if source is not None:
        ax.plot(*source, "s", color="navy", ms=6)
        ax.text(source[0] + 0.15, source[1] + 0.1, f"{peak:.1f} m/s", color="navy", fontsize=7)
    return cs


def topdown(by_alg: Mapping[str, pd.DataFrame], mission: Mapping, wind_maps: Mapping[str, pd.DataFrame] | None = None,
            snapshots: int = 5):
    """Top-down (x-y) view of each algorithm's flight on shared axes: the wind at the flight height from that
    flight's wind map (the simulator's, runlog.windmap: its speed as a filled contour, arrows of its direction,
    the upwind end of its strongest part marked, a fan's outlet; nothing without a map), the mission's fan zone
    (dashed box), every UAV's path, the leader's path, and the formation (UAVs joined, leader star) at
    `snapshots` instants spread over the law."""
    algs = list(by_alg)
    allg = pd.concat(by_alg.values())
    height = float(np.nanmedian(allg[COLUMNS["pos"][2]]))
    slices = {a: at_height(m, height) for a, m in (wind_maps or {}).items() if a in by_alg}
    xs, ys = allg[COLUMNS["pos"][0]].to_numpy(float), allg[COLUMNS["pos"][1]].to_numpy(float)
    x0, x1 = float(np.nanmin(xs)) - 0.8, float(np.nanmax(xs)) + 0.8
    y0, y1 = float(np.nanmin(ys)) - 0.8, float(np.nanmax(ys)) + 0.8
    for sl in slices.values():          # and where the wind blows hard
        box = _wind_box(sl)
        if box is not None:
            x0, x1 = min(x0, box[0] - 0.4), max(x1, box[1] + 0.4)
            y0, y1 = min(y0, box[2] - 0.4), max(y1, box[3] + 0.4)
    width_in = 3.9 * len(algs) + 0.9
    fig = new_figure(width_in, 4.8, layout="constrained")     # the labels, legend and colour bar kept on it
    axes = np.atleast_1d(fig.subplots(1, len(algs), sharex=True, sharey=True))
    cs = None
    for ax, alg in zip(axes, algs):
        g = by_alg[alg]
        if alg in slices:
            cs = _draw_wind(ax, slices[alg]) or cs
        zone = mission.get("fan_zone")
        if zone:
            (zx0, zx1), (zy0, zy1) = zone
            ax.plot([zx0, zx1, zx1, zx0, zx0], [zy0, zy0, zy1, zy1, zy0], ls="--", color="0.35", lw=0.8,
                    label="fan zone")
        lead = g[g["follower"] == g["follower"].min()]
        lx, ly = lead[COLUMNS["leader_pos"][0]].to_numpy(), lead[COLUMNS["leader_pos"][1]].to_numpy()
        ax.plot(lx, ly, color="k", lw=1.2, ls=":", label="UAV0")
        for f, h in g.groupby("follower"):
            ax.plot(h[COLUMNS["pos"][0]], h[COLUMNS["pos"][1]], color=follower_color(int(f)), lw=1.0, label=uav(f))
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
        ax.set_title(y=1.0, label=registry.title(alg))
        ax.grid(alpha=0.25)
    axes[0].set_ylabel("y (m)")
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=min(len(labels), max(1, int(width_in / 0.95))),
               fontsize=7, frameon=False)
    if cs is not None:
        z = next(iter(slices.values())).z_m
        fig.colorbar(cs, ax=list(axes), format="%g", fraction=0.04, pad=0.02,
                     label=f"wind speed at z = {z:.2f} m (m/s; the simulator's wind map)")
    if slices:
        title = "Top-down view: paths, the formation at the phase changes (joined dots, * leader) and the wind"
    else:
        title = "Top-down view: paths and the formation at the phase changes (no wind map in the run folder)"
    suptitle_within(fig, title)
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
    fig = new_figure(7.5, height, layout="constrained")      # room for the row labels, however long
    ax = fig.subplots()
    spans = phases(next(iter(by_alg.values())))
    shade_phases(ax, spans, label=True)
    labels = []
    for k, (alg, f, h) in enumerate(rows):
        y = n - 1 - k
        t = h[COLUMNS["t"]].to_numpy()
        ev = t[h[COLUMNS["event"]].to_numpy(bool)]
        ax.vlines(ev, y - 0.3, y + 0.3, color=registry.colour(alg, "k"), lw=0.6)
        zone = in_zone(h[COLUMNS["pos"][0]].to_numpy(), h[COLUMNS["pos"][1]].to_numpy(), mission.get("fan_zone"))
        if zone.any():
            ax.fill_between(t, y - 0.42, y - 0.34, where=zone, color=follower_color(f), lw=0, step="post")
        labels.append(f"{registry.label(alg)} {uav(f)} ({ev.size})")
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


def overlay(prop: pd.DataFrame, base: pd.DataFrame, mission: Mapping):
    """|xt_i| of each UAV under the proposed law (`prop`) and a baseline (`base`) on one axis per UAV, one scale
    for all; the phases shaded; the mean of each law in the panel's title."""
    followers = sorted(set(prop["follower"]) | set(base["follower"]))
    fig = new_figure(7.5, 1.5 * len(followers) + 0.9)
    axes = np.atleast_1d(fig.subplots(len(followers), 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.6 / (1.5 * len(followers) + 0.9),
                        bottom=0.45 / (1.5 * len(followers) + 0.9), hspace=0.35)
    spans = phases(prop)
    names = [str(g["algorithm"].iloc[0]) if len(g) else "" for g in (prop, base)]
    for ax, f in zip(axes, followers):
        shade_phases(ax, spans)
        parts = []
        for alg, g in zip(names, (prop, base)):
            h = g[g["follower"] == f]
            if h.empty:
                continue
            e = norm(h, "xt")
            ax.plot(h[COLUMNS["t"]], e, color=registry.colour(alg, "k"), lw=0.9, label=registry.title(alg))
            known = e[np.isfinite(e)]
            parts.append(f"{registry.title(alg)} mean {known.mean():.3f} m" if known.size else
                         f"{registry.title(alg)}: no error recorded")
        ax.set_ylabel(f"|xt_{int(f)}| (m)")
        ax.set_title(y=1.0, loc="left", label=f"{uav(f)}: " + ", ".join(parts))
        ax.grid(alpha=0.3)
    axes[0].set_ylim(0, None)
    handles, _ = axes[0].get_legend_handles_labels()
    axes[0].legend(handles=handles + phase_handles(spans), loc="upper right", ncol=len(handles) + len(spans),
                   fontsize=6.5)
    axes[-1].set_xlabel("mission time (s)")
    fig.suptitle(f"Consensus error, proposed law against {registry.label(names[1])}")
    return fig
