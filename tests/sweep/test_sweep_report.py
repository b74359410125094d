"""analysis.sweep_report: hand-checked shares, medians and parameter effects on a made-up set of rows, the
report of a real tiny run; a SITL sweep's report (made-up rows by hand, and a run folder with a failed flight);
a fan study's medians, onsets and verdict by hand, and its report of a run folder; the report reaches run
folders through runlog only."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from sweep_helpers import FAN_TWO, FakeFly, write_study

from analysis import fan_study as fs, sweep_numerical as sn, sweep_report as sr, sweep_sitl as ss
from etasmc_sitl.runlog.sweep import SITL_ROWS, read_manifest
from etasmc_sitl.sweep.runner import run_sweep
from etasmc_sitl.sweep.study import load_study


def made_up_rows():
    """4 scenarios x 2 algorithms x 2 followers. Alg 37 beats the proposed law on error only at D factor 2."""
    rows = []
    for s, (d_factor, ev_p, ev_a, er_p, er_a) in enumerate([(0.5, 100, 300, 0.05, 0.20), (0.5, 110, 280, 0.06, 0.15),
                                                            (2.0, 120, 250, 0.05, 0.03), (2.0, 90, 80, 0.05, 0.02)]):
        for alg, ev, er in (("proposed", ev_p, er_p), ("alg37", ev_a, er_a)):
            for f in (1, 2):
                rows.append({"chunk": "n002-c00000", "algorithm": alg, "follower": f, "scenario": s, "seed": s,
                             "n_followers": 2, "edges": 1 + s % 2, "alg37_D_factor": d_factor, "tau": 0.35,
                             "events": ev + (10 if f == 2 else -10), "mean_consensus_error_m": er,
                             "min_inter_event_s": 0.01, "max_inter_event_s": 1.0,
                             "min_inter_event_after_transient_s": 0.02, "max_consensus_error_m": 2 * er})
    return pd.DataFrame(rows)


def test_shares_distributions_and_effects_by_hand():
    ps = sn.per_scenario(made_up_rows())
    assert len(ps) == 8
    p0 = ps[(ps["scenario"] == 0) & (ps["algorithm"] == "proposed")].iloc[0]
    assert p0["total_events"] == 200 and p0["events_per_follower"] == 100 and p0["mean_consensus_error_m"] == 0.05
    comp = sn.comparisons(ps, ["proposed", "alg37"])
    assert comp["proposed_vs_alg37_events"].tolist() == [True, True, True, False]
    assert comp["proposed_vs_alg37_error"].tolist() == [True, True, False, False]
    h2h = sn.head_to_head(comp).set_index("metric")["share"]
    assert (h2h["events"], h2h["error"], h2h["both"]) == (0.75, 0.5, 0.5)
    dist = sn.distribution(ps, ["proposed", "alg37"]).set_index(["algorithm", "metric"])
    assert dist.loc[("proposed", "events_per_follower"), "median"] == 105
    assert dist.loc[("alg37", "mean_consensus_error_m"), "median"] == pytest.approx(0.09)
    params = sn.varied_parameters(ps, {"varied": ["alg37_D_factor"]})
    assert params == ["edges", "alg37_D_factor"]         # tau and N do not vary
    eff = sn.parameter_effects(ps, comp, params, ["proposed", "alg37"])
    d = eff[eff["parameter"] == "alg37_D_factor"].set_index("level")
    assert d.loc[0.5, "share_proposed_vs_alg37_both"] == 1.0 and d.loc[2.0, "share_proposed_vs_alg37_both"] == 0.0
    assert d.loc[2.0, "alg37_mean_consensus_error_m_median"] == pytest.approx(0.025)
    text = "\n".join(sn.answer_on_D(eff))
    assert "holds in most scenarios for D in 0.5 x max |d| and fails for D in 2 x max |d|" in text


def test_many_distinct_values_are_binned_by_quantile():
    v = pd.Series(np.linspace(0, 1, 100))
    lev, order = sn.levels(v)
    assert len(order) == sn.QUANTILE_BINS and lev.nunique() == sn.QUANTILE_BINS
    assert order[0] == pytest.approx(np.median(v[:20]))


def test_report_of_a_tiny_run(tiny_study, tmp_path):
    study, raw = tiny_study
    run_sweep(study, raw, tmp_path / "run", in_process=True, progress=False)
    path = sr.write_report(tmp_path / "run", tmp_path / "report")
    text = path.read_text()
    assert text.startswith("# Sweep report: `tiny`")
    assert "12 scenarios, algorithms: proposed, Alg 37" in text
    assert "the proposed law fires fewer events than Alg 37 in **" in text
    assert "How wrong may Alg 37's D be?" in text and "### Alg 37's D / true max |d|" in text
    h2h = pd.read_csv(tmp_path / "report" / "head_to_head.csv")
    assert set(h2h["metric"]) == {"events", "error", "both"} and h2h["share"].between(0, 1).all()
    assert sr.main([str(tmp_path / "run"), "--out", str(tmp_path / "r2"), "--no-plots"]) == 0
    assert (tmp_path / "r2" / "report.md").exists() and not (tmp_path / "r2" / "distributions.png").exists()


def test_the_report_of_a_folder_that_is_no_sweep_exits_2(tmp_path, capsys):
    assert sr.main([str(tmp_path)]) == 2
    assert "not a sweep run folder (no manifest.json)" in capsys.readouterr().err


def made_up_sitl_rows():
    """2 winds x 1 D, 2 algorithms, 2 followers; scenario 1's alg37 flight failed for follower 2."""
    rows = []
    for s, wind in enumerate(("calm", "fan")):
        for alg, ev, er in (("proposed", 100, 0.1), ("alg37", 200, 0.2)):
            for f in (1, 2):
                ok = not (s == 1 and alg == "alg37" and f == 2)
                rows.append({"chunk": f"s{s:05d}", "algorithm": alg, "follower": f, "scenario": s, "seed": s,
                             "cell": s, "repeat": 0, "n_followers": 2, "wind": wind, "spawn_distance_m": 0.5,
                             "alg37_D": 0.3, "rate_hz": 50.0, "tau": 0.05, "loss": 0.0, "latency_ms": 0.0,
                             "speed": 5.0, "aircraft": "qav250", "completed": ok,
                             "reason": "completed" if ok else "LinkError: lost", "attempts": 1, "flight_wall_s": 5.0,
                             "flight_dir": f"flights/s{s:05d}", "events": ev + 10 * f, "setpoint_messages": 300,
                             "max_inter_event_s": 1.0, "min_inter_event_s": 0.02, "mean_consensus_error_m": er * f,
                             "max_consensus_error_m": 3 * er * f, "fan_zone_mean_error_m": er})
    return SITL_ROWS.tidy(pd.DataFrame(rows))


