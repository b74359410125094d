"""Figures of the numerical study (the paper's Figs. 3-9), written as PNGs into a run folder.

`study_figures(records, delta, scenario, out)` is called by `etasmc_sitl.numerics.cli.write_study_run` while the
parquet file is written on the other core, so it is built for speed:
- no pyplot: every figure is a `matplotlib.figure.Figure` on its own `FigureCanvasAgg` (no global state, safe
  beside other threads), small dpi, light PNG compression;
- continuous signals are drawn from every `DECIMATE`-th sample (20 ms at 1 ms sampling, about two points per
  pixel column); where a signal jumps at events (the measurement error) also from the event samples and the
  samples either side, so the sawtooth of |e| keeps its exact peaks and resets;
- held (ZOH) signals are drawn exactly, as steps (`drawstyle="steps-post"`) through the event samples only;
- event markers are exact (every event of every follower).

Figures (paper numbering): trajectories (Fig. 3), adaptive gains (Fig. 4), observer of follower 1 (Fig. 5),
measurement error vs tau (Fig. 6), event raster (Fig. 7), input of follower 3 (Fig. 8), consensus errors of the
three algorithms (Fig. 9). A figure whose algorithm was not run is skipped.
"""

from __future__ import annotations

import logging
import os
import signal
import sys
import time
import traceback
import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from etasmc_sitl.runlog.stats import TRANSIENT_S

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# matplotlib itself (~0.3-0.5 s to import) is imported on first use, inside `study_figures`, which the study
# calls while its parquet file is being written on the other core: the import overlaps that write.

log = logging.getLogger(__name__)

DECIMATE = 20          # plot every 20th sample of continuous signals (1501 points over 30 s: ~2 per pixel)
DPI = 72
_PNG = {"compress_level": 1}   # zlib level 1: ~3x faster than the default 6 for these line plots
_LABELS = {"proposed": "proposed ET-ASMC", "alg37": "Alg 37 (Nair et al.)", "alg27": "Alg 27 (Zhu et al.)"}
_AXES = ("x", "y", "z")
MAX_DRAWN = 10         # followers drawn per figure (lines, raster rows): a 1000-follower run plots as fast
MAX_PANELS = 5         # followers with a panel of their own (measurement error)


def _drawn(n_followers: int, cap: int = MAX_DRAWN) -> int:
    return min(n_followers, cap)


def _of(n_followers: int, cap: int = MAX_DRAWN) -> str:
    return f" (first {cap} of {n_followers} followers)" if n_followers > cap else ""


