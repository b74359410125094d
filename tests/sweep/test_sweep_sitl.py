"""The SITL study kind (`mode = "sitl"`): one real sweep of two scenarios on a 2-process LocalCluster, the two
flights side by side (each its own simulator on its own block of ports), then resumed; one real scenario with a
scaled fan, each algorithm on its own; the shipped studies; bad study files refused with a message."""

from __future__ import annotations

import json

import pandas as pd
import pytest
from sweep_helpers import FAN, FAN_TWO, MISSIONS, TWO, write_study

from etasmc_sitl.config import read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.wind import load_wind
from etasmc_sitl.runlog.sweep import SITL_ROW_COLUMNS, read_manifest, read_rows
from etasmc_sitl.sweep.runner import run_sweep
from etasmc_sitl.sweep.sitl import SitlStudy
from etasmc_sitl.sweep.study import load_study


# ------------------------------------------------------------------ the real thing
@pytest.mark.timeout(180)
def test_two_sitl_scenarios_fly_side_by_side_on_a_two_worker_local_cluster_and_resume(two_flights, tmp_path):
    study, raw = two_flights
    out = tmp_path / "run"
    o = run_sweep(study, raw, out, workers=2, progress=False)
    assert o.where == "LocalCluster(2 workers)" and sorted(o.computed) == ["s00000", "s00001"] and o.complete
    rows = read_rows(out)
    assert list(rows.columns) == list(SITL_ROW_COLUMNS)
    assert len(rows) == 2 * 2 * 3                                   # scenarios x algorithms x followers
    bad = rows[~rows["completed"]]
    assert bad.empty, bad[["scenario", "algorithm", "reason"]].drop_duplicates().to_string()
    assert set(rows["reason"]) == {"completed"} and set(rows["attempts"]) == {1}
    assert sorted(rows.drop_duplicates("scenario")["alg37_D"]) == [0.3, 0.6]
    assert (rows["events"] > 0).all() and rows["mean_consensus_error_m"].between(0, 2).all()
    spans = []
    for key in ("s00000", "s00001"):
        d = out / "flights" / key
        for name in ("mission.toml", "summary.csv", "outcome.json", "events.csv", "sim-proposed.log",
                     "sim-alg37.json"):
            assert (d / name).is_file(), f"{key}: {name}"
        assert pd.read_parquet(d / "records.parquet")["algorithm"].nunique() == 2
        assert (rows.loc[rows["chunk"] == key, "flight_dir"] == f"flights/{key}").all()
        spans.append(((d / "mission.toml").stat().st_mtime, (d / "outcome.json").stat().st_mtime))
    (a0, a1), (b0, b1) = spans
    assert a0 < b1 and b0 < a1, f"the two scenarios did not fly side by side: {spans}"
    manifest = read_manifest(out)
    assert manifest["mode"] == "sitl" and manifest["varied"] == ["alg37_D", "spawn_distance_m"]
    assert (out / "base_mission.toml").is_file() and not (out / "base_scenario.toml").exists()
    assert (out / "study.toml").read_text().count('mode = "sitl"') == 1

    again = run_sweep(study, raw, out, workers=2, progress=False)
    assert again.computed == [] and sorted(again.skipped) == ["s00000", "s00001"]
    assert again.where == "nothing to do"
    pd.testing.assert_frame_equal(read_rows(out), rows)


@pytest.mark.timeout(180)
def test_a_scaled_fan_flies_from_its_flight_folder(tmp_path):
    """Scenario 1 of FAN_TWO (3 m/s from a 1 m outlet), Alg 37 alone, in-process: the scaled table written into
    the algorithm's own flight folder, the mission flown naming it, and the simulator blowing it. (Each algorithm
    on its own, with two of them: tests/sweep/test_sweep_fly.py.)"""
    study, _ = load_study(write_study(tmp_path, FAN_TWO.replace('["proposed", "alg37"]', '["alg37"]')))
    rows = study.run(study.plan()[1], tmp_path / "run")
    assert len(rows) == 3 and set(rows["wind"]) == {"fan_3ms_1m"}
    bad = rows[~rows["completed"]]
    assert bad.empty, bad[["algorithm", "reason"]].drop_duplicates().to_string()
    d = tmp_path / "run" / "flights" / "s00001" / "alg37"
    assert (rows["flight_dir"] == "flights/s00001/alg37").all()
    table = d / "fan_3ms_1m.toml"
    assert read_toml(d / "mission.toml")["sim"]["wind"] == str(table.resolve())
    assert load_wind(table).fan.centre_and_width(2.0) == pytest.approx((3.0, 0.74))
    # the jet blows toward paper -y = south: the vehicles met it as a negative north wind, and no other
    truth = pd.read_csv(d / "truth-alg37.csv")
    assert truth["wind_north_m_s"].min() < -0.5 and (truth["wind_north_m_s"] <= 1e-9).all()
    assert [o["algorithm"] for o in json.loads((d / "outcome.json").read_text())] == ["alg37"]


