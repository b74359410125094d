"""analysis.study_figures (with analysis.plotting and analysis.render): the study's PNGs are written, complete,
and the same whether rendered on one process or two."""

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from analysis import plotting, render
from analysis import study_figures as figures
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import FollowersSpec, GraphSpec, TimeSpec, load_scenario

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
ALL = ["fig02_graph.png", "fig03_trajectories.png", "fig04_adaptive_gains.png", "fig05_observer_follower1.png",
       "fig06_measurement_error.png", "fig07_event_raster.png", "fig08_input_follower3.png",
       "fig09_consensus_errors.png"]


@pytest.fixture(scope="module")
def study():
    sc = dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=2.5))
    records = {alg: simulate(sc, alg) for alg in ("proposed", "alg37", "alg27")}
    return sc, records, np.asarray(sc.followers.delta, float)


def test_all_figures_written_with_their_paper_numbers(study, tmp_path):
    sc, records, delta = study
    paths = figures.study_figures(records, delta, sc, tmp_path)
    assert [p.name for p in paths] == ALL
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert 10_000 < len(data) < 1_000_000, (p.name, len(data))
        width = int.from_bytes(data[16:20], "big")
        assert width >= 7 * 150 - 1, (p.name, width)       # 150 dpi at a journal's ~7 in width


def test_forked_rendering_gives_the_same_files(study, tmp_path):
    sc, records, delta = study
    one = figures.study_figures(records, delta, sc, tmp_path / "one", workers=1)
    two = figures.study_figures(records, delta, sc, tmp_path / "two", workers=2)
    for a, b in zip(one, two):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_figures_of_algorithms_not_run_are_skipped(study, tmp_path):
    sc, records, delta = study
    paths = figures.study_figures({"alg37": records["alg37"]}, delta, sc, tmp_path)
    assert [p.name for p in paths] == ["fig02_graph.png", "fig07_event_raster.png", "fig09_consensus_errors.png"]