def test_the_sitl_summary_by_hand():
    rows = made_up_sitl_rows()
    assert ss.sitl_varied_columns(rows) == ["wind"] and ss.completed_flights(rows) == 3
    t = ss.sitl_summary(rows).set_index(["wind", "algorithm"])
    assert t.loc[("calm", "alg37"), "events_per_follower"] == 215 and t.loc[("calm", "proposed"), "flights"] == 1
    assert t.loc[("calm", "alg37"), "mean_consensus_error_m"] == pytest.approx(0.3)         # (0.2 + 0.4) / 2
    assert t.loc[("calm", "alg37"), "max_consensus_error_m"] == pytest.approx(1.2)
    assert t.loc[("fan", "alg37"), "completed"] == 0                 # one follower failed: the flight did not
    assert np.isnan(t.loc[("fan", "alg37"), "events_per_follower"])
    assert t.loc[("fan", "proposed"), "completed"] == 1


def test_the_sitl_report_of_a_run_folder(two_flights, tmp_path):
    study, raw = two_flights
    out = tmp_path / "run"
    fly = FakeFly(fail=[None, RuntimeError("lost a vehicle")])
    run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=fly.task())
    report = sr.write_report(out)
    assert report == out / "report" / "report.md"
    text = report.read_text()
    assert text.startswith("# SITL sweep `two`")
    assert "2 scenarios x 2 algorithms, 2 flights completed, 2 failed or incomplete" in text
    assert "- scenario 1 (flights/s00001), proposed, follower 1: RuntimeError: lost a vehicle" in text
    table = pd.read_csv(out / "report" / "summary.csv")
    assert list(table.columns[:2]) == ["alg37_D", "algorithm"] and len(table) == 4
    assert json.loads((out / "manifest.json").read_text())["mode"] == read_manifest(out)["mode"] == "sitl"
    assert sr.main([str(out), "--out", str(tmp_path / "r2")]) == 0
    assert (tmp_path / "r2" / "report.md").read_text() == text


