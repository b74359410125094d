"""Every kind of figure the analysis package makes, rendered through its report from small inputs (synthetic flight
run folders, a 2.5 s numerical study, the committed example tables of analysis/examples/): no text (titles, axis
and tick labels, legends, colour-bar labels, suptitles, figure texts) leaves the canvas, no text says "nan", and
the PNG written is the canvas checked.

A figure kind is a function of `analysis` that calls `new_figure`; they are found in the source, so a new kind
fails here until a report below renders it."""

from __future__ import annotations

import ast
import dataclasses
import importlib
import json
import pkgutil
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import analysis
from analysis import plotting

from flight_folders import FAN, make_flight_run

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "analysis" / "examples"
TOLERANCE_PX = 1.0
NAN = re.compile(r"(?i:\bnan\b)|\bNone\b")


def figure_kinds() -> list[str]:
    """`module.function` of every function of the analysis package whose own body calls `new_figure`."""
    kinds = []
    for path in sorted((ROOT / "analysis").glob("*.py")):
        tree = ast.parse(path.read_text())
        for fn in ast.walk(tree):
            if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)) or fn.name == "new_figure":
                continue
            todo, calls = list(fn.body), False
            while todo:
                node = todo.pop()
                if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda, ast.ClassDef)):
                    continue            # its own kind (or a lambda: not one)
                if isinstance(node, ast.Call):
                    f = node.func
                    calls |= (f.id if isinstance(f, ast.Name) else getattr(f, "attr", "")) == "new_figure"
                todo.extend(ast.iter_child_nodes(node))
            if calls:
                kinds.append(f"analysis.{path.stem}.{fn.name}")
    return kinds


KINDS = figure_kinds()


def texts_off_canvas(fig, tolerance_px: float = TOLERANCE_PX) -> tuple[list[str], list[str]]:
    """(the texts and legends drawn that reach outside the figure's canvas by more than `tolerance_px`, the texts
    drawn that say nan or None), from a draw of the figure on its own canvas: every Text (titles, labels, tick
    labels, legend entries, colour-bar labels, suptitles, figure texts) and Legend that draws itself, with its
    window extent in that draw (clipped to its clip box, if it has one)."""
    from matplotlib.legend import Legend
    from matplotlib.text import Text
    from matplotlib.transforms import Bbox

    drawn = []
    text_draw, legend_draw = Text.draw, Legend.draw

    def on_text(self, renderer):
        text_draw(self, renderer)
        if self.get_visible() and self.get_text():
            box = self.get_window_extent(renderer)
            if self.get_clip_on() and self.get_clip_box() is not None:
                box = Bbox.intersection(box, self.get_clip_box())
            if box is not None:
                drawn.append((self.get_text(), box))

    def on_legend(self, renderer):
        legend_draw(self, renderer)
        if self.get_visible():
            drawn.append(("(legend frame)", self.get_window_extent(renderer)))

    Text.draw, Legend.draw = on_text, on_legend
    try:
        fig.canvas.draw()
    finally:
        Text.draw, Legend.draw = text_draw, legend_draw
    w, h = fig.bbox.width, fig.bbox.height
    off = [f"{text[:60]!r} spans x {b.x0:.0f}..{b.x1:.0f}, y {b.y0:.0f}..{b.y1:.0f} on a {w:.0f} x {h:.0f} canvas"
           for text, b in drawn
           if b.x0 < -tolerance_px or b.y0 < -tolerance_px or b.x1 > w + tolerance_px or b.y1 > h + tolerance_px]
    return off, [text for text, _ in drawn if NAN.search(text)]


@dataclasses.dataclass
class Rendered:
    kind: str
    fig: object
    saved: list[Path] = dataclasses.field(default_factory=list)
    off_canvas: list[str] = dataclasses.field(default_factory=list)
    nan_texts: list[str] = dataclasses.field(default_factory=list)
    png_px: list[tuple[int, int, int, int]] = dataclasses.field(default_factory=list)  # (file w, h, canvas w, h)