def test_a_failing_child_is_redone_in_the_parent(tmp_path, caplog):
    parent = os.getpid()

    def make():
        fig = plotting.new_figure(2, 2)
        fig.subplots().plot([0, 1], [0, 1])
        return fig

    def broken_in_child():
        if os.getpid() != parent:
            raise RuntimeError("child failure (expected by the test)")
        return make()

    # whichever half the child takes, it fails there; the parent must redo it
    paths = render.render([("a.png", broken_in_child), ("b.png", broken_in_child)], tmp_path, workers=2)
    assert [p.name for p in paths] == ["a.png", "b.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    assert "rendering its 1 figures here" in caplog.text


def test_decimated_keeps_every_kth_the_last_and_the_kept():
    np.testing.assert_array_equal(plotting.decimated(25, step=10), [0, 10, 20, 24])
    np.testing.assert_array_equal(plotting.decimated(25, step=10, keep=np.array([-1, 3, 10, 30])), [0, 3, 10, 20, 24])


def test_held_steps_are_exact_at_events():
    t = np.arange(6) * 0.1
    applied = np.array([[1.0], [1.0], [2.0], [2.0], [2.0], [5.0]])
    event = np.array([False, False, True, False, False, True])
    ts, vals = plotting.held_steps(t, applied, event)
    np.testing.assert_allclose(ts, [0.0, 0.2, 0.5])
    np.testing.assert_allclose(vals[:, 0], [1.0, 2.0, 5.0])


def test_many_followers_are_capped(tmp_path):
    """12 followers on a chain: at most 10 lines / raster rows and 5 panels per figure, the titles say so."""
    n = 12
    a = np.eye(n, k=-1)                         # follower i hears i - 1
    base = load_scenario(MISSION)
    angle = np.linspace(0, 2 * np.pi, n, endpoint=False)
    delta = np.stack((1.5 * np.cos(angle), 1.5 * np.sin(angle), np.zeros(n)), axis=-1)
    sc = dataclasses.replace(
        base, time=TimeSpec(dt_s=0.001, duration_s=1.0),
        graph=GraphSpec(adjacency=a.tolist(), leader=[1.0] + [0.0] * (n - 1)),
        followers=FollowersSpec(delta=delta.tolist(), initial_position=(delta * 0.8 + [3.0, 0.0, 2.0]).tolist()))
    records = {alg: simulate(sc, alg) for alg in ("proposed", "alg37")}
    assert figures._event_raster(records).axes[0].get_yticks().size == 2 * figures.MAX_DRAWN
    assert len(figures._measurement_error(records["proposed"], 0.35).axes) == figures.MAX_PANELS
    assert len(figures._consensus_errors(records).axes[0].lines) == figures.MAX_DRAWN
    assert "first 10 of 12" in figures._adaptive_gains(records["proposed"]).get_suptitle()
    paths = figures.study_figures(records, delta, sc, tmp_path, workers=1)
    assert len(paths) == 8


@pytest.mark.parametrize("fmt, magic", [("svg", b"<?xml"), ("pdf", b"%PDF")])
def test_vector_formats(study, tmp_path, fmt, magic):
    sc, records, delta = study
    paths = figures.study_figures({"proposed": records["proposed"]}, delta, sc, tmp_path, fmt=fmt, workers=1)
    assert paths and all(p.suffix == f".{fmt}" and p.read_bytes().startswith(magic) for p in paths)


def test_an_unknown_format_is_refused(study, tmp_path):
    sc, records, delta = study
    with pytest.raises(ConfigError, match="figure format 'jpg' is not one of png, svg, pdf"):
        figures.study_figures(records, delta, sc, tmp_path, fmt="jpg")


def test_consensus_errors_share_one_scale_and_overlay_the_means(study):
    _, records, _ = study
    fig = figures._consensus_errors(records)
    axes = fig.axes[:4]
    assert len({ax.get_ylim() for ax in axes}) == 1 and axes[0].get_yscale() == "log"
    assert [ax.get_title(loc="left")[:3] for ax in axes] == ["(a)", "(b)", "(c)", "(d)"]
    assert "proposed" in axes[0].get_title(loc="left") and "Alg 27" in axes[1].get_title(loc="left")
    assert len(axes[3].lines) == 3       # one mean per algorithm
    # the overlay's proposed line is the mean over followers of |xt|
    rec = records["proposed"]
    ix = plotting.decimated(rec.t_s.size)
    np.testing.assert_allclose(axes[3].lines[0].get_ydata(), np.linalg.norm(rec.xt[ix], axis=-1).mean(axis=1))
    assert all(ax.get_ylabel().endswith("(m)") for ax in axes)


def test_every_axis_is_labelled_with_units(study):
    sc, records, delta = study
    prop = records["proposed"]
    for fig in (figures._adaptive_gains(prop), figures._observer(prop, 0), figures._measurement_error(prop, 0.35),
                figures._input(prop, 2), figures._trajectories(prop, delta)):
        for ax in fig.axes:
            assert "(" in ax.get_ylabel(), (fig.get_suptitle(), ax.get_ylabel())
    gains = figures._adaptive_gains(prop)
    assert [ax.get_ylabel() for ax in gains.axes] == ["rho_i (m/s)", "K0 (m/s)", "K1 (1/s)", "K2 (1/(m s))"]


def test_measurement_error_has_tau_and_a_scale_set_by_tau(study):
    _, records, _ = study
    fig = figures._measurement_error(records["proposed"], 0.35)
    for ax in fig.axes:
        assert ax.get_ylim() == pytest.approx((0.0, 1.6 * 0.35))
        assert any(np.allclose(line.get_ydata(), 0.35) for line in ax.lines[1:])


def test_topology_draws_one_arrow_per_link():
    """Fig. 13's graph: 3 follower-follower links (a_13, a_21, a_23) and 3 leader links."""
    from matplotlib.patches import FancyArrowPatch

    fig = plotting.topology([[0, 0, 1], [1, 0, 1], [0, 0, 0]], [1, 1, 1], title="t")
    arrows = [p for p in fig.axes[0].patches if isinstance(p, FancyArrowPatch)]
    assert len(arrows) == 6
    assert "-1" in fig.texts[0].get_text()      # the Laplacian is printed beside it



def test_topology_refuses_a_graph_of_the_wrong_shape():
    with pytest.raises(ConfigError, match=r"adjacency of shape \(2, 3\).*expected an \(N, N\)"):
        plotting.topology([[0, 1, 0], [1, 0, 0]], [1, 1], title="t")


def test_fig5_of_a_run_within_the_transient_says_so_instead_of_nan():
    sc = dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=1.5))
    title = figures._observer(simulate(sc, "proposed"), 0).get_suptitle()
    assert title.endswith("the run ends within the 2 s transient") and "nan" not in title
