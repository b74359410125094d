"""The equal-events fronts of a SITL study (analysis.sitl_fronts): settings from each flight's own mission, repeat
means and ranges, each law's best error within a budget, the verdict against the spread between repeats; and the
committed summary (analysis/examples/fronts/) consistent with itself."""

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.sitl_fronts import (BUDGETS, budget_table, equal_error, flight_table, setting_table, verdicts,
                                  write_fronts)
from etasmc_sitl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "analysis" / "examples" / "fronts"

# (algorithm, cell, repeat, knobs, events per follower, mean error, fan-zone error)
FLIGHTS = [
    ("proposed", 0, 0, (0.05, 1.0), 300, 0.18, 0.27), ("proposed", 0, 1, (0.05, 1.0), 310, 0.19, 0.27),
    ("proposed", 1, 0, (0.12, 1.0), 110, 0.20, 0.30), ("proposed", 1, 1, (0.12, 1.0), 100, 0.21, 0.26),
    ("alg37", 0, 0, (1.5, 0.2), 330, 0.21, 0.32), ("alg37", 0, 1, (1.5, 0.2), 320, 0.22, 0.29),
    ("alg37", 1, 0, (2.0, 0.8), 100, 0.25, 0.40), ("alg37", 1, 1, (2.0, 0.8), 104, 0.27, 0.40),
]


def fake_run(tmp_path: Path, incomplete: tuple[int, str] | None = None) -> Path:
    """A SITL run folder as the sweep writes it (manifest, rows, each flight's mission.toml), 3 followers."""
    run = tmp_path / "run"
    (run / "rows").mkdir(parents=True)
    (run / "manifest.json").write_text(json.dumps({"mode": "sitl", "name": "fake", "algorithms": ["proposed",
                                                                                                   "alg37"]}))
    rows = []
    for alg, cell, rep, knobs, ev, err, fan in FLIGHTS:
        scenario = rep * 2 + cell
        folder = f"flights/s{scenario:05d}/{alg}"
        (run / folder).mkdir(parents=True)
        if alg == "proposed":
            text = f"[proposed]\ntau = {knobs[0]}\nbeta = {knobs[1]}\n"
        else:
            text = f"[alg37]\ndisturbance_bound = 0.3\nk1_factor = {knobs[0]}\nrho_b_fraction = {knobs[1]}\n"
        (run / folder / "mission.toml").write_text(text)
        for f, k in ((1, -1.0), (2, 0.0), (3, 1.0)):       # follower spread around the flight's means
            rows.append({"scenario": scenario, "algorithm": alg, "follower": f, "cell": cell, "repeat": rep,
                         "seed": 100 + scenario, "flight_dir": folder,
                         "completed": not (incomplete == (scenario, alg)),
                         "events": ev + 3 * k, "mean_consensus_error_m": err + 0.01 * k,
                         "fan_zone_mean_error_m": fan + 0.02 * k})
    pd.DataFrame(rows).to_parquet(run / "rows" / "part-s00000.parquet")
    return run


def test_flights_read_their_settings_from_their_own_missions(tmp_path):
    f = flight_table(fake_run(tmp_path))
    assert len(f) == 8
    a = f[(f["algorithm"] == "alg37") & (f["cell"] == 1)].iloc[0]
    np.testing.assert_allclose([a["alg37_K1"], a["alg37_rho_b"]], [0.6, 0.8 * 0.3])
    assert a["label"] == "K1 0.6, rho_b 0.24"
    p = f[(f["algorithm"] == "proposed") & (f["cell"] == 1) & (f["repeat"] == 1)].iloc[0]
    assert (p["tau"], p["beta"], p["label"]) == (0.12, 1.0, "tau 0.12, beta 1")
    np.testing.assert_allclose([p["events_per_follower"], p["mean_consensus_error_m"],
                                p["fan_zone_mean_error_m"], p["worst_follower_error_m"]], [100, 0.21, 0.26, 0.22])


def test_settings_are_repeat_means_with_their_ranges(tmp_path):
    s = setting_table(flight_table(fake_run(tmp_path))).set_index(["algorithm", "cell"])
    np.testing.assert_allclose(s.loc[("proposed", 1), ["events_per_follower", "events_per_follower_range",
                                                       "mean_consensus_error_m", "mean_consensus_error_m_range",
                                                       "fan_zone_mean_error_m_range"]].to_numpy(float),
                               [105, 10, 0.205, 0.01, 0.04])
    assert s["complete"].all() and (s["repeats"] == 2).all()