def study_figures(records: Mapping, delta: np.ndarray, scenario, out: Path, *, workers: int = 2,
                  parent_work: Callable[[], None] | None = None) -> list[Path]:
    """Write the study's PNGs into `out`; returns the paths written (in a fixed order).

    records: algorithm -> `etasmc_sitl.runlog.records.RunRecord`; delta (N, 3) the offsets; scenario the
    `etasmc_sitl.numerics.scenario.Scenario` that was run (for tau and the follower count). workers = 2 renders
    half of the figures in a forked child process (see `render`); 1 renders them all here.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    delta = np.asarray(delta, dtype=float)
    prop = records.get("proposed")
    jobs = []
    if prop is not None:
        jobs += [("trajectories.png", lambda: _trajectories(prop, delta)),
                 ("adaptive_gains.png", lambda: _adaptive_gains(prop)),
                 ("observer_follower1.png", lambda: _observer(prop, 0)),
                 ("measurement_error.png", lambda: _measurement_error(prop, scenario.proposed.tau))]
    if records:
        jobs += [("consensus_errors.png", lambda: _consensus_errors(records)),
                 ("event_raster.png", lambda: _event_raster(records))]
    if prop is not None and prop.n_followers >= 3:
        jobs.append(("input_follower3.png", lambda: _input(prop, 2)))
    written = render(jobs, out, workers=workers, parent_work=parent_work)
    log.debug("figures written: %s", ", ".join(p.name for p in written))
    return written


def render(jobs: list[tuple[str, Callable[[], Figure]]], out: Path, *, workers: int = 2,
           timeout_s: float = 120.0, parent_work: Callable[[], None] | None = None) -> list[Path]:
    """Build and save each (file name, figure factory) job; returns the paths in job order. `parent_work`,
    if given, runs in this process right after the fork (while the child draws), before this process's
    own figures.

    matplotlib holds the GIL while it draws, so threads do not help; with workers = 2 (and `os.fork`
    available) every other job (from the first) is rendered by a forked child, the rest here, which halves the
    wall time on two cores (~0.85 s of CPU for the study's 7 figures). The child only builds and saves figures
    (it reads the parent's arrays through copy-on-write memory, nothing is pickled) and leaves by `os._exit`,
    never running the parent's cleanup. If it fails or overruns `timeout_s`, its figures are rendered here: the
    result never depends on the fork having worked.
    """
    _import_matplotlib()  # once, here, before any fork: the child inherits the imported modules

    out = Path(out)
    paths = [out / name for name, _ in jobs]
    mine, theirs = list(range(len(jobs))), []
    pid = 0
    if workers >= 2 and len(jobs) >= 2 and hasattr(os, "fork"):
        theirs, mine = mine[0::2], mine[1::2]   # the child takes the larger half: the parent also hosts the
        #                                          study's parquet-writing thread
        pid = _fork()
        if pid == 0:  # the child
            code = 1
            try:
                for k in theirs:
                    save_png(jobs[k][1](), paths[k])
                code = 0
            except BaseException:  # report, then leave without unwinding into the parent's code
                traceback.print_exc()
                sys.stderr.flush()
            finally:
                os._exit(code)
    child_ok = True
    try:
        if parent_work is not None:
            parent_work()
        for k in mine:
            save_png(jobs[k][1](), paths[k])
    finally:  # never leave the child behind, even when a figure of ours fails
        if pid:
            child_ok = _wait_child(pid, timeout_s)
    if not child_ok:
        log.warning("figure child process %d failed or timed out; rendering its %d figures here", pid, len(theirs))
        for k in theirs:
            save_png(jobs[k][1](), paths[k])
    return paths


def _import_matplotlib() -> None:
    """Import every module the figures use. `matplotlib.figure` alone is ~0.3 s (it pulls in the axes, the
    projections and mplot3d); imported before the fork, the child does not pay it again. Importing here also
    keeps a child from waiting on an import lock that another thread of the parent held at the fork."""
    import matplotlib.backends.backend_agg  # noqa: F401
    import matplotlib.colors  # noqa: F401
    import matplotlib.figure  # noqa: F401
    import matplotlib.ticker  # noqa: F401
    import PIL.PngImagePlugin  # noqa: F401  (imported lazily by the first PNG save otherwise)


def _fork() -> int:
    """os.fork() (the modules the child needs are imported by then, see `_import_matplotlib`)."""
    with warnings.catch_warnings():
        # Python >= 3.12 warns that forking a multi-threaded process may deadlock the child (a lock held by
        # another thread stays locked). The child here takes no lock of those threads (they write parquet
        # with pyarrow; the child only draws with matplotlib and PIL), and a stuck child is killed by
        # `_wait_child`'s deadline and its figures redone in the parent.
        warnings.simplefilter("ignore", DeprecationWarning)
        return os.fork()


def _wait_child(pid: int, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status) == 0
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            return False
        time.sleep(0.002)


# -- helpers -------------------------------------------------------------------------------------------

def new_figure(width_in: float, height_in: float) -> Figure:
    """A figure on its own Agg canvas (no pyplot, no global state)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def save_png(fig: Figure, path: Path) -> None:
    """Save at the module's dpi with light PNG compression. Axes left on matplotlib's automatic tick locator get
    at most ~5 ticks: building and drawing tick artists is most of the cost of a line plot."""
    from matplotlib.ticker import AutoLocator, MaxNLocator

    for ax in fig.axes:
        for axis, nbins in ((ax.xaxis, 6), (ax.yaxis, 4)):
            if type(axis.get_major_locator()) is AutoLocator:
                axis.set_major_locator(MaxNLocator(nbins=nbins, steps=[1, 2, 2.5, 5, 10]))
    fig.savefig(path, dpi=DPI, pil_kwargs=_PNG)


def decimated(n_samples: int, step: int = DECIMATE, keep: np.ndarray | None = None) -> np.ndarray:
    """Sorted sample indices: every `step`-th, the last one, and every index in `keep` (clipped)."""
    idx = np.arange(0, n_samples, step)
    extra = [np.array([n_samples - 1])]
    if keep is not None and np.size(keep):
        k = np.asarray(keep, dtype=np.int64).ravel()
        extra.append(k[(k >= 0) & (k < n_samples)])
    return np.union1d(idx, np.concatenate(extra))


def held_steps(t_s: np.ndarray, applied: np.ndarray, event: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A held (ZOH) signal as step vertices for `drawstyle="steps-post"`: its value at the first sample and at
    each event sample, and the last value repeated at the final sample so the last step is drawn to the end.
    Exact, not decimated (the value only changes at events; the first sample matters for a window of a run)."""
    idx = np.union1d(np.flatnonzero(event), [0, t_s.size - 1])
    return t_s[idx], applied[idx]


# Titles are set with an explicit y (`set_title(y=1.0, label=...)`): a fixed title position spares matplotlib a
# search of the tick labels for overlaps at every draw.


def _colors(n: int) -> list:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return [cmap(i % 10) for i in range(n)]


# -- the figures ---------------------------------------------------------------------------------------

def _trajectories(rec, delta: np.ndarray) -> Figure:
    """Fig. 3: the formation in the x-y plane (top view) and the heights against time, proposed law."""
    ix = decimated(rec.t_s.size)
    t = rec.t_s[ix]
    N = _drawn(rec.n_followers)
    lead = rec.leader_pos[ix]
    pos = rec.xt[ix, :N] + lead[:, None, :] - delta[None, :N]     # x_i = xt_i + x0 - delta_i, (T', N, 3)
    col = _colors(N)
    fig = new_figure(10.0, 4.4)
    ax_xy, ax_z = fig.subplots(1, 2, width_ratios=(1.15, 1.0))
    ax_xy.plot(lead[:, 0], lead[:, 1], color="k", lw=1.6, label="leader")
    for i in range(N):
        ax_xy.plot(pos[:, i, 0], pos[:, i, 1], color=col[i], lw=1.0, label=f"follower {i + 1}")
        ax_xy.plot(pos[0, i, 0], pos[0, i, 1], "o", ms=4, mfc="none", color=col[i])
        ax_z.plot(t, pos[:, i, 2], color=col[i], lw=1.0)
    # the formation at the end: followers and leader, polygon closed
    end = pos[-1]
    ax_xy.plot(np.append(end[:, 0], end[0, 0]), np.append(end[:, 1], end[0, 1]), ":", color="0.4", lw=0.8)
    ax_xy.plot(lead[-1, 0], lead[-1, 1], "k*", ms=8)
    ax_xy.plot(end[:, 0], end[:, 1], "s", ms=4, color="0.3")
    ax_xy.set(xlabel="x (m)", ylabel="y (m)")
    ax_xy.set_title(y=1.0, label="top view (o start, squares end, * leader at end)", fontsize=9)
    ax_xy.set_aspect("equal", adjustable="datalim")
    ax_xy.legend(fontsize=7, loc="upper right")
    ax_z.plot(t, lead[:, 2], color="k", lw=1.6)
    ax_z.set(xlabel="t (s)", ylabel="z (m)")
    ax_z.set_title(y=1.0, label="heights", fontsize=9)
    ax_z.grid(alpha=0.3)
    fig.suptitle("Trajectories of the leader and the followers, proposed law (paper Fig. 3)"
                 + _of(rec.n_followers), fontsize=10)
    return fig


def _consensus_errors(records: Mapping) -> Figure:
    """Fig. 9: |xt_i(t)| of each algorithm, one panel per algorithm."""
    algs = list(records)
    fig = new_figure(10.0, 2.3 * len(algs) + 0.5)
    axes = np.atleast_1d(fig.subplots(len(algs), 1, sharex=True))
    for ax, alg in zip(axes, algs):
        rec = records[alg]
        ix = decimated(rec.t_s.size)
        err = np.linalg.norm(rec.xt[ix], axis=-1)
        col = _colors(_drawn(rec.n_followers))
        for i in range(_drawn(rec.n_followers)):
            ax.plot(rec.t_s[ix], err[:, i], color=col[i], lw=0.9, label=f"{i + 1}")
        mean = float(np.mean(np.linalg.norm(rec.xt, axis=-1)))
        ax.set(ylabel="|xt_i| (m)", ylim=(0, None))
        late = rec.t_s[ix] > TRANSIENT_S
        if late.any():  # keep the steady state readable: clip a start-up peak far above it, and say so
            steady, peak = float(err[late].max()), float(err.max())
            if peak > 4 * steady:
                ax.set_ylim(0, 2.5 * steady)
                ax.text(0.995, 0.96, f"start-up peak {peak:.2f} m clipped", transform=ax.transAxes, ha="right",
                        va="top", fontsize=7, color="0.3")
        ax.set_title(y=1.0, label=f"{_LABELS.get(alg, alg)}: mean over followers and samples {mean:.4f} m", fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(title="follower", fontsize=7, title_fontsize=7, ncol=_drawn(rec.n_followers),
                   loc="upper center")
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Consensus errors (paper Fig. 9)" + _of(rec.n_followers), fontsize=10)
    return fig


def _adaptive_gains(rec) -> Figure:
    """Fig. 4: the switching gain rho_i (10) and the adaptive gains K_0..K_2 (11) of every follower."""
    ix = decimated(rec.t_s.size)
    t = rec.t_s[ix]
    col = _colors(_drawn(rec.n_followers))
    fig = new_figure(10.0, 5.6)
    axes = fig.subplots(2, 2, sharex=True).ravel()
    series = [(rec.rho[ix], "rho_i = K0 + K1|xt| + K2|xt|^2 + tau")] + [
        (rec.K[ix, :, j], f"K{j}") for j in range(3)]
    for ax, (y, title) in zip(axes, series):
        for i in range(_drawn(rec.n_followers)):
            ax.plot(t, y[:, i], color=col[i], lw=0.9, label=f"{i + 1}")
        ax.set_title(y=1.0, label=title, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0].legend(title="follower", fontsize=7, title_fontsize=7, ncol=2, loc="upper right")
    for ax in axes[2:]:
        ax.set_xlabel("t (s)")
    fig.suptitle("Adaptive gains of the proposed law (paper Fig. 4)" + _of(rec.n_followers), fontsize=10)
    return fig


def _observer(rec, i: int) -> Figure:
    """Fig. 5: the observer's estimate dh of follower i against the true disturbance d, per axis, and G."""
    ix = decimated(rec.t_s.size)
    t = rec.t_s[ix]
    fig = new_figure(10.0, 6.4)
    axes = fig.subplots(4, 1, sharex=True)
    for c, ax in enumerate(axes[:3]):
        ax.plot(t, rec.disturbance[ix, c], color="k", lw=1.4, label="d (true)")
        ax.plot(t, rec.dh[ix, i, c], color="tab:red", lw=1.0, ls="--", label="dh (observer)")
        ax.set_ylabel(f"d_{_AXES[c]} (m/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[3].plot(t, rec.G[ix, i], color="tab:blue", lw=1.0)
    axes[3].set(ylabel="G", xlabel="t (s)")
    axes[3].grid(alpha=0.3)
    err = np.abs(rec.dh[:, i] - rec.disturbance)
    late = rec.t_s > TRANSIENT_S
    worst = float(err[late].max()) if late.any() else float("nan")
    fig.suptitle(f"Disturbance observer of follower {i + 1} (paper Fig. 5); "
                 f"max |dh - d| per axis after {TRANSIENT_S:g} s: {worst:.3f} m/s", fontsize=10)
    return fig


def _measurement_error(rec, tau: float) -> Figure:
    """Fig. 6: |e_i(t)| = |held - ideal| against the threshold tau, per follower (exact at events)."""
    N = _drawn(rec.n_followers, MAX_PANELS)
    ev = np.flatnonzero(rec.event[:, :N].any(axis=1))
    ix = decimated(rec.t_s.size, keep=np.concatenate((ev - 1, ev, ev + 1)))
    t = rec.t_s[ix]
    col = _colors(N)
    fig = new_figure(10.0, 1.35 * N + 0.7)
    axes = np.atleast_1d(fig.subplots(N, 1, sharex=True, sharey=True))
    for i, ax in enumerate(axes):
        ax.plot(t, rec.e_norm[ix, i], color=col[i], lw=0.7)
        ax.axhline(tau, color="k", ls="--", lw=0.8)
        ax.set_ylabel(f"|e_{i + 1}|", fontsize=8)
        ax.set_ylim(0, 1.6 * tau)
        ax.grid(alpha=0.3)
    axes[0].set_title(y=1.0, label=f"measurement error |e_i| = |held - ideal| and the threshold tau = {tau:g} "
                      "(dashed); "
                      "the first sample of each follower always fires (its |e| is off scale)", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle("Measurement error of the event trigger, proposed law (paper Fig. 6)"
                 + _of(rec.n_followers, MAX_PANELS), fontsize=10)
    return fig


def _event_raster(records: Mapping) -> Figure:
    """Fig. 7: the event instants of every follower and algorithm, over the run and over the start-up."""
    algs = list(records)
    rows, labels, colors = [], [], []
    alg_col = {"proposed": "tab:red", "alg37": "tab:blue", "alg27": "tab:green"}
    for alg in algs:
        rec = records[alg]
        for i in range(_drawn(rec.n_followers)):
            rows.append(rec.t_s[np.flatnonzero(rec.event[:, i])])
            labels.append(f"{alg} {i + 1} ({rows[-1].size})")
            colors.append(alg_col.get(alg, "k"))
    n = len(rows)
    t_end = float(max(records[a].t_s[-1] for a in algs))
    fig = new_figure(11.0, 0.24 * n + 1.6)
    ax_all, ax_zoom = fig.subplots(1, 2, sharey=True, width_ratios=(3.0, 1.0))
    pos = np.arange(n)[::-1]
    for ax in (ax_all, ax_zoom):
        ax.eventplot(rows, lineoffsets=pos, linelengths=0.8, linewidths=0.6, colors=colors)
        ax.axvspan(0.0, min(TRANSIENT_S, t_end), color="0.85", zorder=0)
        ax.set_xlabel("t (s)")
    ax_all.set_xlim(0, t_end)
    ax_all.set_yticks(pos, labels, fontsize=7)
    ax_all.set_title(y=1.0, label="events (row label: algorithm, follower, count); grey: start-up transient",
                     fontsize=8)
    zoom = min(1.5 * TRANSIENT_S, t_end)
    ax_zoom.set_xlim(0, zoom)
    ax_zoom.set_title(y=1.0, label=f"start-up burst, 0-{zoom:g} s", fontsize=8)
    fig.suptitle("Event instants (paper Fig. 7)" + _of(max(records[a].n_followers for a in algs)), fontsize=10)
    return fig


def _input(rec, i: int) -> Figure:
    """Fig. 8: the ideal control (13) of follower i against the event-triggered (held) control it applies."""
    ix = decimated(rec.t_s.size)
    ts, held = held_steps(rec.t_s, rec.applied[:, i], rec.event[:, i])
    fig = new_figure(10.0, 5.6)
    axes = fig.subplots(3, 1, sharex=True)
    for c, ax in enumerate(axes):
        ax.plot(rec.t_s[ix], rec.ideal[ix, i, c], color="0.45", lw=0.9, label="ideal ut (13)")
        ax.plot(ts, held[:, c], color="tab:red", lw=0.9, drawstyle="steps-post", label="applied (held at events)")
        ax.set_ylabel(f"ut_{_AXES[c]} (m/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2, loc="upper right")
    axes[-1].set_xlabel("t (s)")
    n_ev = int(rec.event[:, i].sum())
    fig.suptitle(f"Input of follower {i + 1}, relative form ut = u - u0 (paper Fig. 8): {n_ev} events", fontsize=10)
    return fig