def _render_every_report(tmp: Path) -> None:
    """Every report of the analysis package that draws, on small inputs."""
    from analysis import compare, sensitivity, sitl_fronts, study_figures, sweep_numerical, sweep_report
    from etasmc_sitl.numerics.engine import simulate
    from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario

    # flights: both laws, fan on (wind map, truth) and calm; each law alone (the narrow top-down view)
    runs = tmp / "flights"
    on = make_flight_run(runs, "fan_on", "fan", str(FAN), {"proposed": 1.0, "alg37": 1.5}, truth=True)
    calm = make_flight_run(runs, "fan_off", "calm", "", {"proposed": 0.5, "alg37": 0.6})
    alone = make_flight_run(runs, "proposed_alone", "fan", str(FAN), {"proposed": 1.0}, truth=True)
    baseline = make_flight_run(runs, "alg37_alone", "calm", "", {"alg37": 1.0}, fan_zone=False)
    compare.write_report([on, calm], tmp / "compare")
    compare.write_report([alone], tmp / "alone")
    compare.write_report([baseline], tmp / "baseline")
    # the numerical study's Figs. 2-9, rendered here (workers=1: a forked child's figures are not seen)
    sc = dataclasses.replace(load_scenario(ROOT / "missions" / "numerical_study.toml"),
                             time=TimeSpec(dt_s=0.001, duration_s=2.5))
    records = {alg: simulate(sc, alg) for alg in ("proposed", "alg37", "alg27")}
    study_figures.study_figures(records, np.asarray(sc.followers.delta, float), sc, tmp / "study", workers=1)
    # the sensitivity study's report, from its committed run folder
    shutil.copytree(EXAMPLES / "sensitivity", tmp / "sensitivity")
    sensitivity.write_report(tmp / "sensitivity")
    # a numerical sweep's figures, from its committed per-scenario table
    ps = pd.read_csv(EXAMPLES / "sweep" / "per_scenario.csv")
    manifest = json.loads((EXAMPLES / "sweep" / "manifest.json").read_text())
    algs, params = manifest["algorithms"], sweep_numerical.varied_parameters(ps, manifest)
    (tmp / "sweep").mkdir()
    sweep_numerical.distribution_figure(ps, algs, tmp / "sweep")
    sweep_numerical.effects_figure(sweep_numerical.parameter_effects(ps, sweep_numerical.comparisons(ps, algs),
                                                                     params, algs), params, algs, tmp / "sweep")
    # a fan study's report, from its committed rows
    fan = tmp / "fan_study"
    (fan / "rows").mkdir(parents=True)
    shutil.copy(EXAMPLES / "fan_study" / "manifest.json", fan / "manifest.json")
    pd.read_csv(EXAMPLES / "fan_study" / "rows.csv").to_parquet(fan / "rows" / "part-00000.parquet")
    sweep_report.write_report(fan)
    # the flight fronts, from their committed tables
    sitl_fronts.figure(pd.read_csv(EXAMPLES / "fronts" / "fronts_flights.csv"),
                       pd.read_csv(EXAMPLES / "fronts" / "fronts_settings.csv"), tmp / "fronts.png")


