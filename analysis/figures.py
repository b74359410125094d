"""Figures of the numerical study (the paper's Figs. 2-9), written into a run folder as PNG (or SVG, PDF).

`study_figures(records, delta, scenario, out)` is called by `etasmc_sitl.numerics.cli.write_study_run` while the
parquet file is written on the other core, so it is built for speed:
- no pyplot: every figure is a `matplotlib.figure.Figure` on its own `FigureCanvasAgg` (no global state, safe
  beside other threads; the house style is an `rc_context` around each figure, see `styled`), light PNG
  compression;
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

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.stats import TRANSIENT_S

if TYPE_CHECKING:
    from matplotlib.figure import Figure

# matplotlib itself (~0.3-0.5 s to import) is imported on first use, inside `study_figures`, which the study
# calls while its parquet file is being written on the other core: the import overlaps that write.

log = logging.getLogger(__name__)

DECIMATE = 20          # plot every 20th sample of continuous signals (1501 points over 30 s: ~2 per pixel)
DPI = 150
FORMATS = ("png", "svg", "pdf")
_PNG = {"compress_level": 1}   # zlib level 1: ~3x faster than the default 6 for these line plots
# no dates in vector files: the same run gives the same bytes (and forked = serial rendering)
_METADATA = {"svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}
_LABELS = {"proposed": "proposed ET-ASMC", "alg37": "Alg 37 (Nair et al.)", "alg27": "Alg 27 (Zhu et al.)"}
ALG_COLORS = {"proposed": "tab:red", "alg37": "tab:blue", "alg27": "tab:green"}
PAPER_ORDER = ("proposed", "alg27", "alg37")   # Fig. 9 (a), (b), (c)
# The house style: sizes for a figure printed about 7.5 inches wide (a journal's full width)
STYLE = {"font.size": 8.0, "axes.titlesize": 8.5, "axes.labelsize": 8.0, "xtick.labelsize": 7.5,
         "ytick.labelsize": 7.5, "legend.fontsize": 7.0, "legend.title_fontsize": 7.0, "figure.titlesize": 9.5,
         "lines.linewidth": 1.0, "axes.linewidth": 0.7, "grid.linewidth": 0.5, "figure.dpi": DPI,
         "savefig.dpi": DPI}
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


def check_format(fmt: str) -> str:
    """The figure format, checked: one of FORMATS."""
    if fmt not in FORMATS:
        raise ConfigError(f"figure format {fmt!r} is not one of {', '.join(FORMATS)}")
    return fmt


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
    prop = records.get("proposed")
    make = {}
    graph = scenario.graph
    if len(graph.leader) <= MAX_GRAPH_NODES:
        make["fig02_graph"] = lambda: topology(
            graph.adjacency, graph.leader, title="Fig. 2. Communication network in the simulation")
    if prop is not None:
        make["fig03_trajectories"] = lambda: _trajectories(prop, delta)
        make["fig04_adaptive_gains"] = lambda: _adaptive_gains(prop)
        make["fig05_observer_follower1"] = lambda: _observer(prop, 0)
        make["fig06_measurement_error"] = lambda: _measurement_error(prop, scenario.proposed.tau)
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


def split_jobs(costs: list[float]) -> tuple[list[int], list[int]]:
    """(child's, parent's) job indices: longest first, each to the lighter side, the child taking ties
    (the parent also runs `parent_work`). Each side keeps the jobs' order."""
    child, parent, load = [], [], [0.0, 0.0]
    for k in sorted(range(len(costs)), key=lambda k: -costs[k]):
        side = 0 if load[0] <= load[1] else 1
        (child if side == 0 else parent).append(k)
        load[side] += costs[k]
    return sorted(child), sorted(parent)


def render(jobs: list[tuple[str, Callable[[], Figure]]], out: Path, *, workers: int = 2,
           timeout_s: float = 120.0, parent_work: Callable[[], None] | None = None,
           costs: list[float] | None = None) -> list[Path]:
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
        # the child takes every other job, or, given `costs` (seconds per job), a balanced half
        theirs, mine = split_jobs(costs) if costs is not None else (mine[0::2], mine[1::2])
        pid = _fork()
        if pid == 0:  # the child
            code = 1
            try:
                for k in theirs:
                    _build_and_save(jobs[k][1], paths[k])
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
            _build_and_save(jobs[k][1], paths[k])
    finally:  # never leave the child behind, even when a figure of ours fails
        if pid:
            child_ok = _wait_child(pid, timeout_s)
    if not child_ok:
        log.warning("figure child process %d failed or timed out; rendering its %d figures here", pid, len(theirs))
        for k in theirs:
            _build_and_save(jobs[k][1], paths[k])
    return paths


