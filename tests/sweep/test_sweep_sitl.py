"""SITL sweeps (`mode = "sitl"`): one real sweep of two scenarios on a 2-process LocalCluster, the two flights
side by side (each its own simulator on its own block of ports); resuming; failed flights as rows; the port
reservation and its retry; bad study files refused with a message."""

from __future__ import annotations

import fcntl
import json
import math
from pathlib import Path

import pandas as pd
import pytest
from sweep_helpers import ROOT, write_study

from etasmc_sitl.cli import main
from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.sweep.dataset import read_manifest, read_rows
from etasmc_sitl.sweep.runner import run_sweep
from etasmc_sitl.sweep.sitl import (
    ROW_COLUMNS,
    SitlStudy,
    lock_dir,
    make_flight,
    plan_for,
    reserve_port_block,
    run_flight,
)
from etasmc_sitl.sweep.study import load_study

MISSIONS = ROOT / "missions"

# two short windless flights of both algorithms (about 9 s of wall time each at speed 3). Two flights side by
# side on 2 cores: at speed 5, PX4's offboard loss timeout (1 s) is 0.2 s of wall time, and on a machine that
# other jobs load too, a starved ground station misses it (the vehicles fail over to Hold); speed 3 gives 0.33 s
TWO = f"""
mode = "sitl"
name = "two"
mission = "{MISSIONS / 'paper_experiment_nowind.toml'}"
algorithms = ["proposed", "alg37"]
design = "grid"
seed = 3
speed = 3.0

[set.sequence]
form_up_s = 2.0
hover_s = 1.0

# two flights side by side on 2 cores: at speed 5 the mission's 1 s neighbour timeout is 0.2 s of wall time, and
# under that load a follower sometimes finds its neighbour stale at its first tick and holds (then it records
# nothing and its rows say completed = False); this test is about the sweep, so give the link more slack
[set.safety]
neighbour_timeout_s = 3.0

[vary]
alg37_D = [0.3, 0.6]
spawn_distance_m = {{min = 0.4, max = 0.8}}
"""


def two(tmp_path, text=TWO):
    return load_study(write_study(tmp_path, text))


# ------------------------------------------------------------------ the real thing
@pytest.mark.timeout(180)
def test_two_sitl_scenarios_fly_side_by_side_on_a_two_worker_local_cluster_and_resume(tmp_path):
    study, raw = two(tmp_path)
    out = tmp_path / "run"
    o = run_sweep(study, raw, out, workers=2, progress=False)
    assert o.where == "LocalCluster(2 workers)" and sorted(o.computed) == ["s00000", "s00001"] and o.complete
    rows = read_rows(out)
    assert list(rows.columns) == list(ROW_COLUMNS)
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

    again = run_sweep(study, raw, out, workers=2, progress=False)
    assert again.computed == [] and sorted(again.skipped) == ["s00000", "s00001"]
    assert again.where == "nothing to do"
    pd.testing.assert_frame_equal(read_rows(out), rows)


# ------------------------------------------------------------------ without flying: a stand-in for fly_all
class FakeFly:
    """Stands in for fleet.sitl.fly_all: writes a run folder and a summary; `fail`: what to raise, per call."""

    def __init__(self, fail=()):
        self.calls, self.fail = [], list(fail)

    def __call__(self, mission, algorithms, out, *, speed, base_port, progress):
        from etasmc_sitl.fleet.runner import FlightOutcome
        from etasmc_sitl.fleet.sitl import FlyResult

        self.calls.append((mission.name, base_port, mission.alg37.disturbance_bound))
        out.mkdir(parents=True, exist_ok=True)
        (out / "mission.toml").write_text(mission.to_toml())
        if self.fail:
            exc = self.fail.pop(0)
            if exc is not None:
                raise exc
        rows = [{"algorithm": a, "follower": f, "events": 10 + f, "setpoint_messages": 100, "max_inter_event_s": 1.0,
                 "min_inter_event_s": 0.02, "mean_consensus_error_m": 0.1 * f, "max_consensus_error_m": 0.5,
                 "fan_zone_mean_error_m": math.nan} for a in algorithms for f in (1, 2, 3)]
        return FlyResult([FlightOutcome(a, True, "completed", wall_s=2.0) for a in algorithms], pd.DataFrame(rows))


