"""etasmc_sitl.numerics.batch: a packed batch run for statistics gives what the recorded single runs give."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.numerics.batch import pack_batch, run_batch
from etasmc_sitl.laws.registry import ALGORITHMS
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import GraphSpec, TimeSpec, load_scenario
from etasmc_sitl.runlog.stats import follower_stats

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"


def three_scenarios():
    """Three scenarios that differ in graph, gains, switching slope, initial states and disturbance."""
    base = dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=6.0))
    chain = GraphSpec(adjacency=[[0, 0, 0, 0, 0], [1, 0, 0, 0, 0], [0, 1, 0, 0, 0], [0, 0, 1, 0, 0],
                                 [0, 0, 0, 1, 0]], leader=[1, 0, 0, 0, 0])
    second = dataclasses.replace(
        base, graph=chain,
        proposed=dataclasses.replace(base.proposed, tau=0.2, beta=30.0),
        alg37=dataclasses.replace(base.alg37, disturbance_bound=0.64, k1_factor=2.0),
        alg27=dataclasses.replace(base.alg27, eps=0.2))
    pos = np.asarray(base.followers.initial_position) + np.array([0.4, -0.3, 0.2])
    third = dataclasses.replace(
        base, followers=dataclasses.replace(base.followers, initial_position=pos.tolist()),
        disturbance=dataclasses.replace(base.disturbance, amplitude=0.4),
        proposed=dataclasses.replace(base.proposed, Lambda=[0.05, 0.08, 0.12]),
        alg37=dataclasses.replace(base.alg37, rho_b_fraction=0.2))
    return [base, second, third]


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_batch_matches_recorded_single_runs(algorithm):
    scenarios = three_scenarios()
    stats = run_batch(scenarios, algorithm)
    assert len(stats) == 3 * 5
    for k, sc in enumerate(scenarios):
        rec = simulate(sc, algorithm)
        got = stats[stats["scenario"] == k].set_index("follower")
        err = np.linalg.norm(rec.xt, axis=-1)
        for i in range(5):
            want = follower_stats(rec.event[:, i], err[:, i], rec.t_s)
            row = got.loc[i + 1]
            assert row["events"] == want["events"], (k, i)
            assert row["mean_consensus_error_m"] == pytest.approx(want["mean_consensus_error_m"], rel=1e-12)
            assert row["max_consensus_error_m"] == pytest.approx(want["max_consensus_error_m"], rel=1e-12)
            assert row["min_inter_event_s"] == pytest.approx(want["min_inter_event_s"], abs=1e-9)
            assert row["max_inter_event_s"] == pytest.approx(want["max_inter_event_s"], abs=1e-9)
    # the three scenarios really differ
    assert stats.groupby("scenario")["mean_consensus_error_m"].mean().nunique() == 3


def test_pack_batch_shapes_and_padding():
    scenarios = three_scenarios()
    b = pack_batch(scenarios, "proposed")
    assert b.size == 3 and b.n_followers == 5
    assert b.params.shape[0] == 3 and b.xt0.shape == (3, 5, 3) and b.dist.shape == (3, 3)
    assert b.indptr.shape == (3, 6)
    # the pentagon graph has more couplings than the chain: the chain's rows are zero-padded
    nnz = b.indptr[:, -1]
    assert nnz[1] < nnz[0]
    assert (b.weights[1, nnz[1]:] == 0).all()
    assert b.n_samples == 6001 and b.dt_s == 0.001


def test_a_batch_needs_one_follower_count_and_one_time_base():
    base, second, _ = three_scenarios()
    longer = dataclasses.replace(second, time=TimeSpec(dt_s=0.001, duration_s=7.0))
    with pytest.raises(ConfigError, match=r"scenario 1 .* 7001 samples.*6001 samples"):
        pack_batch([base, longer], "alg37")
    with pytest.raises(ConfigError, match="accepted are proposed, alg37, alg27"):
        pack_batch([base], "alg99")
    with pytest.raises(ConfigError, match="no scenarios"):
        pack_batch([], "alg37")
