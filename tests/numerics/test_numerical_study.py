"""Acceptance of the paper's numerical study on missions/numerical_study.toml (numba engine, 30 s, 1 ms).

The study runs once per module (about 1 s with the compiled kernel).
"""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.numerics.engine import simulate
from etasmc_sitl.numerics.scenario import load_scenario
from analysis.paper_table1 import PAPER_TABLE1, paper_table1, side_by_side
from etasmc_sitl.numerics.study import run_study
from etasmc_sitl.runlog.stats import TRANSIENT_S
from etasmc_sitl.runlog.stats import TABLE1_COLUMNS

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
FINAL_S = 5.0   # "reaches consensus": the last FINAL_S seconds of the run


@pytest.fixture(scope="module")
def result():
    return run_study(load_scenario(MISSION), engine="numba")


def _table(result, algorithm):
    t = result.table1
    return t[t["algorithm"] == algorithm].set_index("follower")


def _final_error(result, algorithm):
    rec = result.records[algorithm]
    err = np.linalg.norm(rec.xt, axis=-1)
    return err[rec.t_s >= rec.t_s[-1] - FINAL_S].max(axis=0)


def test_thirty_seconds_at_one_millisecond(result):
    for rec in result.records.values():
        assert rec.t_s.size == 30001
        assert rec.dt_s == 0.001
        assert rec.t_s[-1] == pytest.approx(30.0)


def test_table1_shape_and_columns(result):
    t = result.table1
    assert list(t.columns) == TABLE1_COLUMNS
    assert len(t) == 15
    assert t["algorithm"].tolist() == ["proposed"] * 5 + ["alg37"] * 5 + ["alg27"] * 5
    assert t["follower"].tolist() == [1, 2, 3, 4, 5] * 3
    # the Theorem 2 bound is the proposed law's only
    assert (_table(result, "proposed")["inter_event_bound_s"] > 0).all()
    assert _table(result, "alg37")["inter_event_bound_s"].isna().all()
    assert _table(result, "alg27")["inter_event_bound_s"].isna().all()


def test_table1_counts_the_recorded_events(result):
    for alg, rec in result.records.items():
        np.testing.assert_array_equal(_table(result, alg)["events"].to_numpy(), rec.event.sum(axis=0))
        np.testing.assert_allclose(_table(result, alg)["mean_consensus_error_m"].to_numpy(),
                                   np.linalg.norm(rec.xt, axis=-1).mean(axis=0), rtol=1e-12)


@pytest.mark.parametrize("algorithm", ["proposed", "alg37"])
def test_every_follower_reaches_consensus(result, algorithm):
    """|xt_i| < 0.1 m over the last 5 s for every follower (both laws that reject the disturbance)."""
    final = _final_error(result, algorithm)
    assert np.all(final < 0.1), f"{algorithm}: max |xt_i| over the last {FINAL_S} s = {final}"


def test_alg27_stays_bounded_but_does_not_reject_the_disturbance(result):
    """Algorithm 27 has no disturbance rejection: its error stays bounded (here about 0.55 m at the end)
    rather than converging; recorded so that a change in this behaviour is noticed."""
    final = _final_error(result, "alg27")
    assert np.all(final < 1.0), final
    assert np.all(final > _final_error(result, "proposed")), final


def test_proposed_fires_fewer_events_than_alg37(result):
    assert _table(result, "proposed")["events"].sum() < _table(result, "alg37")["events"].sum()


def test_proposed_is_of_the_papers_order(result):
    """Tens to a few hundred events per follower in 30 s (paper: 105-129), mean error under 0.1 m
    (paper: 0.037-0.059 m)."""
    p = _table(result, "proposed")
    assert p["events"].between(10, 400).all(), p["events"].tolist()
    assert (p["mean_consensus_error_m"] < 0.1).all(), p["mean_consensus_error_m"].tolist()


def test_alg37_error_below_alg27_on_average(result):
    assert (_table(result, "alg37")["mean_consensus_error_m"].mean()
            < _table(result, "alg27")["mean_consensus_error_m"].mean())


def test_measured_ordering_proposed_vs_alg37(result):
    """REPORTED DEVIATION from the paper's claim (Table 1: the proposed law's mean consensus error is below
    Alg 37's for every follower). With Alg 37 designed honestly by its own rule from the stated bound
    D = 0.866 (K1 = 1.5 D, rho_b = 0.5 (K1 - D)), it comes out with a LOWER mean error than the proposed
    law (about 0.038 m against 0.056 m), at the price of about 1.7 times as many events. The baseline is not
    re-tuned to lose (issue 2). What holds, and is asserted: the proposed law fires fewer events AND its mean
    error is within a factor 2 of Alg 37's, for every follower. The last assertion records the measured
    direction: if it fails, the ordering has changed and the README / report must be updated."""
    p, a = _table(result, "proposed"), _table(result, "alg37")
    assert (p["events"] < a["events"]).all(), (p["events"].tolist(), a["events"].tolist())
    ratio = p["mean_consensus_error_m"] / a["mean_consensus_error_m"]
    assert (ratio < 2.0).all(), ratio.tolist()
    assert p["mean_consensus_error_m"].mean() > a["mean_consensus_error_m"].mean(), ratio.tolist()


