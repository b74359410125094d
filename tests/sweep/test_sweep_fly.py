"""One SITL task, with a stand-in for fly_all: a failed flight is a row with its reason, not a crashed sweep; a
follower without a record is not completed; a simulator that cannot bind is retried on a new block; a resumed
sweep flies only the missing scenarios, --retry-failed only the failed ones."""

import pytest
from sweep_helpers import FAN_TWO, TWO, FakeFly, write_study

from etasmc_sitl.errors import ConfigError, LinkError
from etasmc_sitl.runlog.sweep import SITL_ROW_COLUMNS, read_rows
from etasmc_sitl.sweep.runner import run_sweep
from etasmc_sitl.sweep.study import load_study


def test_rows_of_a_completed_scenario(two_flights, tmp_path):
    study, _ = two_flights
    fly = FakeFly()
    rows = study.run(study.plan()[1], tmp_path / "run", fly=fly)
    assert list(rows.columns) == list(SITL_ROW_COLUMNS) and len(rows) == 2 * 3
    assert rows["completed"].all() and set(rows["reason"]) == {"completed"} and (rows["attempts"] == 1).all()
    assert rows["algorithm"].tolist() == ["proposed"] * 3 + ["alg37"] * 3
    assert rows["events"].tolist() == [11, 12, 13] * 2 and (rows["flight_wall_s"] == 2.0).all()
    assert (rows["flight_dir"] == "flights/s00001").all() and (rows["alg37_D"] == 0.6).all()
    assert fly.calls[0][0] == "two-s00001" and (tmp_path / "run" / "flights" / "s00001" / "mission.toml").is_file()


def test_a_study_flies_lockstep_unless_its_clock_says_realtime(tmp_path):
    """fly_all's default clock (lockstep) for every flight, or `clock = "realtime"` (fly --realtime) at its speed;
    "max" is lockstep's only."""
    lockstep, _ = load_study(write_study(tmp_path, TWO, "two.toml"))
    fly = FakeFly()
    lockstep.run(lockstep.plan()[0], tmp_path / "a", fly=fly)
    assert fly.clocks == [(float("inf"), {})]
    realtime, _ = load_study(write_study(tmp_path, TWO.replace('speed = "max"', 'speed = 2.0\nclock = "realtime"'),
                                         "rt.toml"))
    fly = FakeFly()
    realtime.run(realtime.plan()[0], tmp_path / "b", fly=fly)
    assert fly.clocks == [(2.0, {"lockstep": False})]
    with pytest.raises(ConfigError, match='speed = "max" with clock = "realtime"'):
        load_study(write_study(tmp_path, TWO.replace('speed = "max"', 'speed = "max"\nclock = "realtime"'), "x.toml"))


def test_a_sitl_chunk_needs_its_run_folder(two_flights):
    study, _ = two_flights
    with pytest.raises(ConfigError, match="a SITL chunk needs its run folder"):
        study.run(study.plan()[0])


def test_a_failed_flight_is_a_row_with_its_reason_not_a_crashed_sweep(two_flights, tmp_path):
    study, raw = two_flights
    out = tmp_path / "run"
    fly = FakeFly(fail=[RuntimeError("the simulator caught fire")])
    o = run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=fly.task())
    assert o.complete
    rows = read_rows(out)
    first, second = rows[rows["scenario"] == 0], rows[rows["scenario"] == 1]
    assert len(first) == 6 and not first["completed"].any()
    assert set(first["reason"]) == {"RuntimeError: the simulator caught fire"}
    assert first["events"].isna().all() and (first["attempts"] == 1).all()
    assert second["completed"].all()


def test_a_follower_without_a_record_in_a_completed_flight_is_not_completed(two_flights, tmp_path):
    study, _ = two_flights

    def fly(*args, **kw):
        result = FakeFly()(*args, **kw)
        result.summary = result.summary[~((result.summary["algorithm"] == "alg37") & (result.summary["follower"] < 3))]
        return result

    rows = study.run(study.plan()[0], tmp_path / "run", fly=fly)
    held = rows[(rows["algorithm"] == "alg37") & (rows["follower"] < 3)]
    assert not held["completed"].any() and held["events"].isna().all()
    assert held["reason"].str.contains("recorded no law tick").all()
    assert rows.drop(held.index)["completed"].all()


