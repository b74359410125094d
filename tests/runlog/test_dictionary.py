"""The data dictionary: the naming rule holds for every column, docs/records.md is what it generates, the
writers refuse unknown columns and attach units to parquet files, and run folders written with the old
names still read (records, time series, events, truth; `compare` end to end)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest

from etasmc_sitl.errors import RecordError
from etasmc_sitl.runlog import dictionary as dd
from etasmc_sitl.runlog.flight import (FlightRecorder, add_followers_to_truth, read_events, read_records,
                                      read_truth)
from etasmc_sitl.runlog.records import RunRecord, read_timeseries, write_timeseries

ROOT = Path(__file__).resolve().parents[2]
OLD = {new: old for old, new in dd.RENAMED.items()}


def test_docs_records_md_is_generated_from_the_dictionary():
    doc = ROOT / "docs" / "records.md"
    assert doc.read_text() == dd.markdown(), \
        "docs/records.md is out of date: run `python -m etasmc_sitl.runlog.dictionary` from the checkout"
    assert dd.main(["--check", "--out", str(doc)]) == 0


@pytest.mark.parametrize("name", sorted(dd.COLUMNS))
def test_every_column_follows_the_naming_rule(name):
    c = dd.COLUMNS[name]
    if c.parameter:                  # named as where it is set (a scenario key, a PX4 parameter)
        assert c.description and not c.frame
        return
    if c.unit == dd.NO_UNIT:
        assert not any(name.endswith(s) for s in ("_m", "_s", "_n")), f"{name}: a unit suffix without a unit"
    else:
        assert name.endswith(dd.UNIT_SUFFIX[c.unit]), f"{name}: unit {c.unit} is {dd.UNIT_SUFFIX[c.unit]!r}"
    if c.frame:
        stem = name[: -len(dd.UNIT_SUFFIX[c.unit])]
        assert stem.rsplit("_", 1)[1] in dd.AXES[c.frame], f"{name}: a {c.frame}-frame component"
    assert c.description


def test_every_file_column_and_every_new_name_is_defined():
    for f in dd.FILES.values():
        assert len(set(f.columns)) == len(f.columns), f.name
        assert set(f.columns) <= set(dd.COLUMNS), f.name
    assert set(dd.RENAMED.values()) <= set(dd.COLUMNS)
    assert not set(dd.RENAMED) & set(dd.COLUMNS), "an old name is also a new one"
    # a row about a vehicle names both its system id and its follower
    for name in (dd.RECORDS, dd.ULOG_RECORDS, dd.EVENTS, dd.SUMMARY, dd.TRUTH):
        assert {"sysid", "follower"} <= set(dd.columns(name)), name


def test_the_gates_parameter_columns_are_the_parameters_it_reads():
    from etasmc_sitl.fleet import preflight

    assert set(c.name for c in preflight.PARAM_CHECKS) <= set(dd.columns(dd.PREFLIGHT))
    assert preflight.TABLE_COLUMNS == dd.columns(dd.PREFLIGHT)


def test_gains_carry_the_units_of_the_law():
    # rho = K0 + K1 |xt| + K2 |xt|^2 + tau: m/s, 1/s, 1/(m s)
    assert [dd.COLUMNS[n].unit for n in ("K0_m_s", "K1_1_s", "K2_1_m_s", "rho_m_s")] == \
        ["m/s", "1/s", "1/(m s)", "m/s"]


def test_a_writer_refuses_an_unknown_column(tmp_path):
    with pytest.raises(RecordError, match=r"records.parquet: column\(s\) 'x' are not in the data dictionary"):
        dd.check(dd.RECORDS, ["t_s", "x"])
    rec = FlightRecorder(tmp_path)
    with pytest.raises(RecordError, match="'rho' are not in the data dictionary"):
        rec.tick({"algorithm": "proposed", "follower": 1, "t_s": 0.0, "rho": 0.1})
    with pytest.raises(RecordError, match="events.csv: column"):
        rec.event({"algorithm": "proposed", "follower": 1, "sysid": 1, "t_s": 0.0, "vehicle_time_s": 0.0,
                   "cmd_vx": 0.0, "cmd_y_m_s": 0.0, "cmd_z_m_s": 0.0, "cmd_north_m_s": 0.0, "cmd_east_m_s": 0.0,
                   "cmd_down_m_s": 0.0})
    rec.close()
    with pytest.raises(RecordError, match="not a run-folder file"):
        dd.columns("nonsense.csv")


def _record(T=4, N=2) -> RunRecord:
    z3, z2 = np.zeros((T, N, 3)), np.zeros((T, N))
    t = np.arange(T) * 0.1
    return RunRecord("proposed", 0.1, t, np.zeros((T, 3)), np.zeros((T, 3)), np.ones((T, 3)), z3 + 0.5, z3, z2,
                     z3, z3, z2, z3, z3, z3, np.ones((T, N), bool), z2, z2 + 0.35, np.ones((T, N), bool))


def test_parquet_files_carry_units_and_descriptions(tmp_path):
    path = tmp_path / "timeseries.parquet"
    write_timeseries(path, [_record()], np.zeros((2, 3)))
    schema = pq.read_schema(path)
    assert schema.names == list(dd.columns(dd.TIMESERIES))
    for f in schema:
        assert f.metadata[b"unit"].decode() == dd.COLUMNS[f.name].unit
        assert f.metadata[b"description"]
    assert schema.field("K2_1_m_s").metadata[b"unit"] == b"1/(m s)"
    assert schema.field("xt_x_m").metadata[b"frame"] == b"paper"
    with FlightRecorder(tmp_path / "run") as rec:
        rec.tick({"algorithm": "proposed", "follower": 1, "sysid": 1, "t_s": 0.0, "pos_x_m": 1.0, "rho_m_s": 0.2})
    part = next((tmp_path / "run" / "records.parquet").glob("part-*.parquet"))
    assert pq.read_schema(part).field("rho_m_s").metadata[b"unit"] == b"m/s"


def test_an_old_time_series_reads_under_the_new_names(tmp_path):
    path = tmp_path / "timeseries.parquet"
    write_timeseries(path, [_record()], np.zeros((2, 3)))
    table = pq.read_table(path)
    pq.write_table(table.rename_columns([OLD.get(n, n) for n in table.column_names]), path)
    assert "xt_x" in pq.read_schema(path).names
    whole = read_timeseries(path)
    assert list(whole.columns) == list(dd.columns(dd.TIMESERIES))
    some = read_timeseries(path, ["algorithm", "xt_x_m", "K0_m_s"])
    assert list(some.columns) == ["algorithm", "xt_x_m", "K0_m_s"]
    np.testing.assert_allclose(some["xt_x_m"], 0.5)


def test_old_events_and_truth_read_under_the_new_names(tmp_path):
    pd.DataFrame({"algorithm": ["proposed"], "follower": [1], "sysid": [1], "t_s": [0.0], "vehicle_time_s": [3.0],
                  "cmd_vx": [0.1], "cmd_vy": [0.2], "cmd_vz": [0.3], "cmd_north_m_s": [0.2], "cmd_east_m_s": [0.1],
                  "cmd_down_m_s": [-0.3]}).to_csv(tmp_path / "events.csv", index=False)
    ev = read_events(tmp_path)
    assert list(ev.columns) == list(dd.columns(dd.EVENTS))
    old_truth = ["vehicle_time_s", "instance", "sysid", "north_m", "east_m", "down_m", "vn_m_s", "ve_m_s", "vd_m_s",
                 "wind_n_m_s", "wind_e_m_s", "wind_d_m_s", "force_n_n", "force_e_n", "force_d_n", "mode"]
    path = tmp_path / "truth-proposed.csv"
    rows = [[0.05 * k, j, j + 1, *np.arange(12.0), "OFFBOARD"] for k in range(2) for j in range(2)]
    pd.DataFrame(rows, columns=old_truth).to_csv(path, index=False)
    add_followers_to_truth(path, {1: 2, 2: 1})         # follower 1 flies sysid 2
    truth = read_truth(path)
    assert list(truth.columns) == list(dd.columns(dd.TRUTH))
    assert list(truth["follower"]) == [2, 1, 2, 1]
    np.testing.assert_allclose(truth["wind_force_down_n"], 11.0)


def _flight(alg: str, scale: float, n: int = 300, dt: float = 0.05) -> pd.DataFrame:
    """Synthetic records of three followers under the new names (every column fly writes)."""
    t = np.arange(n) * dt
    rows = []
    for f in (1, 2, 3):
        xt = scale * np.exp(-t / 3.0)[:, None] * np.array([0.5, -0.5, 0.02]) * f
        frame = {"algorithm": alg, "follower": f, "sysid": f, "t_s": t, "vehicle_time_s": t + 12.0,
                 "position_source": "px4", "event": np.arange(n) % (4 + f) == 0, "rho_m_s": 0.5 + 0 * t,
                 "K0_m_s": 1 + 0.01 * t, "K1_1_s": 0.1 + 0 * t, "K2_1_m_s": 0.1 + 0 * t, "e_norm_m_s": 0.04 + 0 * t,
                 "threshold_m_s": 0.05 + 0 * t, "saturated": False, "stale_neighbours": 0, "ground_latency_wall_s": 0.001,
                 "broadcast": f != 2}
        for k, c in enumerate("xyz"):
            for stem, unit, v in (("pos", "m", xt[:, k] + f), ("xt", "m", xt[:, k]), ("S", "m", xt[:, k]),
                                  ("leader_pos", "m", 0 * t), ("vel", "m_s", 0.1 + 0 * t),
                                  ("leader_vel", "m_s", 0 * t), ("cmd", "m_s", 0.05 * np.cos(t)),
                                  ("dh", "m_s", 0.01 * t), ("q", "m_s", 0 * t), ("ideal", "m_s", 0 * t),
                                  ("applied", "m_s", 0 * t)):
                frame[f"{stem}_{c}_{unit}"] = v
        rows.append(pd.DataFrame(frame))
    return pd.concat(rows, ignore_index=True)


def test_compare_reads_a_run_folder_written_with_the_old_names(tmp_path):
    """A flight run folder as `fly` wrote it before the rename (records, events, summary and truth with the
    old names): `compare` reads it and writes its report and figures."""
    from analysis import compare

    run = tmp_path / "old"
    (run / "records.parquet").mkdir(parents=True)
    new = pd.concat([_flight("proposed", 1.0), _flight("alg37", 1.5)], ignore_index=True)
    assert set(new.columns) == set(dd.columns(dd.RECORDS))
    new = new.drop(columns="threshold_m_s")          # the flights of then did not record the trigger's threshold
    new.rename(columns=OLD).to_parquet(run / "records.parquet" / "part-00000.parquet")
    assert {"x", "vx", "xt_x", "leader_vx", "K0", "K2", "rho", "e_norm"} <= set(OLD.get(c, c) for c in new.columns)
    (run / "mission.toml").write_text('name = "old"\nfan_zone = [[-1.0, 1.0], [-2.5, 3.0]]\n'
                                      '[proposed]\ntau = 0.05\n')
    records = read_records(run)
    want = new.sort_values(["algorithm", "follower", "t_s"], kind="stable").reset_index(drop=True)
    pd.testing.assert_frame_equal(records[list(want.columns)], want)
    summary = compare.load_run(run)[1]
    assert list(summary.columns) == list(dd.columns(dd.SUMMARY))
    report = compare.write_report([run], tmp_path / "report")
    assert "proposed" in report.read_text()
    cmp = pd.read_csv(tmp_path / "report" / "comparison.csv")
    assert len(cmp) == 6 and cmp["mean_consensus_error_m"].gt(0).all()
