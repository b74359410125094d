"""The vehicles' logs end to end against `etasmc-sitl sim` in a subprocess: the real MAVSDK flies a
kinematic vehicle (arm, take off, offboard velocity, land, auto-disarm), lists its logs and downloads its
ULog with the LogFiles plugin (byte-identical to the vehicle's file, read by pyulog), and the simulator's
tlog, read back by pymavlink's mavutil while the simulator still runs, holds the vehicle's HEARTBEATs and
the commands and setpoints it received."""

from __future__ import annotations

import asyncio
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from pyulog import ULog
from sim_harness import RawClient, connect_drones, first_item, mavsdk_config, retrying, running_sim

pytestmark = pytest.mark.timeout(120)
SPEED = 2.0


def _read_tlog(path: Path) -> list:
    conn = mavutil.mavlink_connection(str(path))
    msgs = []
    try:
        while (m := conn.recv_match()) is not None:
            msgs.append(m)
    finally:
        conn.close()
    return msgs


async def _flight(drone) -> None:
    from mavsdk.asyncio.plugins.offboard import VelocityNedYaw
    from mavsdk.asyncio.plugins.telemetry import FlightMode

    tel, act, off = drone.telemetry, drone.action, drone.offboard
    v_wait = lambda vehicle_s: vehicle_s / SPEED + 10.0          # noqa: E731 - deadline for a vehicle-time wait
    await first_item(tel.subscribe_health(), lambda h: h.is_armable and h.is_local_position_ok, 15.0, "healthy")
    await retrying(lambda: act.set_takeoff_altitude(1.0), "set_takeoff_altitude")
    await retrying(act.arm, "arm")
    await retrying(act.takeoff, "takeoff")
    await first_item(tel.subscribe_flight_mode(), lambda m: m == FlightMode.HOLD, v_wait(6.0), "Hold after takeoff")
    await off.set_velocity_ned(VelocityNedYaw(0.8, -0.4, 0.0, 0.0))
    await retrying(off.start, "offboard start")
    await first_item(tel.subscribe_position_velocity_ned(), lambda p: p.position.north_m > 0.8, v_wait(4.0),
                     "0.8 m north in offboard")
    await retrying(off.stop, "offboard stop")
    await retrying(act.land, "land")
    await first_item(tel.subscribe_armed(), lambda a: not a, v_wait(15.0), "auto-disarm after landing")


@pytest.mark.asyncio
async def test_mavsdk_downloads_the_flights_ulog_and_the_tlog_holds_both_directions(tmp_path: Path) -> None:
    from mavsdk.asyncio import Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesResult

    log_dir, tlog_dir, got = tmp_path / "logs", tmp_path / "tlogs", tmp_path / "downloaded.ulg"
    with running_sim(1, "--speed", str(SPEED), "--log-dir", str(log_dir), "--tlog-dir", str(tlog_dir)) as sim:
        assert sim.ready["vehicles"][0]["log_dir"] == str(log_dir / "vehicle-1")
        assert sim.ready["vehicles"][0]["tlog"] == str(tlog_dir / "vehicle-1.tlog")
        async with Mavsdk(mavsdk_config()) as mavsdk:
            drone = (await connect_drones(mavsdk, [sim.port(0)]))[1]
            await _flight(drone)
            logs = LogFilesAsync(drone.system)
            async with asyncio.timeout(30):
                entries = await logs.get_entries()
            (on_vehicle,) = sorted((log_dir / "vehicle-1").glob("*/*.ulg"))
            assert [(e.id, e.size_bytes) for e in entries] == [(0, on_vehicle.stat().st_size)]
            progress = []
            async with asyncio.timeout(60):
                async for result, data in logs.download_log_file(entries[0], str(got)):
                    progress.append(data.progress)
            assert result == LogFilesResult.SUCCESS and progress[-1] == pytest.approx(1.0)
        # read while the simulator runs: every record is flushed as it goes
        tlog = _read_tlog(tlog_dir / "vehicle-1.tlog")
    assert got.read_bytes() == on_vehicle.read_bytes()
    ulog = ULog(str(got))
    sp = ulog.get_dataset("trajectory_setpoint").data
    assert np.any(sp["velocity[0]"] == np.float32(0.8)) and np.any(sp["velocity[1]"] == np.float32(-0.4))
    nav = ulog.get_dataset("vehicle_status").data["nav_state"]
    assert {4, 17, 14, 18} <= set(int(v) for v in nav)
    assert ulog.get_dataset("vehicle_local_position").data["x"].max() > 0.8

    own = [m for m in tlog if m.get_srcSystem() == 1]
    theirs = [m for m in tlog if m.get_srcSystem() != 1]
    assert sum(m.get_type() == "HEARTBEAT" for m in own) >= 5
    assert {"LOG_ENTRY", "LOG_DATA", "COMMAND_ACK", "LOCAL_POSITION_NED"} <= {m.get_type() for m in own}
    commands = {m.command for m in theirs if m.get_type() == "COMMAND_LONG"}
    assert {mavlink.MAV_CMD_COMPONENT_ARM_DISARM, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LAND} <= commands
    setpoints = [m for m in theirs if m.get_type() == "SET_POSITION_TARGET_LOCAL_NED"]
    assert any(m.vx == pytest.approx(0.8) and m.vy == pytest.approx(-0.4) for m in setpoints)
    assert {"LOG_REQUEST_LIST", "LOG_REQUEST_DATA"} <= {m.get_type() for m in theirs}
    stamps = [m._timestamp for m in tlog]
    assert stamps == sorted(stamps) and stamps[-1] - stamps[0] > 5.0 / SPEED


MARKER = 100_000          # PING seq of the end marker


def test_tlog_records_what_the_vehicle_got_after_the_impairment(tmp_path: Path) -> None:
    """With --loss 0.5 a datagram the link dropped never reaches the vehicle, nor its tlog: the tlog's
    received messages are exactly the ones the vehicle counted."""
    tlog_path = tmp_path / "vehicle-1.tlog"
    sent = 200
    with running_sim(1, "--loss", "0.5", "--seed", "3", "--tlog-dir", str(tmp_path)) as sim:
        with RawClient(sim.vehicle_port(0)) as client:
            for seq in range(sent):
                client.send(client.mav.ping_encode(seq, seq, 0, 0))
            # a marker PING until its reply comes back (each way may be lost): the vehicle handles its
            # datagrams in order, so by then it has handled every one of the 200 (no wait on the clock)
            for k in range(200):
                client.send(client.mav.ping_encode(0, MARKER + k, 0, 0))
                try:
                    client.wait_for(lambda m: m.get_type() == "PING" and m.target_system == 250 and m.seq >= MARKER,
                                    0.5, "the marker's PING reply")
                    break
                except AssertionError:
                    continue
            else:
                raise AssertionError("no reply to 200 marker PINGs at 50 % loss each way")
    received = [m for m in _read_tlog(tlog_path) if m.get_srcSystem() == 250]
    pings = [m.seq for m in received if m.get_type() == "PING" and m.seq < MARKER]
    assert len(received) == sim.stopped["counters"]["rx_messages"]
    assert 0.3 * sent < len(pings) < 0.7 * sent and pings == sorted(pings)