def test_theorem2_no_gap_below_its_bound(result):
    z = result.zeno
    assert z["follower"].tolist() == [1, 2, 3, 4, 5]
    assert (z["gaps_below_their_bound"] == 0).all(), z.to_string()
    assert (z["inter_event_bound_s"] > 0).all()
    assert (z["min_inter_event_s"] >= z["inter_event_bound_s"]).all()
    np.testing.assert_allclose(z["inter_event_bound_s"].to_numpy(),
                               _table(result, "proposed")["inter_event_bound_s"].to_numpy())


def test_smallest_gap_after_transient_at_least_ten_samples(result):
    z = result.zeno
    assert (z["min_gap_samples_after_transient"] >= 10).all(), z.to_string()
    # the same figure from the raw event flags
    rec = result.records["proposed"]
    for i in range(5):
        idx = np.flatnonzero(rec.event[:, i])
        gaps = np.diff(idx)[rec.t_s[idx[1:]] > TRANSIENT_S]
        assert gaps.min() == z.loc[i, "min_gap_samples_after_transient"]


def test_every_gap_is_positive(result):
    for rec in result.records.values():
        for i in range(rec.n_followers):
            assert np.all(np.diff(np.flatnonzero(rec.event[:, i])) >= 1)


def test_theorem1_omega_and_gains(result):
    assert np.isfinite(result.theorem1_omega) and result.theorem1_omega > 0
    K = result.records["proposed"].K
    assert np.all(K > 0)     # K_j(0) > 0 and dK_j/dt >= -alpha_j K_j keep the gains positive


def test_paper_table_side_by_side(result):
    paper = paper_table1()
    assert len(paper) == 15
    assert paper.loc[(paper.algorithm == "proposed") & (paper.follower == 1), "events"].item() == 128
    merged = side_by_side(result.table1)
    assert len(merged) == 15
    np.testing.assert_array_equal(merged["paper_events"].to_numpy(),
                                  [*PAPER_TABLE1["proposed"][0], *PAPER_TABLE1["alg37"][0], *PAPER_TABLE1["alg27"][0]])
    assert isinstance(merged, pd.DataFrame)


def test_run_study_refuses_unknown_algorithm():
    with pytest.raises(ConfigError, match=r"algorithm 'alg99': accepted are proposed, alg37, alg27"):
        run_study(load_scenario(MISSION), algorithms=("proposed", "alg99"))


def test_pure_sign_switching_chatters(result):
    """ALGORITHM.md item 7: with sign(), S crosses zero every few samples once on the surface, the held sign
    flips, |e| jumps by about 2 rho > tau and an event fires almost every sample; the smooth tanh(beta S)
    is what gives the paper's order of events. Measured: about 95 % of the samples after 2 s are events."""
    s = result.scenario
    sign = dataclasses.replace(s, time=dataclasses.replace(s.time, duration_s=6.0),
                               proposed=dataclasses.replace(s.proposed, switching="sign"))
    rec = simulate(sign, "proposed", "numba")
    after = rec.t_s > TRANSIENT_S
    fraction = rec.event[after].mean(axis=0)
    assert np.all(fraction > 0.8), fraction
    tanh_rate = _table(result, "proposed")["events"].to_numpy() / 30.0
    assert np.all(fraction / 0.001 > 50 * tanh_rate), (fraction, tanh_rate)


@pytest.fixture(scope="module")
def variants():
    """The study with each observer variant of the proposed law (the baselines do not change)."""
    base = load_scenario(MISSION)
    return {o: run_study(dataclasses.replace(base, proposed=dataclasses.replace(base.proposed, observer=o)),
                         engine="numba", algorithms=("proposed", "alg37")) for o in ("paper", "off", "floor")}


def test_the_observer_as_printed_barely_tracks_and_the_floor_makes_it_track(variants):
    """Issue 11: with the paper's gains dG/dt = |E| - alpha_g G holds G near 1-1.7, and after the transient
    |d - dh| is 0.3 m/s on average against |d| of 0.4; with the gains computed from max(G, 2) it is below
    0.01; without an observer it is |d| itself."""
    def mean_err(o):
        return np.mean([r["mean_abs_d_minus_dh_m_s"] for r in variants[o].observer_rows])

    d = variants["paper"].observer_rows[0]["mean_abs_d_m_s"]
    assert 0.2 < mean_err("paper") < d
    assert mean_err("floor") < 0.01 and all(r["corr_d_dh_x"] > 0.99 for r in variants["floor"].observer_rows)
    assert mean_err("off") == pytest.approx(d)


def test_the_papers_ordering_appears_when_the_observer_tracks(variants):
    """MEASURED: as printed, Alg 37 (by its rule) has the lower mean error (test_measured_ordering_...); with the
    observer that tracks (floor), the proposed law is below Alg 37 for every follower with about half the
    events, which is Table 1's claim. Without an observer it is worst of the three variants."""
    def table(o, alg):
        t = variants[o].table1
        return t[t["algorithm"] == alg].set_index("follower")

    p, a = table("floor", "proposed"), table("floor", "alg37")
    assert (p["mean_consensus_error_m"] < a["mean_consensus_error_m"]).all()
    assert (p["events"] < 0.6 * a["events"]).all()
    err = {o: table(o, "proposed")["mean_consensus_error_m"].mean() for o in variants}
    assert err["floor"] < err["paper"] < err["off"], err