def test_a_simulator_that_cannot_bind_is_retried_on_a_new_block(two_flights, tmp_path):
    study, _ = two_flights
    chunk = study.plan()[0]
    fly = FakeFly(fail=[LinkError("UDP ports 30000..30002 (+40, +10) are not all free"), None])
    rows = study.run(chunk, tmp_path / "run", fly=fly)
    assert rows["completed"].all() and (rows["attempts"] == 2).all() and len(fly.calls) == 2
    # each attempt on a reserved block; the failed attempt's folder was replaced
    assert all(isinstance(c[1], int) for c in fly.calls)
    # out of attempts: a row, not an exception
    fly = FakeFly(fail=[LinkError("UDP ports 1..3 (+40, +10) are not all free")] * 3)
    rows = study.run(chunk, tmp_path / "run", fly=fly)
    assert not rows["completed"].any() and (rows["attempts"] == 3).all() and "not all free" in rows["reason"][0]


def test_a_resumed_sitl_sweep_flies_only_the_missing_scenarios(tmp_path):
    study, raw = load_study(write_study(tmp_path, TWO.replace("alg37_D = [0.3, 0.6]", "alg37_D = [0.15, 0.3, 0.6]")))
    out = tmp_path / "run"
    fly = FakeFly()
    o1 = run_sweep(study, raw, out, in_process=True, max_chunks=1, progress=False, chunk_fn=fly.task())
    assert o1.computed == ["s00000"] and o1.remaining == ["s00001", "s00002"] and len(fly.calls) == 1
    part0 = (out / "rows" / "part-s00000.parquet").stat().st_mtime_ns
    o2 = run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=fly.task())
    assert o2.computed == ["s00001", "s00002"] and o2.skipped == ["s00000"]
    assert [c[2] for c in fly.calls] == [0.15, 0.3, 0.6]
    assert (out / "rows" / "part-s00000.parquet").stat().st_mtime_ns == part0
    rows = read_rows(out)
    assert len(rows) == 3 * 2 * 3 and rows["completed"].all()
    # the folder of another study is refused
    other, other_raw = load_study(write_study(tmp_path, TWO.replace("seed = 3", "seed = 4"), "other.toml"))
    with pytest.raises(ConfigError, match="holds a different study"):
        run_sweep(other, other_raw, out, in_process=True, progress=False)


def test_retry_failed_flies_only_the_failed_scenarios_again(two_flights, tiny_study, tmp_path):
    study, raw = two_flights
    out = tmp_path / "run"
    fly = FakeFly(fail=[RuntimeError("lost a vehicle")])
    run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=fly.task())
    assert not read_rows(out).query("scenario == 0")["completed"].any()
    plain = run_sweep(study, raw, out, in_process=True, progress=False, chunk_fn=fly.task())
    assert plain.computed == []                                     # a failed scenario is finished: not re-flown
    again = run_sweep(study, raw, out, in_process=True, progress=False, retry_failed=True, chunk_fn=fly.task())
    assert again.computed == ["s00000"] and again.skipped == ["s00001"] and read_rows(out)["completed"].all()
    numerical, numerical_raw = tiny_study
    with pytest.raises(ConfigError, match="--retry-failed is for SITL studies"):
        run_sweep(numerical, numerical_raw, tmp_path / "num", in_process=True, progress=False, retry_failed=True)
    assert not (tmp_path / "num").exists()


def test_independent_flights_fly_every_algorithm_on_its_own(tmp_path):
    """With independent_flights, a failed first flight leaves the second flown (one fly_all and one folder per
    algorithm), and each flies the scaled fan table written into its own folder."""
    study, _ = load_study(write_study(tmp_path, FAN_TWO))
    fly = FakeFly(fail=[RuntimeError("SafetyStop: divergence"), None])
    seen = []

    def spy(mission, algorithms, out, **kw):
        seen.append((algorithms, out, mission.sim.wind))
        return fly(mission, algorithms, out, **kw)

    rows = study.run(study.plan()[1], tmp_path / "run", fly=spy)
    run = tmp_path / "run" / "flights" / "s00001"
    assert [(a, o) for a, o, _ in seen] == [(["proposed"], run / "proposed"), (["alg37"], run / "alg37")]
    assert [w for *_, w in seen] == [str((run / a / "fan_3ms_1m.toml").resolve()) for a in ("proposed", "alg37")]
    assert list(rows.columns) == list(SITL_ROW_COLUMNS)
    assert rows["algorithm"].tolist() == ["proposed"] * 3 + ["alg37"] * 3
    first, second = rows[rows["algorithm"] == "proposed"], rows[rows["algorithm"] == "alg37"]
    assert not first["completed"].any() and set(first["reason"]) == {"RuntimeError: SafetyStop: divergence"}
    assert second["completed"].all() and second["events"].tolist() == [11, 12, 13]
    assert (first["flight_dir"] == "flights/s00001/proposed").all()
    assert (second["flight_dir"] == "flights/s00001/alg37").all()
