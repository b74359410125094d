"""analysis.sensitivity on tiny grids and a short scenario: the rows, the sign() chattering, the files."""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import sensitivity
from analysis.sensitivity import Grids, pareto_front, run_sensitivity
from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
TINY = Grids(beta=(5.0, 10.0), tau=(0.2, 0.35, 0.5), d_factor=(0.5, 1.0), k1_factor=(1.5, 2.0),
             rho_b_fraction=(0.5,), pareto_tau=(0.2, 0.35), pareto_rho_b_fraction=(0.3, 0.5),
             pareto_k1_factor=(1.5,), pareto_eps=(0.35,))


def short(duration_s=4.0):
    return dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=duration_s))


@pytest.fixture(scope="module")
def result(tmp_path_factory):
    out = tmp_path_factory.mktemp("sens")
    return run_sensitivity(short(), out, TINY, progress=False), out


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


def test_files_and_report(result):
    r, out = result
    for name in ("sensitivity_beta_tau.csv", "sensitivity_alg37_D.csv", "pareto.csv", "sign_chattering.csv",
                 "sensitivity_beta_tau.png", "sensitivity_alg37_D.png", "pareto.png", "sign_chattering.png",
                 "report.md", "config.toml"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    pd.testing.assert_frame_equal(pd.read_csv(out / "sensitivity_beta_tau.csv"), r.beta_tau, check_dtype=False,
                                  rtol=1e-5)
    text = (out / "report.md").read_text()
    for heading in ("## The scenario as written", "## (a)", "## (b)", "## (c)", "## (d)"):
        assert heading in text


def test_command_line(tmp_path, capsys):
    path = tmp_path / "short.toml"
    path.write_text(short(1.5).to_toml())
    assert sensitivity.main(["--scenario", str(path), "--out", str(tmp_path / "out"), "--grid", "quick",
                             "--no-plots"]) == 0
    assert (tmp_path / "out" / "report.md").is_file()
    assert "## (d) Pure sign()" in capsys.readouterr().out


def test_command_line_bad_scenario(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text("[time]\nnot_a_key = 1\n")
    assert sensitivity.main(["--scenario", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "not_a_key" in capsys.readouterr().err
