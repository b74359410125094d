"""The plotting toolkit every report of `analysis` draws with: figures on their own Agg canvas (no pyplot, no
global state), the house style, saving as PNG (light compression), SVG or PDF, decimation of long signals, held
(ZOH) signals as steps, one colour per follower, and the communication graph (the paper's Figs. 2 and 13).

Each law's colour, marker and labels are the registry's (`etasmc_sitl.laws.registry.Law`); a follower's colour
is `follower_color`. matplotlib is imported inside the functions: importing this module costs nothing.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from etasmc_sitl.errors import ConfigError

if TYPE_CHECKING:
    from matplotlib.figure import Figure

DECIMATE = 20          # plot every 20th sample of continuous signals (1501 points over 30 s: ~2 per pixel)
DPI = 150
FORMATS = ("png", "svg", "pdf")
_PNG = {"compress_level": 1}   # zlib level 1: ~3x faster than the default 6 for these line plots
# no dates in vector files: the same run gives the same bytes (and forked = serial rendering)
_METADATA = {"svg": {"Date": None}, "pdf": {"CreationDate": None, "ModDate": None}}
# The house style: sizes for a figure printed about 7.5 inches wide (a journal's full width)
STYLE = {"font.size": 8.0, "axes.titlesize": 8.5, "axes.labelsize": 8.0, "xtick.labelsize": 7.5,
         "ytick.labelsize": 7.5, "legend.fontsize": 7.0, "legend.title_fontsize": 7.0, "figure.titlesize": 9.5,
         "lines.linewidth": 1.0, "axes.linewidth": 0.7, "grid.linewidth": 0.5, "figure.dpi": DPI,
         "savefig.dpi": DPI}
MAX_GRAPH_NODES = 20   # followers up to which the communication graph is drawn


def check_format(fmt: str) -> str:
    """The figure format, checked: one of FORMATS."""
    if fmt not in FORMATS:
        raise ConfigError(f"figure format {fmt!r} is not one of {', '.join(FORMATS)}")
    return fmt


def styled():
    """The house style (STYLE) as a context: figures built and saved inside it get its sizes."""
    from matplotlib import rc_context

    return rc_context(STYLE)


def new_figure(width_in: float, height_in: float, layout: str | None = None) -> Figure:
    """A figure on its own Agg canvas (no pyplot, no global state); layout "constrained" keeps labels from
    overlapping (at some cost per draw)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, layout=layout)
    FigureCanvasAgg(fig)
    return fig


def suptitle_within(fig: Figure, text: str, **kwargs):
    """`fig.suptitle(text, **kwargs)`, broken at spaces into the fewest lines that each fit in the figure's width
    (a title as long as a wide figure's would run off both edges of a narrow one); returns the title."""
    title = fig.suptitle(text, **kwargs)
    renderer = fig.canvas.get_renderer()
    room = 0.96 * fig.bbox.width

    def fits(line: str) -> bool:
        title.set_text(line)
        return title.get_window_extent(renderer).width <= room

    if fits(text):
        return title
    lines, line = [], ""
    for word in text.split(" "):
        if line and not fits(f"{line} {word}"):
            lines.append(line)
            line = word
        else:
            line = f"{line} {word}".strip()
    title.set_text("\n".join(lines + [line]))
    return title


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
