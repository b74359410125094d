"""analysis.table1: Table 1 rebuilt from a run folder equals the folder's own table1.csv."""

import dataclasses
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.table1 import table1_from_run, table1_from_timeseries, zeno_bounds
from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.numerics.scenario import TimeSpec, load_scenario
from etasmc_sitl.numerics.cli import write_study_run
from etasmc_sitl.numerics.study import run_study
from etasmc_sitl.runlog.stats import TABLE1_COLUMNS

MISSION = Path(__file__).resolve().parents[2] / "missions" / "numerical_study.toml"
FIGURES = ("fig02_graph.png", "fig03_trajectories.png", "fig04_adaptive_gains.png", "fig05_observer_follower1.png",
           "fig06_measurement_error.png", "fig07_event_raster.png", "fig08_input_follower3.png",
           "fig09_consensus_errors.png")


def short_scenario(duration_s: float = 3.0):
    return dataclasses.replace(load_scenario(MISSION), time=TimeSpec(dt_s=0.001, duration_s=duration_s))


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A 3 s study written by the same code as `etasmc-sitl table1` (figures included)."""
    out = tmp_path_factory.mktemp("run")
    result = run_study(short_scenario())
    write_study_run(result, out, plots=True)
    return out, result


def assert_frames_close(got: pd.DataFrame, want: pd.DataFrame, rtol: float):
    """Equal up to rtol on floats; on failure, print the rows that differ (golden-run style)."""
    assert list(got.columns) == list(want.columns)
    assert got[["algorithm", "follower"]].values.tolist() == want[["algorithm", "follower"]].values.tolist()
    bad = np.zeros(len(got), bool)
    for c in got.columns[2:]:
        a, b = got[c].to_numpy(float), want[c].to_numpy(float)
        bad |= ~(np.isclose(a, b, rtol=rtol, atol=0.0) | (np.isnan(a) & np.isnan(b)))
    assert not bad.any(), (f"rows differing beyond rtol={rtol}:\n"
                           f"got:\n{got[bad].to_string()}\nwant:\n{want[bad].to_string()}")


def test_table1_from_run_equals_the_runs_table1_csv(run_dir):
    out, _ = run_dir
    got = table1_from_run(out)
    want = pd.read_csv(out / "table1.csv")
    assert list(got.columns) == TABLE1_COLUMNS
    assert got["events"].tolist() == want["events"].tolist()
    # xt is stored as float32: the mean error agrees to ~1e-7 relative; gaps are float64 times: exact
    assert_frames_close(got, want, rtol=1e-6)


def test_table1_from_run_equals_the_in_memory_table(run_dir):
    out, result = run_dir
    assert_frames_close(table1_from_run(out), result.table1.reset_index(drop=True), rtol=1e-6)


def test_theorem2_bound_comes_from_zeno_csv_for_the_proposed_law_only(run_dir):
    out, result = run_dir
    t = table1_from_run(out)
    bounds = zeno_bounds(out)
    assert sorted(bounds) == [1, 2, 3, 4, 5]
    prop = t[t["algorithm"] == "proposed"]
    np.testing.assert_allclose(prop["inter_event_bound_s"], [bounds[f] for f in prop["follower"]])
    assert t.loc[t["algorithm"] != "proposed", "inter_event_bound_s"].isna().all()


def test_the_run_folder_has_every_figure(run_dir):
    out, _ = run_dir
    for name in FIGURES:
        path = out / name
        assert path.is_file(), name
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n", name
        assert len(data) > 10_000, (name, len(data))


def test_a_folder_without_a_time_series_is_refused(tmp_path):
    with pytest.raises(EtasmcError, match="no timeseries.parquet"):
        table1_from_run(tmp_path)


def test_missing_columns_are_named():
    with pytest.raises(EtasmcError, match=r"lacks columns \['event'"):
        table1_from_timeseries(pd.DataFrame({"algorithm": [], "follower": [], "t_s": [], "xt_x_m": [],
                                             "xt_y_m": [], "xt_z_m": []}))


def test_hand_made_time_series():
    """Two followers, events at hand-picked samples, |xt| = 3-4-5 triangles: hand-checked statistics."""
    t = np.arange(6) * 0.5
    rows = []
    for f, ev in ((1, [0, 1, 4]), (2, [0])):
        for k in range(6):
            rows.append({"algorithm": "alg37", "follower": f, "t_s": t[k], "event": k in ev,
                         "xt_x_m": 3.0 * f, "xt_y_m": 4.0 * f, "xt_z_m": 0.0})
    got = table1_from_timeseries(pd.DataFrame(rows).sample(frac=1.0, random_state=1))  # order must not matter
    assert got["events"].tolist() == [3, 1]
    assert got["max_inter_event_s"].iloc[0] == pytest.approx(1.5)
    assert got["min_inter_event_s"].iloc[0] == pytest.approx(0.5)
    assert np.isnan(got["max_inter_event_s"].iloc[1])
    assert got["mean_consensus_error_m"].tolist() == pytest.approx([5.0, 10.0])


def test_command_line(run_dir, capsys, tmp_path):
    from analysis.table1 import main

    out, _ = run_dir
    assert main([str(out)]) == 0
    text = capsys.readouterr().out
    assert "proposed" in text and "alg27" in text and "inter_event_bound_s" in text
    assert main([str(tmp_path)]) == 2
    assert "no timeseries.parquet" in capsys.readouterr().err


def test_observer_csv_recomputes_from_the_time_series(run_dir):
    """observer.csv's |d - dh| after the transient is what the time series' own d and dh give."""
    from etasmc_sitl.runlog.records import read_timeseries
    from etasmc_sitl.runlog.study import read_observer

    out, result = run_dir
    obs = read_observer(out)
    assert obs["follower"].tolist() == [1, 2, 3, 4, 5] and (obs["observer"] == "paper").all()
    ts = read_timeseries(out / "timeseries.parquet")
    p = ts[(ts["algorithm"] == "proposed") & (ts["t_s"] > 2.0)]
    for f, g in p.groupby("follower"):
        d = g[["d_x_m_s", "d_y_m_s", "d_z_m_s"]].to_numpy(float)
        dh = g[["dh_x_m_s", "dh_y_m_s", "dh_z_m_s"]].to_numpy(float)
        row = obs[obs["follower"] == f].iloc[0]
        # the time series is float32: agreement to ~1e-5
        assert row["mean_abs_d_minus_dh_m_s"] == pytest.approx(np.linalg.norm(d - dh, axis=1).mean(), rel=1e-4)
        assert row["max_abs_d_minus_dh_m_s"] == pytest.approx(np.linalg.norm(d - dh, axis=1).max(), rel=1e-4)


def test_alg37_at_two_design_points(run_dir):
    """alg37_designs.csv: Table 1's Alg 37 (the stated D) and Alg 37 designed for the true max |d|, by its rule."""
    out, result = run_dir
    d = pd.read_csv(out / "alg37_designs.csv")
    assert list(dict.fromkeys(d["design"])) == ["stated D", "D = max |d|"]
    stated, true = d[d["design"] == "stated D"], d[d["design"] == "D = max |d|"]
    sc = result.scenario
    assert stated["alg37_D"].unique() == pytest.approx([sc.alg37.disturbance_bound])
    assert true["alg37_D"].unique() == pytest.approx([0.6404], abs=1e-4)      # |d| of (37) peaks at t = 0.89 s
    np.testing.assert_allclose(true["alg37_K1"], sc.alg37.k1_factor * true["alg37_D"], rtol=1e-5)   # %.6g
    np.testing.assert_allclose(true["alg37_rho_b"], sc.alg37.rho_b_fraction * (true["alg37_K1"] - true["alg37_D"]),
                               rtol=1e-5)
    # the stated design's rows are Table 1's Alg 37 rows
    t1 = pd.read_csv(out / "table1.csv")
    assert stated["events"].tolist() == t1.loc[t1["algorithm"] == "alg37", "events"].tolist()