@pytest.fixture(scope="module")
def rendered(tmp_path_factory) -> list[Rendered]:
    """Every figure made while the reports run, each checked when it is saved (in the saver's style context)."""
    made: dict[int, Rendered] = {}
    new_figure, save_figure = plotting.new_figure, plotting.save_figure

    def recording_new_figure(*args, **kwargs):
        caller = sys._getframe(1)
        fig = new_figure(*args, **kwargs)
        made[id(fig)] = Rendered(f"{caller.f_globals['__name__']}.{caller.f_code.co_name}", fig)
        return fig

    def checking_save_figure(fig, path):
        r = made[id(fig)]
        off, nan = texts_off_canvas(fig)
        r.off_canvas += off
        r.nan_texts += nan
        save_figure(fig, path)
        r.saved.append(Path(path))
        if Path(path).suffix == ".png":
            head = Path(path).read_bytes()[:24]
            r.png_px.append((int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big"),
                             *fig.canvas.get_width_height()))

    with pytest.MonkeyPatch.context() as mp:
        modules = [importlib.import_module(f"analysis.{m.name}") for m in pkgutil.iter_modules(analysis.__path__)]
        for mod in modules:
            for name, new in (("new_figure", recording_new_figure), ("save_figure", checking_save_figure),
                              ("save_png", checking_save_figure)):
                if getattr(mod, name, None) in (new_figure, save_figure):
                    mp.setattr(mod, name, new)
        _render_every_report(tmp_path_factory.mktemp("reports"))
    return list(made.values())


def test_the_figure_kinds_are_found_in_the_source():
    assert {"analysis.flight_views.topdown", "analysis.flight_figures.observer_tracking_figure",
            "analysis.study_figures._observer", "analysis.sensitivity.sensitivity_figures",
            "analysis.plotting.topology", "analysis.compare.events_vs_error"} <= set(KINDS)
    assert "analysis.plotting.new_figure" not in KINDS


def test_no_text_leaves_the_canvas_of_any_figure_kind(rendered):
    """One test over every kind (the reports render once per test process; each kind's faults are listed)."""
    faults = []
    for kind in KINDS:
        mine = [r for r in rendered if r.kind == kind]
        if not mine:
            faults.append(f"{kind} makes figures but no report here rendered one: add an input that draws it")
        for r in mine:
            name = r.saved[0].name if r.saved else "(never saved)"
            faults += [f"{kind}: a figure made and never saved"] if not r.saved else []
            faults += [f"{kind} ({name}): off the canvas: {o}" for o in r.off_canvas]
            faults += [f"{kind} ({name}): a text says nan or None: {t!r}" for t in r.nan_texts]
            faults += [f"{kind} ({name}): the file is {fw} x {fh} px, the canvas checked {cw} x {ch}"
                       for fw, fh, cw, ch in r.png_px if (fw, fh) != (cw, ch)]
    assert {r.kind for r in rendered} <= set(KINDS)
    # the case of the issue: one law's top-down view, 720 px wide at 150 dpi, cut its title, y label and
    # colour-bar label
    narrow = [r for r in rendered if r.kind == "analysis.flight_views.topdown" and r.fig.bbox.width < 800]
    assert any(r.fig.axes[-1].get_ylabel().startswith("wind speed") for r in narrow)
    assert not faults, "\n".join(faults)


def test_the_check_sees_text_off_the_canvas():
    """The check itself: a suptitle wider than its figure, a y label pushed off the left edge, a legend hung
    off the right edge and a "nan" title are found; the same figure laid out to fit passes."""
    with plotting.styled():
        fig = plotting.new_figure(3.0, 2.0)
        ax = fig.subplots()
        fig.subplots_adjust(left=0.01, right=0.7)
        ax.plot([0, 1], [0, 1], label="a line with a long legend entry")
        ax.set_ylabel("y label (m)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
        ax.set_title(f"corr {float('nan'):.2f}")
        fig.suptitle("a title far wider than this small figure of three inches, on both sides")
        off, nan = texts_off_canvas(fig)
    assert any("y label" in o for o in off) and any("a title far wider" in o for o in off)
    assert any("(legend frame)" in o for o in off) and any("a line with" in o for o in off)
    assert nan == ["corr nan"]
    with plotting.styled():
        fits = plotting.new_figure(3.0, 2.0, layout="constrained")
        ax = fits.subplots()
        ax.plot([0, 1], [0, 1])
        ax.set_ylabel("y label (m)")
        plotting.suptitle_within(fits, "a title far wider than this small figure of three inches, on both sides")
        assert texts_off_canvas(fits) == ([], [])
    assert "\n" in fits.get_suptitle()