# ------------------------------------------------------------------ study files
def test_the_shipped_sitl_study_loads_with_its_grid():
    study, _ = load_study(MISSIONS / "study_sitl.toml")
    assert isinstance(study, SitlStudy) and study.scenarios == 8 and study.algorithms == ["proposed", "alg37"]
    assert study.speed == 5.0 and study.n_followers == 3 and study.retryable
    assert [c.indices for c in study.plan()] == [(i,) for i in range(8)]             # one scenario per chunk
    assert [c.key for c in study.plan()] == [f"s{i:05d}" for i in range(8)]
    assert study.varied() == ["alg37_D", "spawn_distance_m", "wind"]
    assert study.base_record()[0] == "base_mission.toml"
    assert study.default_workers() >= 1


def test_the_shipped_fan_study_loads_with_its_grid():
    study, _ = load_study(MISSIONS / "study_fan.toml")
    assert isinstance(study, SitlStudy) and study.scenarios == 6 * 2 * 3 and study.independent_flights
    assert study.varied() == ["fan_outlet_diameter_m", "fan_outlet_speed_m_s", "spawn_distance_m"]
    assert study.base_mission.alg37.disturbance_bound == 0.3        # Alg 37 designed for the calm-air bound
    labels = [study.draw(i).params["wind"] for i in range(12)]
    assert labels == ["calm", "calm"] + [f"fan_{u}ms_{d}m" for u in (3, 6, 9, 12, 15) for d in ("0.5", "1")]


def test_the_fingerprint_covers_the_base_mission_and_the_wind_files(tmp_path):
    wind = tmp_path / "wind.toml"
    wind.write_text(FAN.read_text())
    text = TWO.replace("alg37_D = [0.3, 0.6]", f'wind = ["", "{wind}"]')
    study, raw = load_study(write_study(tmp_path, text))
    before = study.fingerprint(raw)
    wind.write_text(FAN.read_text() + "\n# changed\n")
    assert study.fingerprint(raw) != before
    # ... and the base fan table of the fan dimensions
    study, raw = load_study(write_study(tmp_path, FAN_TWO.replace(str(FAN), str(wind))))
    before = study.fingerprint(raw)
    wind.write_text(FAN.read_text())
    assert study.fingerprint(raw) != before


def test_algorithms_default_to_the_missions(tmp_path):
    study, _ = load_study(write_study(tmp_path, TWO.replace('algorithms = ["proposed", "alg37"]\n', "")))
    assert study.algorithms == list(study.base_mission.algorithms)


NOWIND = f'"{MISSIONS / "paper_experiment_nowind.toml"}"'


@pytest.mark.parametrize("change, match", [
    (("seed = 3", "seed = 3\nbogus = 1"), r"unknown key 'bogus'; accepted: .*mission"),
    (("[vary]", "[vary]\nalg37_DD = 1"), r"\[vary\]: unknown key 'alg37_DD'; accepted: .*alg37_D"),
    (("alg37_D = [0.3, 0.6]", "alg37_D = []"), r"alg37_D = \[\]: an empty list"),
    (("alg37_D = [0.3, 0.6]", "alg37_D = {min = 0.6, max = 0.3}"), r"an empty range \(min 0.6 > max 0.3\)"),
    (("alg37_D = [0.3, 0.6]", "alg37_D = [0.3, -1]"), r"alg37_D = \[0.3, -1\]: value -1 is not accepted"),
    (("alg37_D = [0.3, 0.6]", "rate_hz = [50, 500]"), r"rate_hz = \[50, 500\]: value 500 is not accepted"),
    (("alg37_D = [0.3, 0.6]", "loss = 1"), r"loss = 1: value 1 is not accepted; accepted: numbers in \[0, 1\)"),
    (("alg37_D = [0.3, 0.6]", "wind = []"), r"wind = \[\]: expected a wind table file"),
    (("alg37_D = [0.3, 0.6]", 'wind = ["", ""]'), r"wind = \['', ''\]: a file is listed twice"),
    (("alg37_D = [0.3, 0.6]", 'wind = ["", "no_such_wind.toml"]'), r"'no_such_wind.toml' is not a file"),
    ((NOWIND, '"no_such_mission.toml"'), r"mission = 'no_such_mission.toml': the base mission does not load: .*no such"),
    (("hover_s = 1.0", "hover_s = -1.0"), r"the base mission is refused: .*hover_s = -1.0: expected a finite"),
    (("[set.sequence]", "[set.law]\nrate_hz = 500\n[set.sequence]"), r"the base mission is refused: .*rate_hz"),
    (("[set.sequence]", "[set.source]\nx = 1\n[set.sequence]"), r"\[set\]: unknown key 'source'; accepted: the miss"),
    (("[set.sequence]", "[set.sim]\naircraft = \"kinematic\"\n[set.sequence]"),
     r"scenario 0 of the study is refused: wind .*fan.toml' with aircraft 'kinematic': the kinematic stand-in"),
    (('design = "grid"', 'design = "grid"\nscenarios = 3'), r"the grid has 2 cells x 1 repeats = 2 scenarios"),
    (('design = "grid"', 'design = "random"\nrepeats = 2'), r"repeats is for design = \"grid\""),
    (('design = "grid"', 'design = "random"\nscenarios = 0'), r"scenarios = 0: expected an integer >= 1"),
    (('design = "grid"', 'design = "lattice"'), r"design = 'lattice': accepted values are 'grid', 'paired', 'random'"),
    (('speed = "max"', "speed = 0"), r"speed = 0: expected a number in \(0, 50\]"),
    (('speed = "max"', "speed = 51"), r"speed = 51: expected a number in \(0, 50\]"),
    (('speed = "max"', 'speed = "fast"'), r"speed = 'fast': accepted: a number in \(0, 50\], or \"max\" \(lockstep\)"),
    (("seed = 3", "seed = 3\nattempts = 0"), r"attempts = 0: expected an integer >= 1"),
    (('algorithms = ["proposed", "alg37"]', 'algorithms = ["proposed", "alg99"]'), r"alg99"),
    (('mode = "sitl"', 'mode = "hardware"'), r"mode = 'hardware': accepted values are 'numerical', 'sitl'"),
])
def test_bad_sitl_study_files_are_refused_with_a_message(tmp_path, change, match):
    text = TWO.replace(*change)
    if "kinematic" in change[1]:          # the kinematic stand-in refuses wind: a windy scenario is refused
        text = text.replace("alg37_D = [0.3, 0.6]", f"wind = \"{FAN}\"")
    assert text != TWO
    with pytest.raises(ConfigError, match=match):
        load_study(write_study(tmp_path, text))


