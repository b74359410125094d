"""Event-triggered broadcast in the numerical study (issue 14, item 1): the pure rule by hand, both engines and
the batch against each other, the neighbours reading exactly the last broadcast, the limits (a vanishing
threshold is continuous communication), Zeno, and bad configuration."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import broadcast
from etasmc_sitl.laws.graph import Graph, consensus_term
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.batch import run_batch
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import CommunicationSpec, load_scenario, scenario_from_dict
from etasmc_sitl.numerics.study import run_study

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def _with(scenario, duration_s: float | None = None, **comm):
    out = scenario
    if duration_s is not None:
        out = dataclasses.replace(out, time=dataclasses.replace(out.time, duration_s=duration_s))
    if comm:
        out = dataclasses.replace(out, communication=CommunicationSpec(**comm))
    return out


@pytest.fixture(scope="module")
def study():
    return load_scenario(MISSIONS / "numerical_study.toml")


def test_the_rule_by_hand():
    """Three followers: 1 hears the leader, 2 hears 1, 3 hears 1 and 2 (mu = 0.1). H = Omega (L + B) with
    Omega = diag(0.1/2, 0.1/2, 0.1/3)."""
    g = Graph(np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float), np.array([1.0, 0, 0]))
    H = g.coupling(0.1)
    np.testing.assert_allclose(H, [[0.05, 0, 0], [-0.05, 0.05, 0], [-0.1 / 3, -0.1 / 3, 0.2 / 3]])
    xt = np.array([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 3.0]])
    xb = np.array([[0.5, 0, 0], [0, 1.0, 0], [9.0, 9.0, 9.0]])        # what each sent last
    q = broadcast.heard_consensus_term(H, xt, xb)
    # q_1 = -0.05 xt_1; q_2 = -(0.05 xt_2 - 0.05 xb_1); q_3 = -(0.2/3 xt_3 - 0.1/3 xb_1 - 0.1/3 xb_2)
    np.testing.assert_allclose(q, [[-0.05, 0, 0], [0.025, -0.1, 0], [0.5 / 30, 0.1 / 3, -0.2]], atol=1e-15)
    np.testing.assert_allclose(broadcast.heard_consensus_term(H, xt, xt), consensus_term(H, xt))
    # |xt - xb| = 0.5, 1.0, |(-9, -9, -6)| = 14.1: above 0.75, followers 2 and 3; one that never sent, always
    np.testing.assert_array_equal(broadcast.due(xt, xb, np.array([True, True, True]), 0.75), [False, True, True])
    np.testing.assert_array_equal(broadcast.due(xt, xt, np.array([True, False, True]), 0.75), [False, True, False])
    assert broadcast.threshold(0.02, 0.1, 0.5, 2.0) == pytest.approx(0.02 + 0.1 * np.exp(-1.0))
    np.testing.assert_array_equal(broadcast.listened(g.adjacency), [True, True, False])   # no one hears 3


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_engines_agree_and_neighbours_read_the_last_broadcast(study, algorithm):
    """Event mode, both engines, 3 s: the same broadcasts, the same signals; and in each record every
    follower's consensus term is its own state with its neighbours' states at their last broadcast, and a
    broadcast fires exactly when the state moved more than the threshold since the previous one."""
    sc = _with(study, 3.0, mode="event", c0_m=0.02, c1_m=0.05, alpha_1_s=0.5)
    a, b = simulate(sc, algorithm, "numpy"), simulate(sc, algorithm, "numba")
    np.testing.assert_array_equal(a.broadcast, b.broadcast)
    np.testing.assert_array_equal(a.event, b.event)
    for name in ("xt", "q", "applied"):
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=1e-9, atol=1e-9, err_msg=name)
    H = sc.graph.graph.coupling(sc.params(algorithm).mu)
    heard = broadcast.listened(sc.graph.graph.adjacency)
    for rec in (a, b):
        T, N = rec.broadcast.shape
        assert rec.broadcast[0, heard].all() and not rec.broadcast[:, ~heard].any()
        last = np.zeros(N, dtype=int)
        for k in range(T):
            thr = sc.communication.threshold_m(rec.t_s[k])
            for j in np.flatnonzero(heard):
                moved = np.linalg.norm(rec.xt[k, j] - rec.xt[last[j], j])
                if k > 0:
                    assert rec.broadcast[k, j] == (moved > thr), (k, j, moved, thr)
                if rec.broadcast[k, j]:
                    last[j] = k
            xb = rec.xt[last, np.arange(N)]          # unheard followers' rows unused (no one reads them)
            np.testing.assert_allclose(rec.q[k], broadcast.heard_consensus_term(H, rec.xt[k], xb), atol=1e-12)
        assert 1 < rec.broadcast.sum() < 0.2 * T * heard.sum()        # far fewer than continuous


def test_a_vanishing_threshold_is_continuous_communication(study):
    cont = simulate(_with(study, 2.0), "proposed", "numba")
    tiny = simulate(_with(study, 2.0, mode="event", c0_m=1e-13), "proposed", "numba")
    np.testing.assert_allclose(tiny.xt, cont.xt, atol=1e-9)
    np.testing.assert_array_equal(tiny.broadcast, cont.broadcast)      # every sample of every heard follower


def test_table1_counts_broadcasts_and_the_zeno_bound_holds(study):
    """table1 gains `broadcasts` for every algorithm: continuous, one a sample for every follower someone hears
    (follower 5 is heard by no one: 0); event, far fewer. broadcast.csv's smallest gap is above the bound
    c0 / max |dxt_i/dt| (the error grows no faster than the state moves)."""
    sc = _with(study, 6.0)
    res = run_study(sc)
    T = sc.time.n_samples
    t1 = res.table1
    assert "broadcasts" in t1.columns
    assert (t1[t1.follower == 5].broadcasts == 0).all() and (t1[t1.follower != 5].broadcasts == T).all()
    ev = run_study(_with(sc, mode="event", c0_m=0.02))
    t1e = ev.table1
    assert (t1e[t1e.follower != 5].broadcasts < T / 10).all() and (t1e[t1e.follower == 5].broadcasts == 0).all()
    rows = [r for r in ev.broadcast_rows if r["follower"] != 5]
    assert len(rows) == 4 * len(ALGORITHMS)
    for r in rows:
        assert r["zeno_bound_s"] > 0 and r["min_inter_broadcast_s"] > r["zeno_bound_s"], r
    # the batch (sweeps) counts the same
    for alg in ALGORITHMS:
        stats = run_batch([_with(sc, mode="event", c0_m=0.02)], alg)
        mine = t1e[t1e.algorithm == alg].sort_values("follower")
        np.testing.assert_array_equal(stats["broadcasts"].to_numpy(), mine["broadcasts"].to_numpy())
        np.testing.assert_allclose(stats["mean_consensus_error_m"], mine["mean_consensus_error_m"], rtol=1e-12)


def test_bad_communication_is_refused_with_what_is_accepted(study):
    with pytest.raises(ConfigError, match="mode = 'sometimes'.*continuous.*event"):
        CommunicationSpec(mode="sometimes")
    with pytest.raises(ConfigError, match="c0_m = c1_m = 0"):
        CommunicationSpec(mode="event", c0_m=0.0)
    with pytest.raises(ConfigError, match="c0_m = -0.1: expected a finite number >= 0"):
        CommunicationSpec(mode="event", c0_m=-0.1)
    data = {"graph": {"adjacency": [[0]], "leader": [1]},
            "followers": {"delta": [[0, 0, 0]], "initial_position": [[1, 0, 0]]},
            "communication": {"mode": "event", "threshold": 0.1}}
    with pytest.raises(ConfigError, match="threshold"):
        scenario_from_dict(data)
