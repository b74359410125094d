"""Figures of the numerical study (the paper's Figs. 2-9), written into a run folder as PNG (or SVG, PDF).

`study_figures(records, delta, scenario, out)` is called by `etasmc_sitl.numerics.cli.write_study_run` while the
parquet file is written on the other core, so it is built for speed:
- no pyplot: every figure is a `matplotlib.figure.Figure` on its own `FigureCanvasAgg` (no global state, safe
  beside other threads; the house style is an `rc_context` around each figure, see `analysis.plotting.styled`),
  light PNG compression, half of the figures drawn by a forked child (`analysis.render`);
- continuous signals are drawn from every `DECIMATE`-th sample (20 ms at 1 ms sampling, about two points per
  pixel column); where a signal jumps at events (the measurement error) also from the event samples and the
  samples either side, so the sawtooth of |e| keeps its exact peaks and resets;
- held (ZOH) signals are drawn exactly, as steps (`drawstyle="steps-post"`) through the event samples only;
- event markers are exact (every event of every follower).

Figures (paper numbering, in the file names: `fig03_trajectories.png` ...): the communication graph (Fig. 2),
trajectories (Fig. 3), adaptive gains (Fig. 4), observer of follower 1 (Fig. 5), measurement error vs tau
(Fig. 6), event raster (Fig. 7), input of follower 3 (Fig. 8), consensus errors of the three algorithms on one
scale, with the three followers' means overlaid (Fig. 9). A figure whose algorithm was not run is skipped.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from analysis.plotting import (MAX_GRAPH_NODES, check_format, decimated, follower_color, held_steps,
                               new_figure, topology)
from analysis.render import render
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.stats import TRANSIENT_S

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# matplotlib itself (~0.3-0.5 s to import) is imported on first use, inside `study_figures`, which the study
# calls while its parquet file is being written on the other core: the import overlaps that write.

log = logging.getLogger(__name__)

# (file stem, paper figure, caption) of every figure of a study run, in the order written
STUDY_FIGURES = (
    ("fig02_graph", "Fig. 2", "Communication network in the simulation: arrows point from the agent heard to the "
     "follower that hears it; 0 is the leader."),
    ("fig03_trajectories", "Fig. 3", "Trajectories of the multiagent system in (x, y, z), proposed law."),
    ("fig04_adaptive_gains", "Fig. 4", "The adaptive switching gain rho_i (10) and the gains K_0, K_1, K_2 (11) of "
     "every follower."),
    ("fig05_observer_follower1", "Fig. 5", "(a)-(c) X, Y, Z disturbance tracking and (d) G(t) of follower 1."),
    ("fig06_measurement_error", "Fig. 6", "The event-triggered measurement error |e_i| of every follower against "
     "its threshold tau."),
    ("fig07_event_raster", "Fig. 7", "The triggering instants of every follower, all three algorithms."),
    ("fig08_input_follower3", "Fig. 8", "The event-triggered and the ideal control input of follower 3."),
    ("fig09_consensus_errors", "Fig. 9", "(a)-(c) The consensus errors |xt_i| under the proposed law, Alg 27 and "
     "Alg 37 on one (logarithmic) scale; (d) the three laws' means over followers overlaid."),
)
_AXES = ("x", "y", "z")
MAX_DRAWN = 10         # followers drawn per figure (lines, raster rows): a 1000-follower run plots as fast
MAX_PANELS = 5         # followers with a panel of their own (measurement error)


def _drawn(n_followers: int, cap: int = MAX_DRAWN) -> int:
    return min(n_followers, cap)


def _of(n_followers: int, cap: int = MAX_DRAWN) -> str:
    return f" (first {cap} of {n_followers} followers)" if n_followers > cap else ""


def study_figures(records: Mapping, delta: np.ndarray, scenario, out: Path, *, fmt: str = "png",
                  workers: int = 2, parent_work: Callable[[], None] | None = None) -> list[Path]:
    """Write the study's figures into `out` as `fmt` (png, svg or pdf); returns the paths written (in the order
    of STUDY_FIGURES).

    records: algorithm -> `etasmc_sitl.runlog.records.RunRecord`; delta (N, 3) the offsets; scenario the
    `etasmc_sitl.numerics.scenario.Scenario` that was run (for tau, the graph and the follower count). workers = 2
    renders half of the figures in a forked child process (see `render`); 1 renders them all here.
    """
    check_format(fmt)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    delta = np.asarray(delta, dtype=float)
    proposed = registry.proposed_law().name          # Figs. 3-6 and 8 are the proposed law's
    prop = records.get(proposed)
    make = {}
    graph = scenario.graph
    if len(graph.leader) <= MAX_GRAPH_NODES:
        make["fig02_graph"] = lambda: topology(
            graph.adjacency, graph.leader, title="Fig. 2. Communication network in the simulation")
    if prop is not None:
        make["fig03_trajectories"] = lambda: _trajectories(prop, delta)
        make["fig04_adaptive_gains"] = lambda: _adaptive_gains(prop)
        make["fig05_observer_follower1"] = lambda: _observer(prop, 0)
        make["fig06_measurement_error"] = lambda: _measurement_error(prop, scenario.params(proposed).tau)
    if records:
        make["fig07_event_raster"] = lambda: _event_raster(records)
    if prop is not None and prop.n_followers >= 3:
        make["fig08_input_follower3"] = lambda: _input(prop, 2)
    if records:
        make["fig09_consensus_errors"] = lambda: _consensus_errors(records)
    jobs = [(f"{stem}.{fmt}", make[stem]) for stem, _, _ in STUDY_FIGURES if stem in make]
    costs = [_COST_S.get(name.rsplit(".", 1)[0], 0.2) for name, _ in jobs]
    written = render(jobs, out, workers=workers, parent_work=parent_work, costs=costs)
    log.debug("figures written: %s", ", ".join(p.name for p in written))
    return written


# CPU seconds to build and save each study figure (PNG, 150 dpi, 5 followers, measured 2026-12-21): the
# split between the two processes balances these
_COST_S = {"fig02_graph": 0.14, "fig03_trajectories": 0.16, "fig04_adaptive_gains": 0.24,
           "fig05_observer_follower1": 0.2, "fig06_measurement_error": 0.22, "fig07_event_raster": 0.23,
           "fig08_input_follower3": 0.15, "fig09_consensus_errors": 0.3}


def _trajectories(rec, delta: np.ndarray) -> Figure:
    """Fig. 3: the formation in the x-y plane (top view) and the heights against time, proposed law."""
    ix = decimated(rec.t_s.size)
    t = rec.t_s[ix]
    N = _drawn(rec.n_followers)
    lead = rec.leader_pos[ix]
    pos = rec.xt[ix, :N] + lead[:, None, :] - delta[None, :N]     # x_i = xt_i + x0 - delta_i, (T', N, 3)
    fig = new_figure(7.5, 3.5)
    ax_xy, ax_z = fig.subplots(1, 2, width_ratios=(1.15, 1.0))
    fig.subplots_adjust(left=0.08, right=0.98, top=0.84, bottom=0.13, wspace=0.25)
    ax_xy.plot(lead[:, 0], lead[:, 1], color="k", lw=1.6, label="leader")
    for i in range(N):
        c = follower_color(i + 1)
        ax_xy.plot(pos[:, i, 0], pos[:, i, 1], color=c, lw=1.0, label=f"follower {i + 1}")
        ax_xy.plot(pos[0, i, 0], pos[0, i, 1], "o", ms=4, mfc="none", color=c)
        ax_z.plot(t, pos[:, i, 2], color=c, lw=1.0)
    # the formation at the end: followers and leader, polygon closed
    end = pos[-1]
    ax_xy.plot(np.append(end[:, 0], end[0, 0]), np.append(end[:, 1], end[0, 1]), ":", color="0.4", lw=0.8)
    ax_xy.plot(lead[-1, 0], lead[-1, 1], "k*", ms=8)
    ax_xy.plot(end[:, 0], end[:, 1], "s", ms=4, color="0.3")
    ax_xy.set(xlabel="x (m)", ylabel="y (m)")
    ax_xy.set_title(y=1.0, label="(a) top view (o start, squares end, * leader at end)")
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.legend(fontsize=6.5, loc="upper right")
    ax_z.plot(t, lead[:, 2], color="k", lw=1.6)
    ax_z.set(xlabel="t (s)", ylabel="z (m)")
    ax_z.set_title(y=1.0, label="(b) heights")
    ax_z.grid(alpha=0.3)
    fig.suptitle("Fig. 3. Trajectories of the multiagent system in (x, y, z), proposed law" + _of(rec.n_followers))
    return fig


def _consensus_errors(records: Mapping) -> Figure:
    """Fig. 9: |xt_i(t)| of each algorithm, one panel per algorithm in the paper's order, all on one
    logarithmic scale (Alg 27's error is ten times the others': a linear scale shared by all would flatten
    them, one scale per panel would make them look alike), and (d) the means over followers overlaid."""
    algs = registry.in_paper_order(records)       # Fig. 9 (a), (b), (c): the paper's order
    n = len(algs)
    letters = "abcdefgh"
    fig = new_figure(7.5, 1.45 * (n + 1) + 0.6)
    axes = np.atleast_1d(fig.subplots(n + 1, 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.09, right=0.82, top=0.93, bottom=0.07, hspace=0.38)
    lo, hi = np.inf, 0.0
    means = {}
    for k, (ax, alg) in enumerate(zip(axes, algs)):
        rec = records[alg]
        ix = decimated(rec.t_s.size)
        err = np.linalg.norm(rec.xt[ix], axis=-1)
        for i in range(_drawn(rec.n_followers)):
            ax.plot(rec.t_s[ix], err[:, i], color=follower_color(i + 1), lw=0.8, label=f"{i + 1}")
        full = np.linalg.norm(rec.xt, axis=-1)
        mean = float(np.mean(full))
        means[alg] = (rec.t_s[ix], full[ix].mean(axis=1))
        late = rec.t_s[ix] > TRANSIENT_S
        lo = min(lo, float(np.percentile(err[late] if late.any() else err, 1)))
        hi = max(hi, float(err.max()))
        ax.set_ylabel("|xt_i| (m)")
        ax.set_title(y=1.0, loc="left", label=f"({letters[k]}) {registry.title(alg)}: mean over followers and "
                     f"samples {mean:.4f} m")
        ax.grid(alpha=0.3, which="major")
    ax = axes[n]
    for alg, (t, m) in means.items():
        ax.plot(t, m, color=registry.colour(alg, "k"), lw=1.0, label=registry.title(alg))
    ax.set_ylabel("mean |xt_i| (m)")
    ax.set_title(y=1.0, loc="left", label=f"({letters[n]}) mean over followers, the {n} laws overlaid")
    ax.grid(alpha=0.3, which="major")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    from matplotlib.ticker import LogLocator, NullLocator

    axes[0].set_yscale("log")
    axes[0].yaxis.set_major_locator(LogLocator(base=10.0, numticks=5))
    axes[0].yaxis.set_minor_locator(NullLocator())    # minor ticks of 4 log axes: ~0.1 s of tick artists
    axes[0].set_ylim(max(1e-4, 0.5 * lo), 1.5 * hi)
    axes[0].legend(title="follower", loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 9. Consensus errors of the followers, one scale for all" + _of(records[algs[0]].n_followers))
    return fig


def _adaptive_gains(rec) -> Figure:
    """Fig. 4: the switching gain rho_i (10) and the adaptive gains K_0..K_2 (11) of every follower."""
    ix = decimated(rec.t_s.size)
    t = rec.t_s[ix]
    fig = new_figure(7.5, 4.6)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    fig.subplots_adjust(left=0.09, right=0.98, top=0.88, bottom=0.1, wspace=0.28, hspace=0.3)
    series = [(rec.rho[ix], "(a) rho_i = K0 + K1|xt_i| + K2|xt_i|^2 + tau  (10)", "rho_i (m/s)"),
              (rec.K[ix, :, 0], "(b) K0  (11)", "K0 (m/s)"),
              (rec.K[ix, :, 1], "(c) K1  (11)", "K1 (1/s)"),
              (rec.K[ix, :, 2], "(d) K2  (11)", "K2 (1/(m s))")]
    for ax, (y, title, ylabel) in zip(axes, series):
        for i in range(_drawn(rec.n_followers)):
            ax.plot(t, y[:, i], color=follower_color(i + 1), lw=0.9, label=f"{i + 1}")
        ax.set_title(y=1.0, loc="left", label=title)
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    axes[0].legend(title="follower", ncol=2, loc="upper right")
    for ax in axes[2:]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Fig. 4. The adaptive switching gain of every follower, proposed law" + _of(rec.n_followers))
    return fig


def _observer(rec, i: int) -> Figure:
    """Fig. 5: the observer's estimate dh of follower i against the true disturbance d, per axis, and G."""
    ix = decimated(rec.t_s.size)
    t = rec.t_s[ix]
    fig = new_figure(7.5, 5.4)
    axes = fig.subplots(4, 1, sharex=True)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.9, bottom=0.08, hspace=0.35)
    for c, ax in enumerate(axes[:3]):
        ax.plot(t, rec.disturbance[ix, c], color="k", lw=1.4, label="d (true, (37))")
        ax.plot(t, rec.dh[ix, i, c], color="tab:red", lw=1.0, ls="--", label="dh (observer)")
        ax.set_ylabel(f"d_{_AXES[c]} (m/s)")
        ax.set_title(y=1.0, loc="left", label=f"({'abc'[c]}) {_AXES[c].upper()} disturbance tracking")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=2, loc="upper right")
    axes[3].plot(t, rec.G[ix, i], color="tab:blue", lw=1.0)
    axes[3].set(ylabel="G(t) (1)", xlabel="t (s)")
    axes[3].set_title(y=1.0, loc="left", label="(d) observer gain G(t)")
    axes[3].grid(alpha=0.3)
    err = np.abs(rec.dh[:, i] - rec.disturbance)
    late = rec.t_s > TRANSIENT_S
    worst = (f"max |dh - d| per axis after {TRANSIENT_S:g} s: {float(err[late].max()):.3f} m/s" if late.any() else
             f"the run ends within the {TRANSIENT_S:g} s transient")
    fig.suptitle(f"Fig. 5. Disturbance observer of follower {i + 1}; {worst}")
    return fig


