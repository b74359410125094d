"""Flight records: flushed as complete parquet parts, readable after an interruption, written once."""

from __future__ import annotations

import time

import pandas as pd
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.flight import SUMMARY_COLUMNS, FlightRecorder, flight_summary, read_records


def _row(alg, f, t, event, err):
    return {"algorithm": alg, "follower": f, "t_s": t, "pos_x_m": 0.0, "pos_y_m": 0.0, "xt_x_m": err, "xt_y_m": 0.0,
            "xt_z_m": 0.0,
            "event": event}


def test_parts_are_readable_before_close(tmp_path):
    rec = FlightRecorder(tmp_path, flush_every=10)
    for k in range(25):
        rec.tick(_row("proposed", 1, 0.02 * k, k % 5 == 0, 0.1))
    # two parts handed to the writer thread, five rows still in memory: the written parts read back whole
    deadline = time.monotonic() + 10
    while len(list((tmp_path / "records.parquet").glob("part-*.parquet"))) < 2:
        assert time.monotonic() < deadline, "the writer thread wrote no part within 10 s"
        time.sleep(0.01)
    assert not list((tmp_path / "records.parquet").glob(".part-*"))     # no half-written part is visible
    df = read_records(tmp_path)
    assert len(df) == 20 and df["t_s"].is_monotonic_increasing
    rec.close()
    assert len(read_records(tmp_path)) == 25


def test_a_failed_write_is_reported(tmp_path):
    rec = FlightRecorder(tmp_path, flush_every=2)
    rec.tick({"algorithm": "proposed", "follower": 1, "t_s": 0.0})
    rec.tick({"algorithm": "proposed", "follower": 1, "t_s": object()})     # not a parquet type
    with pytest.raises((TypeError, ValueError)):     # pyarrow's ArrowTypeError / ArrowInvalid
        rec.flush()
    rec._error = None
    rec.close()


def test_events_csv_is_flushed_per_line(tmp_path):
    rec = FlightRecorder(tmp_path)
    rec.event({"algorithm": "alg37", "follower": 2, "sysid": 2, "t_s": 1.0, "vehicle_time_s": 5.0, "cmd_x_m_s": 0.1,
               "cmd_y_m_s": 0.2, "cmd_z_m_s": 0.0, "cmd_north_m_s": 0.2, "cmd_east_m_s": 0.1, "cmd_down_m_s": -0.0})
    assert len(pd.read_csv(tmp_path / "events.csv")) == 1      # before close
    rec.close()


def test_a_run_folder_is_written_once(tmp_path):
    with FlightRecorder(tmp_path) as rec:
        rec.tick(_row("proposed", 1, 0.0, True, 0.1))
    with pytest.raises(ConfigError, match="already holds flight records"):
        FlightRecorder(tmp_path)


def test_summary_by_hand(tmp_path):
    with FlightRecorder(tmp_path) as rec:
        for k, (ev, err) in enumerate([(True, 0.2), (False, 0.4), (True, 0.0), (False, 0.2), (True, 0.2)]):
            rec.tick(_row("alg37", 1, 0.5 * k, ev, err))
    s = flight_summary(read_records(tmp_path), {("alg37", 1): 42}, [[-1, 1], [-1, 1]])
    assert list(s.columns) == SUMMARY_COLUMNS
    r = s.iloc[0]
    assert (r.events, r.setpoint_messages) == (3, 42)
    assert r.max_inter_event_s == pytest.approx(1.0) and r.min_inter_event_s == pytest.approx(1.0)
    assert r.mean_consensus_error_m == pytest.approx(0.2) and r.max_consensus_error_m == pytest.approx(0.4)
    assert r.fan_zone_mean_error_m == pytest.approx(0.2)       # every sample at (0, 0) is inside the zone
