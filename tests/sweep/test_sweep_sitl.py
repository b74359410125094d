"""The SITL study kind (`mode = "sitl"`): one real sweep of two scenarios on a 2-process LocalCluster, the two
flights side by side (each its own simulator on its own block of ports), then resumed; the shipped study; bad
study files refused with a message."""

from __future__ import annotations

import pandas as pd
import pytest
from sweep_helpers import FAN, MISSIONS, TWO, write_study

from etasmc_sitl.errors import ConfigError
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


def test_the_fingerprint_covers_the_base_mission_and_the_wind_files(tmp_path):
    wind = tmp_path / "wind.toml"
    wind.write_text(FAN.read_text())
    text = TWO.replace("alg37_D = [0.3, 0.6]", f'wind = ["", "{wind}"]')
    study, raw = load_study(write_study(tmp_path, text))
    before = study.fingerprint(raw)
    wind.write_text(FAN.read_text() + "\n# changed\n")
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
    (('design = "grid"', 'design = "lattice"'), r"design = 'lattice': accepted values are 'grid', 'random'"),
    (("speed = 3.0", "speed = 0"), r"speed = 0: expected a number in \(0, 50\]"),
    (("speed = 3.0", "speed = 51"), r"speed = 51: expected a number in \(0, 50\]"),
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
