"""ULogs as flight records: hand-built logs (the project's ULog encoder, read back by pyulog) turned into
records with the frame swap, the frame offset, the time rule, the setpoint hold and the events checked by
hand; bad files named; `etasmc-sitl ulog` writes a run folder that `compare` reads."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl.cli import main
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog import ulog as ul
from etasmc_sitl.runlog.flight import read_records
from etasmc_sitl.shim.ulog import Field, Format, UlogEncoder

F32, F64, U8, U64, BOOL = "float", "double", "uint8_t", "uint64_t", "bool"
FORMATS = (
    Format("vehicle_local_position", (Field(U64, "timestamp"), Field(F32, "x"), Field(F32, "y"), Field(F32, "z"),
                                      Field(F32, "vx"), Field(F32, "vy"), Field(F32, "vz"), Field(BOOL, "xy_global"),
                                      Field(F64, "ref_lat"), Field(F64, "ref_lon"), Field(F32, "ref_alt"))),
    Format("vehicle_status", (Field(U64, "timestamp"), Field(U8, "nav_state"), Field(U8, "system_id"))),
    Format("trajectory_setpoint", (Field(U64, "timestamp"), Field(F32, "position", 3), Field(F32, "velocity", 3))),
)
REF = (47.397742, 8.545594, 488.0)


def write_log(path, *, sysid=2, origin=REF, offboard_at_us=2_000_000, end_us=5_000_000):
    """Local position at 10 Hz (north = t, east = 2 t, down = -1; velocity (1, 2, 0)), the status AUTO_LOITER
    (4) then OFFBOARD (14) from `offboard_at_us` to 4.5 s, then AUTO_LAND (18); setpoints at 5 Hz from
    2.0 s: (0.5, 0, 0) until 3.0 s, then (0, 0.25, -0.1)."""
    enc = UlogEncoder(FORMATS)
    out = [enc.begin(0)] + [enc.subscribe(f.name) for f in FORMATS]
    out.append(enc.data("vehicle_status", {"timestamp": 0, "nav_state": 4, "system_id": sysid}))
    if offboard_at_us is not None:
        out.append(enc.data("vehicle_status", {"timestamp": offboard_at_us, "nav_state": 14, "system_id": sysid}))
    out.append(enc.data("vehicle_status", {"timestamp": 4_500_000, "nav_state": 18, "system_id": sysid}))
    for t_us in range(0, end_us, 100_000):
        t = t_us * 1e-6
        out.append(enc.data("vehicle_local_position", {
            "timestamp": t_us, "x": t, "y": 2 * t, "z": -1.0, "vx": 1.0, "vy": 2.0, "vz": 0.0, "xy_global": True,
            "ref_lat": origin[0], "ref_lon": origin[1], "ref_alt": origin[2]}))
    for t_us in range(2_000_000, 4_400_000, 200_000):
        v = (0.5, 0.0, 0.0) if t_us < 3_000_000 else (0.0, 0.25, -0.1)
        out.append(enc.data("trajectory_setpoint", {"timestamp": t_us + 50_000, "position": (math.nan,) * 3,
                                                    "velocity": v}))
    path.write_bytes(b"".join(out))
    return path


def test_a_ulog_becomes_records_in_the_paper_frame(tmp_path):
    path = write_log(tmp_path / "proposed-sysid2.ulg")
    df = ul.ulog_records(path, follower=1, offset_ned_m=np.array((10.0, 20.0, 0.0)))
    # OFFBOARD from 2.0 s until 4.5 s: samples 2.0 .. 4.4 s, t_s = 0 at the first OFFBOARD
    np.testing.assert_allclose(df.vehicle_time_s, np.arange(20, 45) / 10.0, atol=1e-9)
    np.testing.assert_allclose(df.t_s, df.vehicle_time_s - 2.0, atol=1e-9)
    assert set(df.algorithm) == {"proposed"} and set(df.sysid) == {2} and set(df.follower) == {1}
    assert set(df.position_source) == {"ulog"}
    t = df.vehicle_time_s.to_numpy()
    # paper x = east + 20, y = north + 10, z = -down
    np.testing.assert_allclose(df.pos_x_m, 2 * t + 20.0, atol=1e-5)
    np.testing.assert_allclose(df.pos_y_m, t + 10.0, atol=1e-5)
    np.testing.assert_allclose(df.pos_z_m, 1.0, atol=1e-6)
    np.testing.assert_allclose(df[["vel_x_m_s", "vel_y_m_s", "vel_z_m_s"]].to_numpy()[0], (2.0, 1.0, 0.0), atol=1e-6)
    # the setpoint held since its last sample: 2.0 s has none yet (first at 2.05 s); NED (0.5, 0, 0) -> y 0.5
    assert np.isnan(df.cmd_x_m_s.iloc[0])
    at = df.set_index(df.vehicle_time_s.round(1))
    np.testing.assert_allclose(at.loc[2.1, ["cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s"]].to_numpy(float), (0.0, 0.5, 0.0), atol=1e-6)
    np.testing.assert_allclose(at.loc[3.1, ["cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s"]].to_numpy(float), (0.25, 0.0, 0.1), atol=1e-6)
    # events: the first setpoint (2.05 -> sample 2.1) and the change at 3.05 (-> 3.1); repeats are not events
    assert list(df.vehicle_time_s[df.event].round(1)) == [2.1, 3.1]
    assert df.xt_x_m.isna().all()        # no leader given


def test_offsets_from_the_local_origin_and_the_leader(tmp_path):
    # origin 111.2 m north of the reference (0.001 deg of latitude by PX4's projection)
    path = write_log(tmp_path / "a.ulg", origin=(REF[0] + 0.001, REF[1], REF[2] + 2.0))
    off = ul.frame_offset_ned(ul.local_origin(ul.read_ulog(path)), REF)
    np.testing.assert_allclose(off, (111.19, 0.0, -2.0), atol=0.01)
    df = ul.ulog_records(path, follower=1, offset_ned_m=off, algorithm="alg37",
                         leader=lambda t: (np.array((1.0, 2.0, 3.0)), np.zeros(3)), delta=np.array((0.5, 0.0, 0.0)))
    assert set(df.algorithm) == {"alg37"} and set(df.sysid) == {2}    # the sysid from vehicle_status
    np.testing.assert_allclose(df.xt_x_m, df.pos_x_m - 1.0 + 0.5)
    assert df.e_norm_m_s.isna().all()            # the trigger's error is the ground station's, not in the log


def write_changes_log(path, changes, *, extra_sampled=True):
    """`write_log`'s flight with this simulator's record of received setpoint changes: trajectory_setpoint
    instance 1, one sample per (t_us, velocity NED) of `changes`, and the info that says what instance 1 is."""
    enc = UlogEncoder(FORMATS)
    out = [enc.begin(0, {"trajectory_setpoint_1": "changes received"})] + [enc.subscribe(f.name) for f in FORMATS]
    out.append(enc.subscribe("trajectory_setpoint", 1))
    for t_us, nav in ((0, 4), (2_000_000, 14), (4_500_000, 18)):
        out.append(enc.data("vehicle_status", {"timestamp": t_us, "nav_state": nav, "system_id": 2}))
    for t_us in range(0, 5_000_000, 100_000):
        out.append(enc.data("vehicle_local_position", {"timestamp": t_us, "x": 0.0, "xy_global": True,
                                                       "ref_lat": REF[0], "ref_lon": REF[1], "ref_alt": REF[2]}))
    for t_us, v in changes:
        out.append(enc.data("trajectory_setpoint", {"timestamp": t_us, "position": (math.nan,) * 3, "velocity": v}, 1))
    if extra_sampled:            # PX4's 5 Hz sampling: it catches only every other change below
        out.append(enc.data("trajectory_setpoint", {"timestamp": 2_200_000, "position": (math.nan,) * 3,
                                                    "velocity": changes[0][1]}))
    path.write_bytes(b"".join(out))
    return path


# received changes: before OFFBOARD (1.0 s), three 20 ms apart (one tick of a 50 Hz law), one in OFFBOARD after
# 4.5 s (a landing's): OFFBOARD from 2.0 s to 4.5 s
CHANGES = [(1_000_000, (0.0, 0.0, 0.0)), (2_010_000, (0.5, 0.0, 0.0)), (2_030_000, (0.6, 0.0, 0.0)),
           (2_050_000, (0.7, 0.1, 0.0)), (3_000_000, (0.0, 0.25, -0.1)), (4_600_000, (0.0, 0.0, 0.5))]


def test_events_are_the_setpoint_changes_received_in_offboard(tmp_path):
    path = write_changes_log(tmp_path / "proposed-sysid2.ulg", CHANGES)
    events: list = []
    df = ul.ulog_records(path, follower=1, events=events)
    (ev,) = events
    # the four changes in OFFBOARD, each once, at its arrival; three of them between two position samples
    np.testing.assert_allclose(ev.vehicle_time_s, [2.01, 2.03, 2.05, 3.0])
    np.testing.assert_allclose(ev.t_s, ev.vehicle_time_s - 2.0)
    np.testing.assert_allclose(ev[["cmd_north_m_s", "cmd_east_m_s"]].to_numpy()[2], (0.7, 0.1), atol=1e-6)
    np.testing.assert_allclose(ev[["cmd_x_m_s", "cmd_y_m_s", "cmd_z_m_s"]].to_numpy()[3], (0.25, 0.0, 0.1), atol=1e-6)
    assert df.attrs["event_source"] == "received changes (trajectory_setpoint instance 1)"
    # the records: the setpoint held is the latest change; an event flag at the first sample after them
    at = df.set_index(df.vehicle_time_s.round(1))
    np.testing.assert_allclose(at.loc[2.1, ["cmd_y_m_s", "cmd_x_m_s"]].to_numpy(float), (0.7, 0.1), atol=1e-6)
    assert list(df.vehicle_time_s[df.event].round(1)) == [2.1, 3.0]
    # with the law's start and length known (--align): the changes in [t0, t0 + law_end]
    events = []
    ul.ulog_records(path, follower=1, t0_s=2.02, law_end_s=1.0, events=events)
    np.testing.assert_allclose(events[0].vehicle_time_s, [2.03, 2.05, 3.0])
    # --whole-flight: every change
    events = []
    ul.ulog_records(path, follower=1, whole_flight=True, events=events)
    assert len(events[0]) == len(CHANGES)


def test_a_px4_log_gives_the_changes_its_sampling_caught(tmp_path):
    """Without the record of received changes (PX4's own logs) the 5 Hz sampled setpoint's value changes are the
    events: a lower bound, said in the records' attrs."""
    path = write_log(tmp_path / "px4.ulg")
    events: list = []
    df = ul.ulog_records(path, follower=1, events=events)
    assert len(events[0]) == 2 and "lower bound" in df.attrs["event_source"]


def test_the_ulog_command_counts_received_changes_in_its_summary_and_events(tmp_path, capsys):
    path = write_changes_log(tmp_path / "proposed-sysid2.ulg", CHANGES)
    out = tmp_path / "ingested"
    assert main(["ulog", str(path), "--out", str(out)]) == 0
    assert "4 events (received changes" in capsys.readouterr().out
    summary = pd.read_csv(out / "summary.csv")
    assert summary.events.tolist() == [4]
    assert summary.min_inter_event_s.iloc[0] == pytest.approx(0.02) and \
        summary.max_inter_event_s.iloc[0] == pytest.approx(0.95)
    ev = pd.read_csv(out / "events.csv")
    assert list(ev.columns) == list(dictionary.columns(dictionary.EVENTS)) and len(ev) == 4
    sources = json.loads((out / "sources.json").read_text())
    assert sources[0]["events"] == 4 and sources[0]["event_source"].startswith("received changes")


def test_time_zero_given_and_whole_flight(tmp_path):
    path = write_log(tmp_path / "x-sysid7.ulg")
    df = ul.ulog_records(path, follower=3, t0_s=2.5, whole_flight=True)
    assert len(df) == 50 and df.t_s.iloc[0] == pytest.approx(-2.5)
    never = write_log(tmp_path / "never.ulg", offboard_at_us=None)
    with pytest.raises(ConfigError, match=r"never\.ulg: the vehicle never was in OFFBOARD .*--whole-flight"):
        ul.ulog_records(never, follower=1)


@pytest.mark.parametrize("content, match", [
    (None, r"gone\.ulg: no such ULog file"),
    (b"not a ulog at all, just text" * 10, r"bad\.ulg: not a readable PX4 ULog"),
])
def test_bad_files_are_named(tmp_path, content, match):
    name = "gone.ulg" if content is None else "bad.ulg"
    if content is not None:
        (tmp_path / name).write_bytes(content)
    with pytest.raises(ConfigError, match=match):
        ul.ulog_records(tmp_path / name, follower=1)


def test_the_ulog_command_writes_a_run_folder_compare_reads(tmp_path, capsys):
    logs = []
    for alg in ("proposed", "alg37"):
        for sid in (1, 2):
            logs.append(str(write_log(tmp_path / f"{alg}-sysid{sid}.ulg", sysid=sid)))
    out = tmp_path / "ingested"
    assert main(["ulog", *logs, "--out", str(out), "--sysids", "2,1"]) == 0
    rec = read_records(out)
    assert sorted(set(zip(rec.algorithm, rec.sysid, rec.follower))) == [
        ("alg37", 1, 2), ("alg37", 2, 1), ("proposed", 1, 2), ("proposed", 2, 1)]
    summary = pd.read_csv(out / "summary.csv")
    assert set(summary.position_source) == {"ulog"}
    assert (summary.events == 2).all()
    assert main(["compare", str(out), "--no-figures"]) == 0
    # bad input: exit 2 naming the file
    (tmp_path / "junk.ulg").write_bytes(b"\x00" * 64)
    capsys.readouterr()
    assert main(["ulog", str(tmp_path / "junk.ulg"), "--out", str(tmp_path / "o2")]) == 2
    assert "junk.ulg: not a readable PX4 ULog" in capsys.readouterr().err