@pytest.mark.parametrize("change, match", [
    (("fan_outlet_speed_m_s = [0.0, 3.0]", "fan_outlet_speed_m_s = [0.0, -3.0]"),
     r"fan_outlet_speed_m_s = \[0.0, -3.0\]: value -3.0 is not accepted; accepted: numbers in \[0, inf\)"),
    (("fan_outlet_diameter_m = 1.0", "fan_outlet_diameter_m = 0.0"),
     r"fan_outlet_diameter_m = 0.0: value 0.0 is not accepted; accepted: numbers in \(0, inf\)"),
    (("fan_outlet_diameter_m = 1.0", "fan_outlet_diameter_m = [0.5, 1.5]"),
     (r"\[vary\] fan_outlet_diameter_m = 0.5, 1.5: fan_outlet_diameter_m = 1.5: accepted: numbers in \(0, 1\] "
      r"\(an outlet centred 0.5 m above the floor")),
    (("fan_outlet_speed_m_s = [0.0, 3.0]", "fan_outlet_speed_m_s = []"), r"fan_outlet_speed_m_s = \[\]: an empty list"),
    (("fan_outlet_diameter_m = 1.0", 'fan_outlet_diameter_m = 1.0\nwind = ["", "x.toml"]'),
     r"\[vary\] fan_outlet_speed_m_s and wind both choose the wind table"),
    (("fan_outlet_diameter_m = 1.0", "fan_outlet_diameter_m = 1.0\nfan_outlet_d = 1"),
     r"\[vary\]: unknown key 'fan_outlet_d'; accepted: .*fan_outlet_diameter_m"),
    ((f'fan_table = "{FAN}"', 'fan_table = "no_such_fan.toml"'), r"fan_table = 'no_such_fan.toml': not a file"),
    ((f'fan_table = "{FAN}"', f'fan_table = "{FAN.parent / "steady_3ms.toml"}"'),
     r"fan_table = .*steady_3ms.toml': fan table .*: a base fan table holds a \[fan\] and nothing else"),
    ((f'fan_table = "{FAN}"\n', ""), r"scale a base fan table: set fan_table = \"...\""),   # the mission is calm
    (("independent_flights = true", "independent_flights = 1"), r"independent_flights = 1: accepted: true or false"),
])
def test_bad_fan_studies_are_refused_with_a_message(tmp_path, change, match):
    text = FAN_TWO.replace(*change)
    assert text != FAN_TWO
    with pytest.raises(ConfigError, match=match):
        load_study(write_study(tmp_path, text))


def test_a_fan_table_without_fan_dimensions_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"fan_table = .*: it is the base fan of \[vary\] fan_outlet_speed_m_s"):
        load_study(write_study(tmp_path, TWO.replace('seed = 3', f'seed = 3\nfan_table = "{FAN}"')))