def test_best_error_within_a_budget_and_the_verdict_against_the_spread(tmp_path):
    b = budget_table(setting_table(flight_table(fake_run(tmp_path))), budgets=(50, 105, 400))
    m = b[b["measure"] == "mean_consensus_error_m"].set_index("event_budget_per_follower")
    assert m.loc[50, "verdict"] == "one law has no setting"
    # at 105: proposed tau 0.12 (105 events, 0.205 m, range 0.01) against Alg 37 (102, 0.26 m, range 0.02)
    assert (m.loc[105, "proposed_setting"], m.loc[105, "alg37_setting"]) == ("tau 0.12, beta 1", "K1 0.6, rho_b 0.24")
    np.testing.assert_allclose([m.loc[105, "difference_m"], m.loc[105, "spread_m"]], [-0.055, 0.02])
    assert m.loc[105, "verdict"] == "proposed lower"
    # at 400: each law's best is its tau 0.05 / K1 0.45 setting: 0.185 against 0.215, spread 0.01
    assert m.loc[400, "verdict"] == "proposed lower"
    fz = b[b["measure"] == "fan_zone_mean_error_m"].set_index("event_budget_per_follower")
    # fan zone at 400: proposed best 0.27 (range 0) over 0.28 (range 0.04); Alg 37 0.305 (range 0.03)
    np.testing.assert_allclose([fz.loc[400, "proposed_best_error_m"], fz.loc[400, "alg37_best_error_m"],
                                fz.loc[400, "spread_m"]], [0.27, 0.305, 0.03])
    assert fz.loc[400, "verdict"] == "proposed lower"          # by 0.035 > the spread 0.03
    # fan zone at 105: proposed 0.28 (range 0.04) against Alg 37 0.40 (range 0): lower by 0.12
    assert fz.loc[105, "verdict"] == "proposed lower"
    v = verdicts(b)
    assert v["mean_consensus_error_m"]["budgets_with_both_laws"] == [105, 400]
    assert v["mean_consensus_error_m"]["claim_holds"] is True


def test_a_difference_inside_the_spread_is_no_difference_and_incomplete_settings_are_left_out(tmp_path):
    run = fake_run(tmp_path, incomplete=(3, "proposed"))      # proposed cell 1, repeat 1
    s = setting_table(flight_table(run))
    assert not s.set_index(["algorithm", "cell"]).loc[("proposed", 1), "complete"]
    b = budget_table(s, budgets=(150,))
    assert (b["verdict"] == "one law has no setting").all()    # proposed's only setting under 150 is incomplete
    wide = s.copy()
    wide.loc[wide["algorithm"] == "alg37", "mean_consensus_error_m_range"] = 0.5
    b = budget_table(wide, budgets=(400,))
    assert b.set_index("measure").loc["mean_consensus_error_m", "verdict"] == "within spread"
    assert verdicts(b)["mean_consensus_error_m"]["claim_holds"] is False


def test_at_equal_error_the_other_laws_fewest_events(tmp_path):
    eq = equal_error(setting_table(flight_table(fake_run(tmp_path)))).set_index(["measure", "law"])
    a = eq.loc[("mean_consensus_error_m", "alg37")]
    # Alg 37's best: 0.215 m at 325 events; the proposed law reaches it (0.205 m) at 105 events
    np.testing.assert_allclose([a["best_error_m"], a["events_per_follower"], a["other_fewest_events_per_follower"]],
                               [0.215, 325, 105])
    p = eq.loc[("mean_consensus_error_m", "proposed")]
    assert np.isnan(p["other_fewest_events_per_follower"]) and p["other_setting"] == ""


def test_a_run_folder_that_is_not_a_sitl_sweep_is_refused(tmp_path):
    run = fake_run(tmp_path)
    (run / "manifest.json").write_text(json.dumps({"mode": "numerical", "algorithms": ["proposed"]}))
    with pytest.raises(ConfigError, match="needs a SITL sweep"):
        flight_table(run)


def test_the_report_writes_its_files(tmp_path):
    path = write_fronts(fake_run(tmp_path), tmp_path / "out", plots=False)
    out = path.parent
    assert {p.name for p in out.iterdir()} == {"report.md", "fronts_flights.csv", "fronts_settings.csv",
                                               "fronts_budget.csv", "fronts_equal_error.csv", "fronts.json"}
    assert "holds" in path.read_text()


@pytest.mark.skipif(not (EXAMPLE / "fronts_flights.csv").exists(), reason="no committed fronts example")
def test_the_committed_fronts_summary_follows_from_its_flights():
    flights = pd.read_csv(EXAMPLE / "fronts_flights.csv")
    settings = setting_table(flights)
    pd.testing.assert_frame_equal(settings.reset_index(drop=True),
                                  pd.read_csv(EXAMPLE / "fronts_settings.csv"), check_dtype=False, rtol=1e-5)
    budget = budget_table(settings, BUDGETS)
    committed = pd.read_csv(EXAMPLE / "fronts_budget.csv", keep_default_na=False, na_values=[""])
    for col in ("proposed_best_error_m", "alg37_best_error_m", "difference_m", "spread_m"):
        np.testing.assert_allclose(budget[col].to_numpy(float), committed[col].to_numpy(float), rtol=1e-5)
    assert budget["verdict"].tolist() == committed["verdict"].tolist()
    assert json.loads((EXAMPLE / "fronts.json").read_text())["verdict"] == verdicts(budget)
    # the study's acceptance: at least 5 budgets with both laws, 3 repeats per setting
    assert all(len(v["budgets_with_both_laws"]) >= 5 for v in verdicts(budget).values())
    assert (settings["repeats"] >= 3).all()
