"""The two engines of the numerical study agree: the numba kernel against the numpy reference that steps
the pure law functions (python-control's nlsys_test style cross-check)."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.numerics import kernels
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.runlog.records import RunRecord
from etasmc_sitl.numerics.scenario import load_scenario
from etasmc_sitl.runlog.stats import follower_stats

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
SIGNALS = [f.name for f in dataclasses.fields(RunRecord) if f.name not in ("algorithm", "dt_s", "event", "broadcast")]


def _short(scenario, duration_s):
    return dataclasses.replace(scenario, time=dataclasses.replace(scenario.time, duration_s=duration_s))


@pytest.fixture(scope="module")
def study():
    return load_scenario(MISSION)


@pytest.fixture(scope="module")
def short(study):
    return _short(study, 2.5)


def _assert_records_agree(a: RunRecord, b: RunRecord):
    assert a.algorithm == b.algorithm and a.dt_s == b.dt_s
    np.testing.assert_array_equal(a.event, b.event, err_msg="event flags differ")
    np.testing.assert_array_equal(a.broadcast, b.broadcast, err_msg="broadcast flags differ")
    for name in SIGNALS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-9, equal_nan=True, err_msg=name)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_numba_matches_numpy_on_every_signal(short, algorithm):
    numpy_rec = simulate(short, algorithm, "numpy")
    numba_rec = simulate(short, algorithm, "numba")
    assert numpy_rec.t_s.size == 2501
    assert numpy_rec.event.sum() > 5 * 2            # the comparison covers several events per follower
    _assert_records_agree(numpy_rec, numba_rec)


@pytest.mark.parametrize("observer", ["off", "floor"])
def test_numba_matches_numpy_for_each_observer_variant(short, observer):
    scenario = dataclasses.replace(short, proposed=dataclasses.replace(short.proposed, observer=observer))
    a, b = simulate(scenario, "proposed", "numpy"), simulate(scenario, "proposed", "numba")
    _assert_records_agree(a, b)
    if observer == "off":                           # no observer: no estimate, G never moves
        assert np.all(a.dh == 0.0) and np.all(a.G == short.proposed.G_init)
    else:
        assert np.all(a.G[1:] != a.G[0])            # G still adapts above the floor's gains


@pytest.mark.parametrize("algorithm", ["proposed", "alg37"])
def test_numba_matches_numpy_with_sign_switching(short, algorithm):
    scenario = dataclasses.replace(_short(short, 0.8),
                                   proposed=dataclasses.replace(short.proposed, switching="sign"),
                                   alg37=dataclasses.replace(short.alg37, switching="sign"))
    a, b = simulate(scenario, algorithm, "numpy"), simulate(scenario, algorithm, "numba")
    assert a.event.sum() > 100                      # sign() chatters: many events (ALGORITHM.md item 7)
    _assert_records_agree(a, b)


def test_numba_matches_numpy_on_another_graph_and_leader(short):
    # a chain leader -> 1 -> 2 -> 3 -> 4 -> 5, straight-line leader, per-axis Lambda, stronger disturbance
    chain = np.diag(np.ones(4), -1).tolist()
    scenario = dataclasses.replace(
        _short(short, 1.5),
        graph=dataclasses.replace(short.graph, adjacency=chain, leader=[2.0, 0, 0, 0, 0]),
        leader=dataclasses.replace(short.leader, path="line", start=[0.0, 0.0, 1.0], velocity_m_s=[1.0, 0.5, 0.0]),
        disturbance=dataclasses.replace(short.disturbance, amplitude=0.5),
        proposed=dataclasses.replace(short.proposed, Lambda=[0.08, 0.2, 0.5], mu=0.3),
    )
    for algorithm in ALGORITHMS:
        _assert_records_agree(simulate(scenario, algorithm, "numpy"), simulate(scenario, algorithm, "numba"))


def test_batch_statistics_match_the_recorded_run(short):
    # run_batch_stats (what the sweeps use) on a batch of two scenarios = Table 1 stats of the recorded runs
    other = dataclasses.replace(short, proposed=dataclasses.replace(short.proposed, tau=0.2))
    scenarios = [short, other]
    T, dt = short.time.n_samples, short.time.dt_s
    P = np.stack([kernels.pack_params(s, "proposed") for s in scenarios])
    csr = [kernels.csr_coupling(s.graph.graph.coupling(s.proposed.mu)) for s in scenarios]
    stats = kernels.run_batch_stats("proposed", P, np.stack([c[0] for c in csr]), np.stack([c[1] for c in csr]),
                                    np.stack([c[2] for c in csr]),
                                    np.stack([s.initial_relative_state() for s in scenarios]),
                                    np.stack([kernels.dist_params(s) for s in scenarios]), T, dt)
    assert stats.shape == (2, 5, kernels.N_STATS)
    for b, s in enumerate(scenarios):
        rec = simulate(s, "proposed", "numpy")
        err = np.linalg.norm(rec.xt, axis=-1)
        for i in range(5):
            ref = follower_stats(rec.event[:, i], err[:, i], rec.t_s)
            assert stats[b, i, 0] == ref["events"]
            np.testing.assert_allclose(stats[b, i, 1], ref["min_inter_event_s"], rtol=1e-12)
            np.testing.assert_allclose(stats[b, i, 2], ref["max_inter_event_s"], rtol=1e-12)
            np.testing.assert_allclose(stats[b, i, 4] / T, ref["mean_consensus_error_m"], rtol=1e-9)
            np.testing.assert_allclose(stats[b, i, 5], err[:, i].max(), rtol=1e-9)
    assert stats[1, :, 0].sum() > stats[0, :, 0].sum()   # a smaller tau fires more


def test_record_shapes_and_time_axis(short):
    rec = simulate(_short(short, 0.01), "proposed", "numba")
    T = 11
    np.testing.assert_allclose(rec.t_s, np.arange(T) * 0.001, atol=1e-15)
    assert rec.xt.shape == rec.S.shape == rec.K.shape == rec.dh.shape == rec.ideal.shape == (T, 5, 3)
    assert rec.event.shape == rec.rho.shape == rec.G.shape == rec.e_norm.shape == (T, 5)
    # positions: x_i = xt_i + x0 - delta_i starts at the file's initial positions
    np.testing.assert_allclose(rec.position(np.asarray(short.followers.delta))[0],
                               short.followers.initial_position, atol=1e-12)


def test_zero_disturbance_at_consensus_gives_zero_command(short):
    # followers start in their slots (xt(0) = 0 up to rounding, |xt(0)| ~ 1e-16) with no disturbance: the
    # command stays ~0 (the odd root lifts 1e-16 to ~1e-12: (1e-16)^(5/7) = 1e-11.4)
    x0, _ = short.leader.position_velocity(np.array(0.0))
    slots = (x0 - np.asarray(short.followers.delta)).tolist()
    scenario = dataclasses.replace(
        _short(short, 1.0),
        followers=dataclasses.replace(short.followers, initial_position=slots),
        disturbance=dataclasses.replace(short.disturbance, amplitude=0.0))
    for algorithm in ALGORITHMS:
        for engine in ("numpy", "numba"):
            rec = simulate(scenario, algorithm, engine)
            np.testing.assert_allclose(rec.applied, 0.0, atol=1e-9, err_msg=f"{algorithm} {engine}")
            np.testing.assert_allclose(rec.xt, 0.0, atol=1e-9, err_msg=f"{algorithm} {engine}")
            if algorithm != "alg27":  # (Alg 27's threshold shrinks with |q| -> 0: it may fire on rounding noise)
                assert not rec.event[1:].any(), f"{algorithm} {engine}: events after the first sample"


@pytest.mark.parametrize("kwargs, match", [
    ({"algorithm": "alg99"}, r"algorithm 'alg99': accepted are proposed, alg37, alg27"),
    ({"algorithm": "proposed", "engine": "fortran"}, r"engine 'fortran': accepted are numba, numpy"),
])
def test_simulate_refuses_unknown_names(short, kwargs, match):
    with pytest.raises(ConfigError, match=match):
        simulate(short, **kwargs)
