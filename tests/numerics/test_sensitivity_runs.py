"""The sensitivity study's runs (numerics.sensitivity) on tiny grids and a short scenario: the rows of each
law's knob set, the sign() chattering, the Pareto fronts, the event-budget table, the sign() window."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.numerics import sensitivity
from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario
from etasmc_sitl.numerics.sensitivity import Grids, run_sensitivity
from etasmc_sitl.runlog.stats import pareto_front

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
TINY = Grids(beta=(5.0, 10.0), tau=(0.2, 0.35, 0.5), alg37_beta=(10.0,), k1_factor=(1.5, 2.0),
             rho_b_fraction=(0.3, 0.5), d_factor=(0.5, 1.0), d_k1_factor=(1.5, 2.0), d_rho_b_fraction=(0.5,),
             eps=(0.35,), budgets=(100, 300, 1000))


def short(duration_s=4.0):
    return dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=duration_s))


@pytest.fixture(scope="module")
def result():
    return run_sensitivity(short(), TINY, progress=False), None


def test_beta_tau_rows(result):
    r, _ = result
    bt = r.beta_tau
    assert len(bt) == 2 * 2 * 3            # the scenario's observer and the floor variant, beta x tau
    assert sorted(set(bt["observer"])) == ["floor", "paper"]
    for _, part in bt.groupby("observer"):
        assert sorted(zip(part["beta"], part["tau"])) == [(b, t) for b in (5.0, 10.0) for t in (0.2, 0.35, 0.5)]
    assert (bt["total_events"] > 0).all()
    assert (bt["mean_consensus_error_m"] > 0).all()
    # the error after 5 s of a 4 s run has no samples; of the runs themselves see test_error_after_5s


def test_alg37_knob_rows_cover_its_whole_set(result):
    r, _ = result
    k = r.alg37_knobs
    assert sorted(zip(k["alg37_beta"], k["alg37_k1_factor"], k["alg37_rho_b_fraction"])) == \
        [(10.0, k1, f) for k1 in (1.5, 2.0) for f in (0.3, 0.5)]
    D = r.scenario.alg37.disturbance_bound
    np.testing.assert_allclose(k["alg37_K1"], k["alg37_k1_factor"] * D)
    np.testing.assert_allclose(k["alg37_rho_b"], k["alg37_rho_b_fraction"] * (k["alg37_K1"] - D))


def test_alg37_rows_cover_the_d_grid_and_the_stated_bound(result):
    r, _ = result
    a = r.alg37_D
    assert len(a) == 3 * 2 * 1            # D in {0.5, 1.0} x max|d| plus the stated bound; 2 k1; 1 fraction
    stated = a[a["D_is_stated_bound"]]
    assert stated["alg37_D"].unique() == pytest.approx([np.sqrt(3) / 2])
    np.testing.assert_allclose(a["alg37_K1"], a["alg37_k1_factor"] * a["alg37_D"])
    np.testing.assert_allclose(a["alg37_rho_b"], a["alg37_rho_b_fraction"] * (a["alg37_K1"] - a["alg37_D"]))
    assert a["D_bounds_d"].tolist() == (a["alg37_D"] >= r.max_abs_d * (1 - 1e-9)).tolist()
    assert a.loc[np.isclose(a["alg37_D_factor"], 1.0), "D_bounds_d"].all()   # D = max|d| bounds d


def test_true_max_disturbance():
    # |d(t)| of (37) peaks at 0.6404 (t = 0.89 s); over 4 s the peak is already reached
    assert sensitivity.max_abs_disturbance(short()) == pytest.approx(0.6404, abs=1e-4)


def test_sign_fires_far_more_events_than_tanh(result):
    r, _ = result
    s = r.sign
    assert len(s) == 2 * 2 * 5
    for alg in ("proposed", "alg37"):
        tanh = s[(s["algorithm"] == alg) & (s["switching"] == "tanh")]["events"].to_numpy()
        sign = s[(s["algorithm"] == alg) & (s["switching"] == "sign")]["events"].to_numpy()
        assert (sign > 20 * tanh).all(), (alg, tanh, sign)
        # with sign() most samples fire
        assert (sign > 0.5 * r.scenario.time.n_samples).all()


def test_pareto_table_and_front(result):
    r, _ = result
    p = r.pareto
    assert p["law"].value_counts().to_dict() == {"proposed": 6, "proposed_floor": 6, "alg37": 4 + 4, "alg27": 1}
    assert (p["source"] == "a").sum() == 12 and (p["source"] == "a'").sum() == 4
    honest = r.alg37_D.loc[r.alg37_D["D_bounds_d"], "alg37_D"]
    assert set(p.loc[p["source"] == "b", "alg37_D"]) <= set(honest)
    paper = p[p["law"] != "proposed_floor"]
    front = paper[paper["pareto_optimal"]]
    assert len(front) >= 1 and not p.loc[p["law"] == "proposed_floor", "pareto_optimal"].any()
    # no front point is beaten on both counts by any run of the paper's laws
    for f in front.itertuples():
        assert not ((paper["total_events"] <= f.total_events)
                    & (paper["mean_consensus_error_m"] < f.mean_consensus_error_m)).any()
    # each law's own front: no run of that law beats a front point
    for law, g in p.groupby("law"):
        for f in g[g["front_of_law"]].itertuples():
            assert not ((g["total_events"] <= f.total_events)
                        & (g["mean_consensus_error_m"] < f.mean_consensus_error_m)).any(), law


def test_event_budget_is_each_laws_best_run_within_the_budget(result):
    r, _ = result
    b, p = r.budget, r.pareto
    assert set(b["measure"]) == set(sensitivity.ERRORS) and sorted(set(b["event_budget"])) == [100, 300, 1000]
    for row in b.itertuples():
        for law in sensitivity.LAWS:
            within = p[(p["law"] == law) & (p["total_events"] <= row.event_budget)].dropna(subset=[row.measure])
            best = getattr(row, f"{law}_best_error_m")
            if within.empty:
                assert np.isnan(best) and getattr(row, f"{law}_events") == -1
            else:
                assert best == pytest.approx(within[row.measure].min())
                assert getattr(row, f"{law}_events") <= row.event_budget
        want = row.proposed_best_error_m / row.alg37_best_error_m
        assert (np.isnan(want) and np.isnan(row.proposed_over_alg37)) or row.proposed_over_alg37 == pytest.approx(want)


def test_pareto_front_by_hand():
    events = np.array([100, 200, 150, 300, 100])
    error = np.array([0.5, 0.1, 0.3, 0.1, 0.6])
    assert pareto_front(events, error).tolist() == [True, True, True, False, False]


def test_sign_window_follows_follower_1_under_each_switching(result):
    r, _ = result
    w = r.sign_window
    assert set(w["switching"]) == {"tanh", "sign"}
    tanh, sign = w[w["switching"] == "tanh"], w[w["switching"] == "sign"]
    t_mid = min(10.0, 0.5 * r.scenario.time.duration_s)
    assert tanh["t_s"].min() == pytest.approx(t_mid) and tanh["t_s"].max() <= t_mid + sensitivity.WINDOW_S["tanh"]
    assert sign["t_s"].max() <= t_mid + sensitivity.WINDOW_S["sign"] + 1e-9
    # with sign() the held control jumps at most samples of the window; with tanh it is held between events
    assert sign["event"].mean() > 0.5 and tanh["event"].mean() < 0.1
    assert int(sign["events_in_run"].iloc[0]) > 20 * int(tanh["events_in_run"].iloc[0])


def test_error_after_5s():
    """The kernel's mean from t = 5 s on equals the recorded run's (engine.simulate + stats.follower_stats)."""
    from etasmc_sitl.numerics.batch import run_batch
    from etasmc_sitl.numerics.engine import simulate
    from etasmc_sitl.runlog.stats import follower_stats

    sc = short(6.0)
    stats = run_batch([sc], "alg37")
    rec = simulate(sc, "alg37")
    err = np.linalg.norm(rec.xt, axis=-1)
    for i in range(rec.n_followers):
        want = follower_stats(rec.event[:, i], err[:, i], rec.t_s)["mean_consensus_error_after_5s_m"]
        assert want == pytest.approx(err[rec.t_s >= 5.0 - 1e-9, i].mean())
        assert stats["mean_consensus_error_after_5s_m"].iloc[i] == pytest.approx(want, rel=1e-9)
