"""analysis.figures: the study's PNGs are written, complete, and the same whether rendered on one process or two."""

import dataclasses
import os
from pathlib import Path

import numpy as np
import pytest

from analysis import figures
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import FollowersSpec, GraphSpec, TimeSpec, load_scenario

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
ALL = ["trajectories.png", "adaptive_gains.png", "observer_follower1.png", "measurement_error.png",
       "consensus_errors.png", "event_raster.png", "input_follower3.png"]


@pytest.fixture(scope="module")
def study():
    sc = dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=2.5))
    records = {alg: simulate(sc, alg) for alg in ("proposed", "alg37", "alg27")}
    return sc, records, np.asarray(sc.followers.delta, float)


def test_all_seven_figures_written_and_plausible(study, tmp_path):
    sc, records, delta = study
    paths = figures.study_figures(records, delta, sc, tmp_path)
    assert [p.name for p in paths] == ALL
    for p in paths:
        data = p.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert 10_000 < len(data) < 1_000_000, (p.name, len(data))


def test_forked_rendering_gives_the_same_files(study, tmp_path):
    sc, records, delta = study
    one = figures.study_figures(records, delta, sc, tmp_path / "one", workers=1)
    two = figures.study_figures(records, delta, sc, tmp_path / "two", workers=2)
    for a, b in zip(one, two):
        assert a.read_bytes() == b.read_bytes(), a.name


def test_figures_of_algorithms_not_run_are_skipped(study, tmp_path):
    sc, records, delta = study
    paths = figures.study_figures({"alg37": records["alg37"]}, delta, sc, tmp_path)
    assert [p.name for p in paths] == ["consensus_errors.png", "event_raster.png"]


def test_a_failing_child_is_redone_in_the_parent(tmp_path, caplog):
    parent = os.getpid()

    def make():
        fig = figures.new_figure(2, 2)
        fig.subplots().plot([0, 1], [0, 1])
        return fig

    def broken_in_child():
        if os.getpid() != parent:
            raise RuntimeError("child failure (expected by the test)")
        return make()

    # whichever half the child takes, it fails there; the parent must redo it
    paths = figures.render([("a.png", broken_in_child), ("b.png", broken_in_child)], tmp_path, workers=2)
    assert [p.name for p in paths] == ["a.png", "b.png"]
    assert all(p.stat().st_size > 0 for p in paths)
    assert "rendering its 1 figures here" in caplog.text


def test_decimated_keeps_every_kth_the_last_and_the_kept():
    np.testing.assert_array_equal(figures.decimated(25, step=10), [0, 10, 20, 24])
    np.testing.assert_array_equal(figures.decimated(25, step=10, keep=np.array([-1, 3, 10, 30])), [0, 3, 10, 20, 24])


def test_held_steps_are_exact_at_events():
    t = np.arange(6) * 0.1
    applied = np.array([[1.0], [1.0], [2.0], [2.0], [2.0], [5.0]])
    event = np.array([False, False, True, False, False, True])
    ts, vals = figures.held_steps(t, applied, event)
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
    assert len(paths) == 7