def _build_and_save(factory: Callable[[], Figure], path: Path) -> None:
    with styled():
        save_figure(factory(), path)


def styled():
    """The house style (STYLE) as a context: figures built and saved inside it get its sizes."""
    from matplotlib import rc_context

    return rc_context(STYLE)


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

def new_figure(width_in: float, height_in: float, layout: str | None = None) -> Figure:
    """A figure on its own Agg canvas (no pyplot, no global state); layout "constrained" keeps labels from
    overlapping (at some cost per draw)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig: Figure, path: Path) -> None:
    """Save in the format of the path's suffix (png, svg, pdf) at DPI, PNGs with light compression. Axes left on
    matplotlib's automatic tick locator get at most ~5 ticks: building and drawing tick artists is most of the
    cost of a line plot."""
    from matplotlib.ticker import AutoLocator, MaxNLocator

    path = Path(path)
    fmt = check_format(path.suffix.lstrip(".").lower())
    for ax in fig.axes:
        for axis, nbins in ((ax.xaxis, 6), (ax.yaxis, 4)):
            if type(axis.get_major_locator()) is AutoLocator:
                axis.set_major_locator(MaxNLocator(nbins=nbins, steps=[1, 2, 2.5, 5, 10]))
    if fmt == "png" and fig.dpi == DPI:
        # drawn here and written as RGB: PIL's PNG encoder (its filtering, not zlib) costs ~40 % less without
        # the alpha channel of matplotlib's RGBA buffer (every figure is opaque anyway)
        from PIL import Image

        if fig.canvas is None or not hasattr(fig.canvas, "buffer_rgba"):
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            FigureCanvasAgg(fig)
        fig.canvas.draw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        Image.fromarray(np.ascontiguousarray(rgb)).save(path, format="png", dpi=(DPI, DPI), **_PNG)
    elif fmt == "png":
        fig.savefig(path, dpi=DPI, pil_kwargs=_PNG)
    else:
        fig.savefig(path, dpi=DPI, format=fmt, metadata=_METADATA[fmt])


save_png = save_figure   # the name the sensitivity and sweep reports use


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

MAX_GRAPH_NODES = 20   # followers up to which the communication graph is drawn


def follower_color(i: int):
    """The colour of follower i (1-based) in every figure, numerical and flight: tab10 in order."""
    from matplotlib import colormaps

    return colormaps["tab10"]((i - 1) % 10)


def topology(adjacency, leader, *, title: str, names: list[str] | None = None) -> Figure:
    """The communication graph (paper Figs. 2 and 13), in layers: the leader 0 on top, each follower one row
    below the nearest agent it hears (its distance from the leader), in its colour; an arrow j -> i for every
    a_ij > 0 (follower i hears j) and 0 -> i for every b_i > 0, weights written where they are not 1; beside it
    the Laplacian L and the leader matrix B."""
    from matplotlib.patches import Circle, FancyArrowPatch

    a = np.asarray(adjacency, float)
    b = np.asarray(leader, float)
    n = b.size
    if b.ndim != 1 or a.shape != (n, n):
        raise ConfigError(f"graph: adjacency of shape {a.shape} and leader of shape {b.shape}; expected an (N, N) "
                          "adjacency and N leader weights")
    names = names or ["0"] + [str(i) for i in range(1, n + 1)]
    depth = np.full(n + 1, -1)
    depth[0] = 0
    frontier = [0]
    while frontier:                       # breadth first along the information flow
        nxt = []
        for j in frontier:
            for i in range(n):
                heard = b[i] > 0 if j == 0 else a[i, j - 1] > 0
                if heard and depth[i + 1] < 0:
                    depth[i + 1] = depth[j] + 1
                    nxt.append(i + 1)
        frontier = nxt
    depth[depth < 0] = depth.max() + 1    # followers the leader does not reach: a row of their own
    xy = np.zeros((n + 1, 2))
    for d in np.unique(depth):
        members = np.flatnonzero(depth == d)
        xy[members, 0] = np.arange(members.size) - 0.5 * (members.size - 1)
        xy[members, 1] = -float(d)
    width = max(1.0, float(np.ptp(xy[:, 0])))
    r = 0.17
    fig = new_figure(7.0, 1.0 + 0.95 * (depth.max() + 1))
    ax = fig.subplots()
    fig.subplots_adjust(left=0.02, right=0.56, top=0.86, bottom=0.03)
    edges = [(j + 1, i + 1, a[i, j], "tab:blue") for i in range(n) for j in range(n) if a[i, j] > 0 and i != j]
    edges += [(0, i + 1, b[i], "0.15") for i in range(n) if b[i] > 0]
    unit = all(abs(w - 1.0) < 1e-12 for _, _, w, _ in edges)
    for src, dst, w, color in edges:
        same_row = depth[src] == depth[dst]
        rad = 0.45 if same_row else (0.0 if src == 0 else 0.12)
        ax.add_patch(FancyArrowPatch(xy[src], xy[dst], arrowstyle="-|>", mutation_scale=10, lw=1.0, color=color,
                                     shrinkA=14, shrinkB=14, connectionstyle=f"arc3,rad={rad}"))
        if not unit:
            mid = 0.5 * (xy[src] + xy[dst])
            ax.text(mid[0], mid[1], f"{w:g}", fontsize=7, ha="center", va="center", color=color,
                    bbox={"fc": "white", "ec": "none", "pad": 0.5})
    for k in range(n + 1):
        fc = "black" if k == 0 else follower_color(k)
        ax.add_patch(Circle(xy[k], r, fc=fc, ec="black", lw=0.8, zorder=3))
        ax.text(xy[k, 0], xy[k, 1], names[k], color="white", ha="center", va="center", fontsize=8, zorder=4,
                fontweight="bold")
    ax.set_xlim(-0.5 * width - 0.6, 0.5 * width + 0.6)
    ax.set_ylim(-depth.max() - 0.6, 0.45)
    ax.set_aspect("equal")
    ax.axis("off")
    ax.text(0.0, 1.0, "blue: a follower hears a follower (a_ij)\nblack: it hears the leader (b_i)",
            transform=ax.transAxes, fontsize=7, va="top")
    lap = np.diag(a.sum(axis=1)) - a
    if n <= 8:
        def mat(m):
            return "\n".join(" ".join(f"{v:4g}" for v in row) for row in m)
        fig.text(0.6, 0.8, f"L = D - A\n{mat(lap)}\n\nB = diag(b)\n{mat(np.diag(b))}", family="monospace",
                 fontsize=7.5, va="top")
    fig.suptitle(title, fontsize=9.5)
    return fig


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
    algs = [a for a in PAPER_ORDER if a in records] + [a for a in records if a not in PAPER_ORDER]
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
        ax.set_title(y=1.0, loc="left", label=f"({letters[k]}) {_LABELS.get(alg, alg)}: mean over followers and "
                     f"samples {mean:.4f} m")
        ax.grid(alpha=0.3, which="major")
    ax = axes[n]
    for alg, (t, m) in means.items():
        ax.plot(t, m, color=ALG_COLORS.get(alg, "k"), lw=1.0, label=_LABELS.get(alg, alg))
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
    worst = float(err[late].max()) if late.any() else float("nan")
    fig.suptitle(f"Fig. 5. Disturbance observer of follower {i + 1}; "
                 f"max |dh - d| per axis after {TRANSIENT_S:g} s: {worst:.3f} m/s")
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
    algs = [a for a in PAPER_ORDER if a in records] + [a for a in records if a not in PAPER_ORDER]
    rows, labels, colors = [], [], []
    for alg in algs:
        rec = records[alg]
        for i in range(_drawn(rec.n_followers)):
            rows.append(rec.t_s[np.flatnonzero(rec.event[:, i])])
            labels.append(f"{alg} {i + 1} ({rows[-1].size})")
            colors.append(ALG_COLORS.get(alg, "k"))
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