# per (algorithm, outlet diameter): outlet speed -> (fan-zone error m, events per follower); None: the flights of
# repeats 0 and 1 did not complete (such a flight counts as above every limit, events too). Calm air: proposed
# 0.15 m / 100 events, Alg 37 0.12 m / 200. The onsets by hand in the comments.
FAN_CASES = {
    ("proposed", 0.5): {3: (0.2, 100), 6: (0.35, 100), 9: (0.6, 100)},        # 2x calm (0.3) at 6, 0.5 m at 9
    ("alg37", 0.5): {3: (0.25, 200), 6: (0.55, 300), 9: (0.9, 450)},          # 2x (0.24) at 3, 0.5 m at 6; ev 9
    ("proposed", 1.0): {3: (0.2, 100), 6: (None, 100), 9: (0.3, 100)},        # 6: 2 of 3 repeats failed
    ("alg37", 1.0): {3: (0.3, 200), 6: (0.4, 200), 9: (0.45, 200)},           # 2x at 3, never 0.5 m
}
CALM = {"proposed": (0.15, 100), "alg37": (0.12, 200)}


def made_up_fan_rows():
    rows, scenario = [], 0
    cells = [("calm", None, CALM)] * 2 + [
        (f"fan_{u}ms_{d:g}m", u, {a: FAN_CASES[(a, d)][u] for a in ("proposed", "alg37")})
        for u in (3, 6, 9) for d in (0.5, 1.0)]
    for repeat in range(3):
        for cell, (wind, _, values) in enumerate(cells):
            for alg in ("proposed", "alg37"):
                err, ev = values[alg]
                ok = not (err is None and repeat < 2)
                err = 0.2 if err is None else err
                for f, k in ((1, 0.9), (2, 1.1)):                # follower means = the value
                    x = err * k * (1 + 0.01 * (repeat - 1))       # repeats around the value: median = value
                    rows.append({"chunk": f"s{scenario:05d}", "algorithm": alg, "follower": f, "scenario": scenario,
                                 "seed": scenario, "cell": cell, "repeat": repeat, "n_followers": 2, "wind": wind,
                                 "spawn_distance_m": 0.5, "alg37_D": 0.3, "rate_hz": 50.0, "tau": 0.05, "loss": 0.0,
                                 "latency_ms": 0.0, "speed": 2.0, "aircraft": "qav250", "completed": ok,
                                 "reason": "completed" if ok else "SafetyStop: divergence", "attempts": 1,
                                 "flight_wall_s": 15.0, "flight_dir": f"flights/s{scenario:05d}/{alg}",
                                 "events": ev * k, "setpoint_messages": 300, "max_inter_event_s": 1.0,
                                 "min_inter_event_s": 0.02, "mean_consensus_error_m": x / 2,
                                 "max_consensus_error_m": 3 * x, "fan_zone_mean_error_m": x})
            scenario += 1
    return SITL_ROWS.tidy(pd.DataFrame(rows))


def test_fan_labels_carry_the_outlet():
    assert fs.fan_outlet("fan_12ms_1m") == (12.0, 1.0) and fs.fan_outlet("bigfan_2.5ms_0.75m") == (2.5, 0.75)
    assert fs.fan_outlet("calm")[0] == 0.0 and np.isnan(fs.fan_outlet("calm")[1])
    assert np.isnan(fs.fan_outlet("gusts")).all()
    assert fs.is_fan_study({"varied": ["fan_outlet_speed_m_s"]}) and not fs.is_fan_study({"varied": ["wind"]})


