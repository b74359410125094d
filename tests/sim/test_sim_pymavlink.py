"""A second, independent client (pymavlink), failsafe timing, offboard refusal and robustness,
against `etasmc-sitl sim` in a subprocess."""

from __future__ import annotations

import asyncio
import math
import random
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink
from sim_harness import RawClient, connect_drones, first_item, mavsdk_config, running_sim

from etasmc_sitl.shim.params import float_bytes_from_int, int_from_float_bytes

pytestmark = pytest.mark.timeout(90)

NAN = math.nan
HOLD = (4 << 16) | (3 << 24)
LAND = (4 << 16) | (6 << 24)
OFFBOARD = 6 << 16
TICK_S = 0.01


def _takeoff_to_hold(c: RawClient, alt_m: float = 0.5, timeout_s: float = 20.0) -> None:
    c.send(c.mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", alt_m, mavlink.MAV_PARAM_TYPE_REAL32))
    c.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "MIS_TAKEOFF_ALT", 3.0, "param echo")
    assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == 0
    c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == HOLD
               and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout_s, "armed Hold after takeoff")


def _velocity_setpoint(c: RawClient, vn: float, ve: float, vd: float) -> None:
    c.send(c.mav.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x09C7,
                                                      0, 0, 0, vn, ve, vd, 0, 0, 0, 0.0, 0))


def test_mavutil_second_client_alongside_mavsdk():
    """mavutil on the GCS port (as QGroundControl would listen) reads heartbeat and params, sets a
    mode and arms, while MAVSDK is connected on the API port and sees the same vehicle armed."""
    from mavsdk.asyncio import Mavsdk

    async def scenario(sim) -> None:
        async with Mavsdk(mavsdk_config()) as m:
            drone = (await connect_drones(m, [sim.port(0)]))[1]
            await first_item(drone.telemetry.subscribe_health(), lambda h: h.is_armable, 15.0, "armable")
            await asyncio.to_thread(mavutil_session, sim.gcs_port)
            await first_item(drone.telemetry.subscribe_armed(), bool, 5.0, "MAVSDK sees the vehicle armed")
            await drone.action.disarm()

    def mavutil_session(gcs_port: int) -> None:
        conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gcs_port}", source_system=251, source_component=190)
        try:
            hb = conn.wait_heartbeat(timeout=10)
            assert hb is not None, "no heartbeat on the GCS port"
            assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            assert conn.target_system == 1
            conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            conn.mav.param_request_list_send(1, 1)
            params: dict[str, tuple[float, int]] = {}
            count = None
            deadline = time.monotonic() + 10.0
            while (count is None or len(params) < count) and time.monotonic() < deadline:
                msg = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
                if msg is not None:
                    params[msg.param_id] = (msg.param_value, msg.param_type)
                    count = msg.param_count
            assert count is not None and len(params) == count, f"got {len(params)} of {count} params"
            assert params["COM_OF_LOSS_T"] == (1.0, mavlink.MAV_PARAM_TYPE_REAL32)
            assert params["MIS_TAKEOFF_ALT"][0] == 2.5
            raw, ptype = params["COM_OBL_RC_ACT"]
            assert ptype == mavlink.MAV_PARAM_TYPE_INT32 and int_from_float_bytes(raw) == 5
            # set one (bytewise INT32, as PX4 wants), read it back
            conn.mav.param_set_send(1, 1, b"COM_OBL_RC_ACT", float_bytes_from_int(4), mavlink.MAV_PARAM_TYPE_INT32)
            echo = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=3.0,
                                   condition="PARAM_VALUE.param_id=='COM_OBL_RC_ACT'")
            assert echo is not None and int_from_float_bytes(echo.param_value) == 4
            # set modes by PX4 name through mavutil's own mode map (DO_SET_MODE), then arm
            assert "LOITER" in conn.mode_mapping() and "OFFBOARD" in conn.mode_mapping()
            conn.set_mode("LAND")
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3.0)
            assert ack is not None and ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == 0
            conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0, condition=f"HEARTBEAT.custom_mode=={LAND}")
            assert conn.flightmode == "LAND"
            conn.set_mode("LOITER")
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3.0)
            assert ack is not None and ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == 0
            conn.arducopter_arm()
            ack = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=3.0)
            assert ack is not None and ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and ack.result == 0
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=3.0,
                                 condition="HEARTBEAT.base_mode & 128")
            assert hb is not None and hb.custom_mode == HOLD, "heartbeat never showed armed Hold"
            assert conn.flightmode == "LOITER" and conn.motors_armed()
        finally:
            conn.close()

    with running_sim(1, "--speed", "2") as sim:
        asyncio.run(scenario(sim))


def test_offboard_refused_without_stream_then_accepted():
    with running_sim(1, "--speed", "2") as sim, RawClient(sim.vehicle_port(0)) as c:
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
        _velocity_setpoint(c, 0, 0, 0)
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == OFFBOARD, 3.0, "OFFBOARD heartbeat")