def _measurement_error(rec, tau: float) -> Figure:
    """Fig. 6: |e_i(t)| = |held - ideal| against the threshold tau, per follower (exact at events)."""
    N = _drawn(rec.n_followers, MAX_PANELS)
    ev = np.flatnonzero(rec.event[:, :N].any(axis=1))
    ix = decimated(rec.t_s.size, keep=np.concatenate((ev - 1, ev, ev + 1)))
    t = rec.t_s[ix]
    fig = new_figure(7.5, 1.05 * N + 0.9)
    axes = np.atleast_1d(fig.subplots(N, 1, sharex=True, sharey=True))
    fig.subplots_adjust(left=0.1, right=0.98, top=1 - 0.55 / (1.05 * N + 0.9), bottom=0.45 / (1.05 * N + 0.9),
                        hspace=0.25)
    for i, ax in enumerate(axes):
        ax.plot(t, rec.e_norm[ix, i], color=follower_color(i + 1), lw=0.6)
        ax.axhline(tau, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"|e_{i + 1}| (m/s)")
        ax.set_ylim(0, 1.6 * tau)
        ax.grid(alpha=0.3)
    axes[0].text(1.0, 1.02, f"dashed: tau = {tau:g} m/s; the first sample always fires (off scale)",
                 transform=axes[0].transAxes, ha="right", va="bottom", fontsize=7)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Fig. 6. Measurement error |e_i| = |held - ideal| of the event trigger, proposed law"
                 + _of(rec.n_followers, MAX_PANELS))
    return fig