def test_fan_medians_onsets_and_verdict_by_hand():
    flights = fs.fan_flights(made_up_fan_rows())
    assert len(flights) == 8 * 3 * 2 and flights["completed"].sum() == 48 - 2
    t = fs.fan_summary(flights, ["proposed", "alg37"])
    calm = t[t["fan_outlet_speed_m_s"] == 0].set_index("algorithm")
    assert len(calm) == 2 and calm["fan_outlet_diameter_m"].isna().all() and (calm["flights"] == 6).all()
    assert calm.loc["proposed", "fan_zone_mean_error_m_median"] == pytest.approx(0.15)
    assert calm.loc["alg37", "events_per_follower_median"] == pytest.approx(200)
    row = t[(t["fan_outlet_speed_m_s"] == 6) & (t["fan_outlet_diameter_m"] == 1.0) & (t["algorithm"] == "proposed")]
    assert (row["flights"].item(), row["completed"].item()) == (3, 1)
    row = t[(t["fan_outlet_speed_m_s"] == 9) & (t["fan_outlet_diameter_m"] == 0.5) & (t["algorithm"] == "alg37")]
    assert row["fan_zone_mean_error_m_median"].item() == pytest.approx(0.9)
    assert row["max_consensus_error_m_median"].item() == pytest.approx(3 * 0.9 * 1.1)     # the worst follower
    o = fs.fan_onsets(flights, ["proposed", "alg37"]).set_index(["algorithm", "fan_outlet_diameter_m"])
    got = o[["speed_error_over_relative_m_s", "speed_error_over_absolute_m_s", "speed_events_over_relative_m_s"]]
    expected = {("proposed", 0.5): (6, 9, np.nan), ("alg37", 0.5): (3, 6, 9),
                ("proposed", 1.0): (6, 6, 6), ("alg37", 1.0): (3, np.nan, np.nan)}
    for key, want in expected.items():
        np.testing.assert_array_equal(got.loc[key].to_numpy(float), np.array(want, float), err_msg=str(key))
    assert o.loc[("alg37", 0.5), "calm_fan_zone_mean_error_m"] == pytest.approx(0.12)
    answer, lines = fs.fan_verdict(o.reset_index())
    assert answer == "mixed" and fs._first(np.nan, np.nan) == "neither" and fs._first(6.0, 6.0) == "same"
    assert "- outlet 0.5 m, fan-zone error above 0.5 m: **Alg 37 first** (Alg 37 at 6 m/s, proposed at 9 m/s)" in lines
    assert ("- outlet 1 m, fan-zone error above 0.5 m: **the proposed law first** (Alg 37 at -, proposed at 6 m/s)"
            in lines)
    assert "- outlet 1 m, events above 2 x calm: **the proposed law first** (Alg 37 at -, proposed at 6 m/s)" in lines
    assert "- outlet 0.5 m, events above 2 x calm: **Alg 37 first** (Alg 37 at 9 m/s, proposed at -)" in lines
    one = o.reset_index()
    one = one[one["fan_outlet_diameter_m"] == 0.5]
    assert fs.fan_verdict(one)[0] == "yes"
    # the incomplete flights left out instead: proposed, 1 m, 6 m/s is its one completed repeat (0.202 m), and at
    # 9 m/s 0.3 m is not above 2 x 0.15: it never degrades
    left_out = fs.fan_onsets(flights, ["proposed", "alg37"], incomplete="excluded")
    row = left_out[(left_out["algorithm"] == "proposed") & (left_out["fan_outlet_diameter_m"] == 1.0)]
    assert row[["speed_error_over_relative_m_s", "speed_error_over_absolute_m_s"]].isna().all(axis=None)
    assert fs.fan_verdict(left_out)[0] == "mixed"            # 0.5 m: Alg 37 first; 1 m: neither
    with pytest.raises(ValueError, match="incomplete = 'ignored': accepted: above, excluded"):
        fs.fan_onsets(flights, ["proposed"], incomplete="ignored")


def test_the_fan_report_of_a_run_folder(tmp_path):
    study, raw = load_study(write_study(tmp_path, FAN_TWO))
    out = tmp_path / "run"
    run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=FakeFly().task())
    text = sr.write_report(out).read_text()
    assert "## Fan strength" in text and "### Does Alg 37 become unacceptably high first?" in text
    assert "![fan study](fan_study.png)" in text and "did not complete (below)" not in text
    for name in ("fan_flights.csv", "fan_summary.csv", "fan_onsets.csv", "fan_study.png", "summary.csv"):
        assert (out / "report" / name).is_file(), name
    t = pd.read_csv(out / "report" / "fan_summary.csv")
    assert t["fan_outlet_speed_m_s"].tolist() == [0.0, 0.0, 3.0, 3.0] and (t["completed"] == 1).all()


def test_the_report_imports_neither_the_sweep_nor_the_fleet():
    """analysis.sweep_report reads run folders through etasmc_sitl.runlog only (checked in a fresh interpreter)."""
    import subprocess
    import sys

    code = ("import sys, analysis.sweep_report; "
            "print(sorted(m for m in sys.modules if m.startswith(('etasmc_sitl.sweep', 'etasmc_sitl.fleet', "
            "'etasmc_sitl.numerics', 'mavsdk', 'distributed'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"


def test_a_flights_skipped_tick_share_comes_from_its_outcome(tmp_path):
    d = tmp_path / "flights" / "s00000" / "proposed"
    d.mkdir(parents=True)
    (d / "outcome.json").write_text(json.dumps([{"ticks": {"1": {"served": 90, "skipped": 10},
                                                           "2": {"served": 100, "skipped": 0}}}]))
    assert fs.skipped_tick_share(d) == pytest.approx(10 / 200)
    assert math.isnan(fs.skipped_tick_share(tmp_path / "nowhere"))
    rows = made_up_fan_rows()
    flights = fs.fan_flights(rows, tmp_path)
    assert "skipped_tick_share" in flights and "skipped_tick_share" not in fs.fan_flights(rows)