def test_a_resumed_sitl_sweep_flies_only_the_missing_scenarios(tmp_path):
    study, raw = two(tmp_path, TWO.replace("alg37_D = [0.3, 0.6]", "alg37_D = [0.15, 0.3, 0.6]"))
    out = tmp_path / "run"
    fly = FakeFly()
    o1 = run_sweep(study, raw, out, in_process=True, max_chunks=1, progress=False,
                   chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    assert o1.computed == ["s00000"] and o1.remaining == ["s00001", "s00002"] and len(fly.calls) == 1
    part0 = (out / "rows" / "part-s00000.parquet").stat().st_mtime_ns
    o2 = run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    assert o2.computed == ["s00001", "s00002"] and o2.skipped == ["s00000"]
    assert [c[2] for c in fly.calls] == [0.15, 0.3, 0.6]
    assert (out / "rows" / "part-s00000.parquet").stat().st_mtime_ns == part0
    rows = read_rows(out)
    assert len(rows) == 3 * 2 * 3 and rows["completed"].all()
    # the folder of another study is refused
    other, other_raw = two(tmp_path, TWO.replace("seed = 3", "seed = 4"))
    with pytest.raises(ConfigError, match="holds a different study"):
        run_sweep(other, other_raw, out, in_process=True, progress=False)


def test_a_failed_flight_is_a_row_with_its_reason_not_a_crashed_sweep(tmp_path):
    study, raw = two(tmp_path)
    out = tmp_path / "run"
    fly = FakeFly(fail=[RuntimeError("the simulator caught fire")])
    o = run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    assert o.complete
    rows = read_rows(out)
    first, second = rows[rows["scenario"] == 0], rows[rows["scenario"] == 1]
    assert len(first) == 6 and not first["completed"].any()
    assert set(first["reason"]) == {"RuntimeError: the simulator caught fire"}
    assert first["events"].isna().all() and (first["attempts"] == 1).all()
    assert second["completed"].all()


def test_a_follower_without_a_record_in_a_completed_flight_is_not_completed(tmp_path):
    study, _ = two(tmp_path)
    chunk = plan_for(study, tmp_path / "run")[0]

    def fly(*args, **kw):
        result = FakeFly()(*args, **kw)
        result.summary = result.summary[~((result.summary["algorithm"] == "alg37") & (result.summary["follower"] < 3))]
        return result

    rows = run_flight(study, chunk, fly=fly)
    held = rows[(rows["algorithm"] == "alg37") & (rows["follower"] < 3)]
    assert not held["completed"].any() and held["events"].isna().all()
    assert held["reason"].str.contains("recorded no law tick").all()
    assert rows.drop(held.index)["completed"].all()


def test_retry_failed_flies_only_the_failed_scenarios_again(tmp_path, tiny_study):
    study, raw = two(tmp_path)
    out = tmp_path / "run"
    fly = FakeFly(fail=[RuntimeError("lost a vehicle")])
    run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    assert not read_rows(out).query("scenario == 0")["completed"].any()
    plain = run_sweep(study, raw, out, in_process=True, progress=False,
                      chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    assert plain.computed == []                                     # a failed scenario is finished: not re-flown
    again = run_sweep(study, raw, out, in_process=True, progress=False, retry_failed=True,
                      chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    assert again.computed == ["s00000"] and again.skipped == ["s00001"] and read_rows(out)["completed"].all()
    numerical, numerical_raw = tiny_study
    with pytest.raises(ConfigError, match="--retry-failed is for SITL studies"):
        run_sweep(numerical, numerical_raw, tmp_path / "num", in_process=True, progress=False, retry_failed=True)
    assert not (tmp_path / "num").exists()


def test_a_simulator_that_cannot_bind_is_retried_on_a_new_block(tmp_path):
    study, _ = two(tmp_path)
    fly = FakeFly(fail=[LinkError("UDP ports 30000..30002 (+40, +10) are not all free"), None])
    chunk = plan_for(study, tmp_path / "run")[0]
    rows = run_flight(study, chunk, fly=fly)
    assert rows["completed"].all() and (rows["attempts"] == 2).all() and len(fly.calls) == 2
    # each attempt on a reserved block; the failed attempt's folder was replaced
    assert all(isinstance(c[1], int) for c in fly.calls)
    # out of attempts: a row, not an exception
    fly = FakeFly(fail=[LinkError("UDP ports 1..3 (+40, +10) are not all free")] * 3)
    rows = run_flight(study, chunk, fly=fly)
    assert not rows["completed"].any() and (rows["attempts"] == 3).all() and "not all free" in rows["reason"][0]


def test_port_blocks_reserved_by_two_tasks_on_one_machine_differ(tmp_path):
    with reserve_port_block(3, candidates=[41100, 41200]) as a, reserve_port_block(3, candidates=[41100, 41200]) as b:
        assert (a, b) == (41100, 41200)
        # a block locked by another process (here: another open file) is skipped
        with pytest.raises(LinkError, match="no free, unreserved block"), reserve_port_block(3, candidates=[41100]):
            pass
    with open(lock_dir() / "41300.lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with reserve_port_block(3, candidates=[41300, 41400]) as c:
            assert c == 41400
    with reserve_port_block(3, candidates=[41100]) as again:        # released on the way out
        assert again == 41100


# ------------------------------------------------------------------ study files
def test_the_shipped_sitl_study_loads_and_draws_its_grid():
    study, _ = load_study(MISSIONS / "study_sitl.toml")
    assert isinstance(study, SitlStudy) and study.scenarios == 8 and study.algorithms == ["proposed", "alg37"]
    assert study.chunk_size == 1 and study.speed == 5.0
    flights = [make_flight(study, i) for i in range(8)]
    cells = {(f.params["wind"], f.params["alg37_D"]) for f in flights}
    assert cells == {(w, d) for w in ("calm", "fan") for d in (0.15, 0.3, 0.6, 1.2)}
    for f in flights:
        assert 0.4 <= f.params["spawn_distance_m"] <= 0.9
        assert (f.mission.sim.wind == "") == (f.params["wind"] == "calm")
        assert f.mission.alg37.disturbance_bound == f.params["alg37_D"]
    again = make_flight(study, 5)                                    # seeded per scenario
    assert again.mission.sim.spawn == flights[5].mission.sim.spawn and again.seed == flights[5].seed


def test_random_design_and_set_overrides(tmp_path):
    text = TWO.replace('design = "grid"', 'design = "random"\nscenarios = 5').replace(
        "alg37_D = [0.3, 0.6]", "alg37_D = {min = 0.2, max = 0.8}\nrate_hz = [20.0, 50.0]\nwind = [\"\", "
        f"\"{ROOT / 'aircraft' / 'wind' / 'fan.toml'}\"]")
    study, _ = two(tmp_path, text)
    assert study.scenarios == 5
    f = [make_flight(study, i) for i in range(5)]
    assert all(0.2 <= x.params["alg37_D"] <= 0.8 for x in f) and len({x.params["alg37_D"] for x in f}) == 5
    assert {x.params["rate_hz"] for x in f} <= {20.0, 50.0}
    assert all(x.mission.sequence.form_up_s == 2.0 and x.mission.sequence.hover_s == 1.0 for x in f)
    assert all(x.params["cell"] == -1 for x in f)


NOWIND = f'"{MISSIONS / "paper_experiment_nowind.toml"}"'


@pytest.mark.parametrize("change, match", [
    (("seed = 3", "seed = 3\nbogus = 1"), r"unknown key 'bogus'; accepted: .*mission"),
    (("[vary]", "[vary]\nalg37_DD = 1"), r"\[vary\]: unknown key 'alg37_DD'; accepted: .*alg37_D"),
    (("alg37_D = [0.3, 0.6]", "alg37_D = []"), r"alg37_D = \[\]: an empty list"),
    (("alg37_D = [0.3, 0.6]", "alg37_D = {min = 0.6, max = 0.3}"), r"an empty range \(min 0.6 > max 0.3\)"),
    (("alg37_D = [0.3, 0.6]", "alg37_D = [0.3, -1]"), r"alg37_D = \[0.3, -1\]: value -1 is not accepted"),
    (("alg37_D = [0.3, 0.6]", "rate_hz = [50, 500]"), r"rate_hz = \[50, 500\]: value 500 is not accepted"),
    (("alg37_D = [0.3, 0.6]", "wind = []"), r"wind = \[\]: expected a wind table file"),
    (("alg37_D = [0.3, 0.6]", 'wind = ["", "no_such_wind.toml"]'), r"'no_such_wind.toml' is not a file"),
    ((NOWIND, '"no_such_mission.toml"'), r"mission = 'no_such_mission.toml': the base mission does not load: .*no such"),
    (("hover_s = 1.0", "hover_s = -1.0"), r"the base mission is refused: .*hover_s = -1.0: expected a finite"),
    (("[set.sequence]", "[set.law]\nrate_hz = 500\n[set.sequence]"), r"the base mission is refused: .*rate_hz"),
    (("[set.sequence]", "[set.sim]\naircraft = \"kinematic\"\n[set.sequence]"),
     r"scenario 0 of the study is refused: wind .*fan.toml' with aircraft 'kinematic': the kinematic stand-in"),
    (('design = "grid"', 'design = "grid"\nscenarios = 3'), r"the grid has 2 cells x 1 repeats = 2 scenarios"),
    (('design = "grid"', 'design = "lattice"'), r"design = 'lattice': accepted: 'grid', 'random'"),
    (("speed = 3.0", "speed = 0"), r"speed = 0: expected a simulator speed factor"),
    (('algorithms = ["proposed", "alg37"]', 'algorithms = ["proposed", "alg99"]'), r"alg99"),
    (('mode = "sitl"', 'mode = "hardware"'), r"mode = 'hardware'; accepted: 'numerical', 'sitl'"),
])
def test_bad_sitl_study_files_are_refused_with_a_message(tmp_path, change, match):
    text = TWO.replace(*change)
    if "kinematic" in change[1]:          # the kinematic stand-in refuses wind: a windy scenario is refused
        text = text.replace("alg37_D = [0.3, 0.6]", f"wind = \"{ROOT / 'aircraft' / 'wind' / 'fan.toml'}\"")
    assert text != TWO
    with pytest.raises(ConfigError, match=match):
        two(tmp_path, text)


def test_the_cli_refuses_a_bad_sitl_study_with_exit_code_2(tmp_path, capsys):
    path = write_study(tmp_path, TWO.replace("alg37_D = [0.3, 0.6]", "alg37_D = []"))
    assert main(["sweep", str(path), "--out", str(tmp_path / "run"), "--no-progress"]) == 2
    assert "alg37_D = []: an empty list" in capsys.readouterr().err


def test_the_sitl_report_of_a_run_folder(tmp_path, capsys):
    path = write_study(tmp_path, TWO)
    out = tmp_path / "run"
    study, raw = load_study(path)
    fly = FakeFly(fail=[None, RuntimeError("lost a vehicle")])
    run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=lambda s, c: run_flight(s, c, fly=fly))
    from etasmc_sitl.sweep.sitl import write_sitl_report

    report = write_sitl_report(out)
    text = report.read_text()
    assert "2 scenarios x 2 algorithms, 2 flights completed, 2 failed or incomplete" in text
    assert "RuntimeError: lost a vehicle" in text
    table = pd.read_csv(out / "report" / "summary.csv")
    assert list(table.columns[:2]) == ["alg37_D", "algorithm"] and len(table) == 4
    assert json.loads((out / "manifest.json").read_text())["mode"] == "sitl"
    assert Path(out / "study.toml").read_text().count('mode = "sitl"') == 1
