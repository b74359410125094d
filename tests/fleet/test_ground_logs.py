"""The ground station's logs end to end: `etasmc-sitl fly` (a subprocess, stderr a pipe) on the simulator,
three kinematic vehicles, one short flight. Its ground tlog is read with pymavlink; outcome.json says, for
every vehicle, where its ULog went or why it did not; the progress display wrote lines, no carriage return;
the downloaded ULogs, ingested by `etasmc-sitl ulog`, put every vehicle where the ground station's own
records have it, at the same vehicle times."""

from __future__ import annotations

import collections
import importlib.util
import json
import subprocess
import sys

import numpy as np
import pytest
from pymavlink import mavutil

from fly_helpers import REPO, edited_mission
from etasmc_sitl.cli import main
from etasmc_sitl.runlog.flight import read_records

GCS_SYSID = 245
SIM_SERVES_LOGS = importlib.util.find_spec("etasmc_sitl.shim.log_handler") is not None


def _quick(d: dict) -> None:
    d["sim"]["aircraft"] = "kinematic"
    d["sim"]["wind"] = ""
    d["sequence"].update(form_up_s=2.0, hover_s=1.0)


@pytest.fixture(scope="module")
def flown(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("groundlogs")
    mission = edited_mission(tmp, _quick)
    out = tmp / "run"
    proc = subprocess.run([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(mission), "--algorithm", "proposed",
                           "--speed", "3", "--out", str(out), "--logs-timeout", "60", "--vehicle-tlogs"], cwd=REPO,
                          capture_output=True, text=True, timeout=200)
    return out, proc


@pytest.mark.timeout(240)
def test_the_ground_tlog_holds_every_vehicles_telemetry(flown):
    out, proc = flown
    assert proc.returncode == 0, proc.stderr[-3000:]
    (o,) = json.loads((out / "outcome.json").read_text())
    assert o["tlog"]["path"] == "ground-proposed.tlog" and o["tlog"]["packets"] > 0
    conn = mavutil.mavlink_connection(str(out / "ground-proposed.tlog"), dialect="common")
    seen = collections.Counter()
    stamps = []
    try:
        while (msg := conn.recv_match()) is not None:
            assert msg.get_type() != "BAD_DATA"
            seen[(msg.get_srcSystem(), msg.get_type())] += 1
            stamps.append(msg._timestamp)
    finally:
        conn.close()
    for sysid in (1, 2, 3):
        assert seen[(sysid, "HEARTBEAT")] >= 3, sorted(seen.items())
        assert seen[(sysid, "ODOMETRY")] >= 50, sorted(seen.items())
    assert seen[(GCS_SYSID, "HEARTBEAT")] >= 1          # MAVSDK's own (untargeted) messages are in it too
    assert sum(seen.values()) == o["tlog"]["packets"]
    # reception times: UNIX epoch seconds, in order, spanning the flight
    assert np.all(np.diff(stamps) >= 0) and stamps[-1] - stamps[0] > 5.0 and stamps[0] > 1.6e9


@pytest.mark.timeout(240)
def test_every_vehicle_has_a_log_or_a_reason_and_the_progress_has_no_carriage_return(flown):
    out, proc = flown
    (o,) = json.loads((out / "outcome.json").read_text())
    assert o["completed"], o["reason"]
    assert sorted(o["logs"]) == ["1", "2", "3"]
    for f, lg in o["logs"].items():
        assert lg["sysid"] == int(f)
        assert (lg["path"] is not None and (out / lg["path"]).is_file()) or lg["reason"], lg
    assert "\r" not in proc.stderr
    assert "proposed:   0.0/" in proc.stderr or "proposed: " in proc.stderr


@pytest.mark.timeout(240)
@pytest.mark.skipif(not SIM_SERVES_LOGS, reason="the simulator does not serve MAVLink's log protocol yet")
def test_the_downloaded_ulogs_agree_with_the_ground_records(flown, tmp_path):
    out, proc = flown
    (o,) = json.loads((out / "outcome.json").read_text())
    for f, lg in o["logs"].items():
        assert lg["path"] == f"logs/proposed-sysid{f}.ulg", lg
        assert lg["bytes"] == (out / lg["path"]).stat().st_size > 0
    ingested = tmp_path / "ulog"
    logs = [str(out / lg["path"]) for lg in o["logs"].values()]
    assert main(["ulog", *logs, "--align", str(out), "--out", str(ingested)]) == 0
    mine, theirs = read_records(out), read_records(ingested)
    assert set(theirs.position_source) == {"ulog"}
    for (alg, f), g in mine.groupby(["algorithm", "follower"]):
        u = theirs[(theirs.algorithm == alg) & (theirs.follower == f)]
        assert set(u.sysid) == set(g.sysid)
        # the same time base: t_s - vehicle_time_s equal (the law's start)
        assert (u.vehicle_time_s - u.t_s).iloc[0] == pytest.approx((g.vehicle_time_s - g.t_s).iloc[0], abs=1e-6)
        inside = g[(g.vehicle_time_s > u.vehicle_time_s.min()) & (g.vehicle_time_s < u.vehicle_time_s.max())]
        assert len(inside) > 0.8 * len(g)
        for axis in "xyz":
            col = f"pos_{axis}_m"
            at = np.interp(inside.vehicle_time_s, u.vehicle_time_s, u[col])
            gap = np.abs(at - inside[col])
            assert np.percentile(gap, 95) < 0.05, f"follower {f} {axis}: 95th percentile {np.percentile(gap, 95):.3f} m"
    assert main(["compare", str(out), str(ingested), "--no-figures", "--out", str(tmp_path / "cmp")]) == 0


# ------------------------------------------------------------------ events: the vehicles' logs against the ground's
@pytest.fixture(scope="module")
def flown_in_lockstep(tmp_path_factory):
    """The same short flight in lockstep (--speed max): every setpoint the law sends reaches its vehicle before the
    vehicles' clock moves on (docs/sim.md "Lockstep"), on a loopback link without impairment."""
    tmp = tmp_path_factory.mktemp("lockstep-logs")
    mission = edited_mission(tmp, _quick)
    out = tmp / "run"
    proc = subprocess.run([sys.executable, "-m", "etasmc_sitl.cli", "fly", str(mission), "--algorithm", "proposed",
                           "--speed", "max", "--out", str(out), "--logs-timeout", "60", "--no-progress"], cwd=REPO,
                          capture_output=True, text=True, timeout=200)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return out


@pytest.mark.timeout(240)
@pytest.mark.skipif(not SIM_SERVES_LOGS, reason="the simulator does not serve MAVLink's log protocol yet")
def test_the_ulogs_count_the_events_the_ground_station_counted(flown_in_lockstep, tmp_path):
    """`etasmc-sitl ulog` counts the setpoint changes each vehicle received (its log holds each one at its arrival):
    on an unimpaired loopback link in lockstep that is exactly the ground station's event count, each event
    arriving at the vehicle time of the tick that sent it or within the vehicle's next 10 ms update (the vehicle
    may be one update ahead of the sample its tick read), with its value (float32 on the wire)."""
    from etasmc_sitl.runlog.flight import read_events, read_summary

    out = flown_in_lockstep
    (o,) = json.loads((out / "outcome.json").read_text())
    logs = [str(out / lg["path"]) for lg in o["logs"].values()]
    for args, name in ((["--align", str(out)], "aligned"), ([], "offboard")):
        ingested = tmp_path / name
        assert main(["ulog", *logs, *args, "--out", str(ingested)]) == 0
        ground, vehicles = read_summary(out).set_index("follower"), read_summary(ingested).set_index("follower")
        assert (ground.events > 20).all(), ground.events
        # aligned: the law's phase; not aligned: every change in OFFBOARD (the outdoor mission lands with PX4's
        # Land, so no setpoint of its own follows the law's): the same count either way
        assert vehicles.events.to_dict() == ground.events.to_dict(), name
    sent, received = read_events(out), read_events(tmp_path / "aligned")
    for f in (1, 2, 3):
        s, r = sent[sent.follower == f], received[received.follower == f]
        late = r.vehicle_time_s.to_numpy() - s.vehicle_time_s.to_numpy()
        assert (late > -1e-6).all() and (late < 0.01 + 1e-6).all(), late
        np.testing.assert_allclose(r.t_s - s.t_s, late, atol=1e-6)
        cols = ["cmd_north_m_s", "cmd_east_m_s", "cmd_down_m_s"]
        np.testing.assert_allclose(r[cols].to_numpy(), s[cols].to_numpy(), atol=1e-6)


def _count(path) -> collections.Counter:
    conn = mavutil.mavlink_connection(str(path), dialect="common")
    seen = collections.Counter()
    try:
        while (msg := conn.recv_match()) is not None:
            target = getattr(msg, "target_system", None)
            seen[(msg.get_srcSystem(), target, msg.get_type())] += 1
    finally:
        conn.close()
    return seen


@pytest.mark.timeout(240)
def test_the_ground_tlog_holds_every_ack_and_command_counted_against_the_vehicles_own_tlogs(flown):
    """The answers addressed to the ground station (COMMAND_ACK) and the ground station's own commands are in
    its tlog, as many as each vehicle's own tlog says it sent and received (a loss-free link)."""
    out, proc = flown
    assert proc.returncode == 0, proc.stderr[-3000:]
    ground = _count(out / "ground-proposed.tlog")
    for sysid in (1, 2, 3):
        own = _count(out / "vehicle-tlogs-proposed" / f"vehicle-{sysid}.tlog")
        acks = own[(sysid, GCS_SYSID, "COMMAND_ACK")]
        commands = own[(GCS_SYSID, sysid, "COMMAND_LONG")]
        assert acks >= 2 and commands >= 2, sorted(own.items())
        assert ground[(sysid, GCS_SYSID, "COMMAND_ACK")] == acks, sysid
        assert ground[(GCS_SYSID, sysid, "COMMAND_LONG")] == commands, sysid
        assert ground[(GCS_SYSID, sysid, "SET_POSITION_TARGET_LOCAL_NED")] > 20, sysid


@pytest.mark.timeout(240)
def test_a_flight_of_one_law_writes_its_own_report_and_figures(flown):
    """Issue 25 item 5: `fly --algorithm proposed` writes compare/report.md as a single-law report, with figures."""
    out, proc = flown
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = (out / "compare" / "report.md").read_text()
    assert report.startswith("# Flight report: proposed"), report[:200]
    assert "nothing to compare" not in report
    assert list((out / "compare").glob("*.png")), sorted(p.name for p in (out / "compare").iterdir())
    assert f"report: {out / 'compare'}" in proc.stdout


@pytest.mark.timeout(240)
def test_fly_keeps_each_vehicles_own_tlog_when_asked(flown):
    """--vehicle-tlogs: the simulator's tlog of each vehicle (what it sent and got) in the run folder, read by
    pymavlink: its heartbeats, and the COMMAND_ACK it sent for every command of the flight."""
    out, proc = flown
    assert proc.returncode == 0, proc.stderr[-3000:]
    for sysid in (1, 2, 3):
        conn = mavutil.mavlink_connection(str(out / "vehicle-tlogs-proposed" / f"vehicle-{sysid}.tlog"),
                                          dialect="common")
        seen = collections.Counter()
        try:
            while (msg := conn.recv_match()) is not None:
                seen[(msg.get_srcSystem(), msg.get_type())] += 1
        finally:
            conn.close()
        assert seen[(sysid, "HEARTBEAT")] > 5 and seen[(sysid, "COMMAND_ACK")] >= 2, sysid
        assert seen[(sysid, "ODOMETRY")] > 100, sysid
