"""The sensitivity study's runs (numerics.sensitivity) on tiny grids and a short scenario: the rows, the
sign() chattering, the Pareto front, the sign() window."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.numerics import sensitivity
from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario
from etasmc_sitl.numerics.sensitivity import Grids, pareto_front, run_sensitivity

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
TINY = Grids(beta=(5.0, 10.0), tau=(0.2, 0.35, 0.5), d_factor=(0.5, 1.0), k1_factor=(1.5, 2.0),
             rho_b_fraction=(0.5,), pareto_tau=(0.2, 0.35), pareto_rho_b_fraction=(0.3, 0.5),
             pareto_k1_factor=(1.5,), pareto_eps=(0.35,))


def short(duration_s=4.0):
    return dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=duration_s))


@pytest.fixture(scope="module")
def result():
    return run_sensitivity(short(), TINY, progress=False), None


def test_beta_tau_rows(result):
    r, _ = result
    bt = r.beta_tau
    assert len(bt) == 2 * 3
    assert sorted(set(zip(bt["beta"], bt["tau"]))) == [(b, t) for b in (5.0, 10.0) for t in (0.2, 0.35, 0.5)]
    assert (bt["total_events"] > 0).all()
    assert (bt["mean_consensus_error_m"] > 0).all()


def test_alg37_rows_cover_the_d_grid_and_the_stated_bound(result):
    r, _ = result
    a = r.alg37_D
    assert len(a) == 3 * 2 * 1            # D in {0.5, 1.0} x max|d| plus the stated bound; 2 k1; 1 fraction
    stated = a[a["D_is_stated_bound"]]
    assert stated["D"].unique() == pytest.approx([np.sqrt(3) / 2])
    np.testing.assert_allclose(a["K1"], a["k1_factor"] * a["D"])
    np.testing.assert_allclose(a["rho_b"], a["rho_b_fraction"] * (a["K1"] - a["D"]))
    assert a["D_bounds_d"].tolist() == (a["D"] >= r.max_abs_d * (1 - 1e-9)).tolist()
    assert a.loc[np.isclose(a["D_over_max_abs_d"], 1.0), "D_bounds_d"].all()   # D = max|d| bounds d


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
    curves = p[p["source"] == "c"]
    assert curves["algorithm"].value_counts().to_dict() == {"proposed": 2, "alg37": 2, "alg27": 1}
    assert (p["source"] == "a").sum() == 6
    assert set(p.loc[p["source"] == "b", "D"]) <= set(r.alg37_D.loc[r.alg37_D["D_bounds_d"], "D"])
    front = p[p["pareto_optimal"]]
    assert len(front) >= 1
    # no front point is beaten on both counts by any point
    for f in front.itertuples():
        assert not ((p["total_events"] <= f.total_events) & (p["mean_consensus_error_m"] < f.mean_consensus_error_m)
                    ).any()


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