def _event_raster(records: Mapping) -> Figure:
    """Fig. 7: the event instants of every follower and algorithm, over the run and over the start-up."""
    algs = registry.in_paper_order(records)       # the paper's order, as in Fig. 9
    rows, labels, colors = [], [], []
    for alg in algs:
        rec = records[alg]
        for i in range(_drawn(rec.n_followers)):
            rows.append(rec.t_s[np.flatnonzero(rec.event[:, i])])
            labels.append(f"{alg} {i + 1} ({rows[-1].size})")
            colors.append(registry.colour(alg, "k"))
    n = len(rows)
    t_end = float(max(records[a].t_s[-1] for a in algs))
    height = 0.17 * n + 1.3
    fig = new_figure(7.5, height)
    ax_all, ax_zoom = fig.subplots(1, 2, sharey=True, width_ratios=(3.0, 1.0))
    fig.subplots_adjust(left=0.17, right=0.98, top=1 - 0.6 / height, bottom=0.42 / height, wspace=0.06)
    pos = np.arange(n)[::-1]
    for ax in (ax_all, ax_zoom):
        ax.eventplot(rows, lineoffsets=pos, linelengths=0.8, linewidths=0.5, colors=colors)
        ax.axvspan(0.0, min(TRANSIENT_S, t_end), color="0.88", zorder=0)
        ax.set_xlabel("t (s)")
    ax_all.set_xlim(0, t_end)
    ax_all.set_ylim(-0.6, n - 0.4)
    ax_all.set_yticks(pos, labels, fontsize=6.5)
    ax_all.set_ylabel("algorithm, follower (events)")
    ax_all.set_title(y=1.0, loc="left", label="(a) the whole run; grey: the start-up transient")
    zoom = min(1.5 * TRANSIENT_S, t_end)
    ax_zoom.set_xlim(0, zoom)
    ax_zoom.set_xticks(np.arange(0.0, zoom + 1e-9, 1.0 if zoom > 2 else 0.5))
    ax_zoom.set_title(y=1.0, loc="left", label=f"(b) start-up, 0-{zoom:g} s")
    fig.suptitle("Fig. 7. Triggering instants of every follower" + _of(max(records[a].n_followers for a in algs)))
    return fig


def _input(rec, i: int) -> Figure:
    """Fig. 8: the ideal control (13) of follower i against the event-triggered (held) control it applies."""
    ix = decimated(rec.t_s.size)
    ts, held = held_steps(rec.t_s, rec.applied[:, i], rec.event[:, i])
    fig = new_figure(7.5, 4.6)
    axes = fig.subplots(3, 1, sharex=True)
    fig.subplots_adjust(left=0.1, right=0.98, top=0.9, bottom=0.09, hspace=0.2)
    for c, ax in enumerate(axes):
        ax.plot(rec.t_s[ix], rec.ideal[ix, i, c], color="0.45", lw=0.9, label="ideal ut (13)")
        ax.plot(ts, held[:, c], color="tab:red", lw=0.8, drawstyle="steps-post",
                label="event-triggered ut (14), held between events")
        ax.set_ylabel(f"ut_{_AXES[c]} (m/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(ncol=2, loc="upper right")
    axes[-1].set_xlabel("t (s)")
    n_ev = int(rec.event[:, i].sum())
    fig.suptitle(f"Fig. 8. Event-triggered and ideal control input of follower {i + 1}, relative form ut = u - u0: "
                 f"{n_ev} events")
    return fig