def _failsafe(action_param: int | None, expect_mode: int, speed: float) -> float:
    """Stream setpoints in OFFBOARD, stop; return vehicle seconds from the last setpoint's arrival
    to the heartbeat that leaves OFFBOARD (SYSTEM_TIME at the tick rate dates every datagram)."""
    with running_sim(1, "--speed", str(speed)) as sim, RawClient(sim.vehicle_port(0)) as c:
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
                         1e6 * TICK_S).result == 0
        if action_param is not None:
            c.send(c.mav.param_set_encode(1, 1, b"COM_OBL_RC_ACT", float_bytes_from_int(action_param),
                                          mavlink.MAV_PARAM_TYPE_INT32))
            echo = c.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT", 3.0, "echo")
            assert int_from_float_bytes(echo.param_value) == action_param
        _takeoff_to_hold(c)
        _velocity_setpoint(c, 0.5, 0, 0)
        assert c.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0).result == 0
        vehicle_now = 0.0
        last_sp_vehicle_s = None
        deadline = time.monotonic() + 2.0 / speed + 2.0
        next_sp = time.monotonic()
        while time.monotonic() < deadline:        # stream for 2 s of vehicle time at 50 Hz wall
            for msgs in c.datagrams(0.005):
                for m in msgs:
                    if m.get_type() == "SYSTEM_TIME":
                        vehicle_now = m.time_boot_ms / 1000.0
                    if m.get_type() == "HEARTBEAT":
                        assert m.custom_mode == OFFBOARD, "left OFFBOARD while setpoints were streaming"
            if time.monotonic() >= next_sp:
                _velocity_setpoint(c, 0.5, 0, 0)
                last_sp_vehicle_s = vehicle_now
                next_sp += 0.02
        assert last_sp_vehicle_s is not None
        left_at = None
        for msgs in c.datagrams(3.0 / speed + 3.0):
            t = next((m.time_boot_ms / 1000.0 for m in msgs if m.get_type() == "SYSTEM_TIME"), None)
            hb = next((m for m in msgs if m.get_type() == "HEARTBEAT"), None)
            if hb is not None and hb.custom_mode != OFFBOARD:
                assert hb.custom_mode == expect_mode, f"left OFFBOARD for {hb.custom_mode:#x}"
                left_at = t if t is not None else vehicle_now
                break
            if t is not None:
                vehicle_now = t
        assert left_at is not None, "never left OFFBOARD after the stream stopped"
        return left_at - last_sp_vehicle_s


def test_failsafe_hold_when_stream_stops():
    dt = _failsafe(None, HOLD, speed=2.0)
    # COM_OF_LOSS_T = 1 s; + one tick; the last setpoint's arrival is known to within a tick
    # plus the wall-clock send delay at this speed (a few ms -> < 2 ticks of vehicle time)
    assert 1.0 - 3 * TICK_S <= dt <= 1.0 + 3 * TICK_S, f"left OFFBOARD {dt:.3f} s after the last setpoint"


def test_failsafe_land_when_configured():
    dt = _failsafe(4, LAND, speed=2.0)
    assert 1.0 - 3 * TICK_S <= dt <= 1.0 + 3 * TICK_S


def test_garbage_and_truncated_frames_leave_vehicle_flying_and_answering():
    rng = random.Random(7)
    with running_sim(1, "--speed", "2") as sim, RawClient(sim.vehicle_port(0)) as c:
        _takeoff_to_hold(c)
        good = [c.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1).pack(c.mav),
                c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0).pack(c.mav),
                c.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0x09C7, 0, 0, 0, 5, 5, 5, 0, 0, 0, 0, 0)
                .pack(c.mav)]
        for i in range(600):
            kind = i % 4
            if kind == 0:      # random bytes
                data = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 300)))
            elif kind == 1:    # random bytes behind a MAVLink 2 start marker
                data = b"\xfd" + bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280)))
            elif kind == 2:    # a good frame cut short (never the whole frame: a LAND would be obeyed)
                frame = rng.choice(good)
                data = frame[: rng.randrange(1, len(frame))]
            else:              # a good frame with one byte flipped after the header (CRC fails)
                frame = bytearray(rng.choice(good))
                j = rng.randrange(10, len(frame))
                frame[j] ^= 1 + rng.randrange(255)
                data = bytes(frame)
            c.send_raw(data)
        # still flying where it was, still in Hold, still answering
        hb = c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0, "heartbeat after the garbage")
        assert hb.custom_mode == HOLD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        pos = c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 3.0, "position")
        assert -0.6 < pos.z < -0.4 and math.hypot(pos.x, pos.y) < 0.1
        c.send(c.mav.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
        pv = c.wait_for(lambda m: m.get_type() == "PARAM_VALUE", 3.0, "PARAM_VALUE after the garbage")
        assert pv.param_id == "COM_OF_LOSS_T" and pv.param_value == 1.0
        ack = c.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert sim.stopped is not None and sim.stopped["counters"]["rx_bad"] >= 300
