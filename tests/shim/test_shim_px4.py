"""Byte-level tests of the PX4 shim's state machine, driving the kinematic vehicle on its own clock."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, TICK_S, Bench, of_type

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.interface import Guidance
from etasmc_sitl.shim import FlightMode, GeoReference, LandedState, Px4Shim, Sensor
from etasmc_sitl.shim.params import float_bytes_from_int, int_from_float_bytes

A = mavlink.MAV_RESULT_ACCEPTED


# ------------------------------------------------------------------ modes and heartbeat
def test_custom_mode_encoding_matches_px4():
    assert FlightMode.OFFBOARD.custom_mode == 6 << 16
    assert FlightMode.AUTO_LOITER.custom_mode == (4 << 16) | (3 << 24)
    assert FlightMode.AUTO_LAND.custom_mode == (4 << 16) | (6 << 24)
    for mode in FlightMode:
        assert FlightMode.from_main_sub((mode.custom_mode >> 16) & 0xFF, (mode.custom_mode >> 24) & 0xFF) is mode
    assert FlightMode.from_main_sub(4, 0) is None
    assert FlightMode.from_main_sub(6, 3) is FlightMode.OFFBOARD   # sub ignored outside AUTO


def test_boot_heartbeat_and_health():
    b = Bench()
    out = b.run(0.02)
    hb = of_type(out, "HEARTBEAT")[0]
    assert (hb.type, hb.autopilot) == (mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == FlightMode.AUTO_LOITER.custom_mode
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    ss = of_type(out, "SYS_STATUS")[0]
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    ess = of_type(out, "EXTENDED_SYS_STATE")[0]
    assert ess.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND


def test_heartbeat_at_least_1hz_of_wall_time_at_any_speed():
    b = Bench()
    # speed 0.02: 10 ms of vehicle time per 0.5 s of wall time -> 10 wall seconds
    out = b.run(0.2, wall_per_tick_s=0.5)
    assert len(of_type(out, "HEARTBEAT")) >= 10
    # speed 10: 1 Hz of vehicle time is 10 Hz of wall time
    out = b.run(5.0, wall_per_tick_s=0.001)
    assert 4 <= len(of_type(out, "HEARTBEAT")) <= 6


def test_stream_rates_follow_vehicle_time_and_set_message_interval():
    def count(seconds: float) -> int:
        return len(of_type(b.run(seconds), "LOCAL_POSITION_NED"))

    b = Bench()
    b.run(0.5)
    assert abs(count(2.0) - 60) <= 1                 # 30 Hz of vehicle time
    ack = b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / 50)
    assert ack.result == A
    assert abs(count(2.0) - 100) <= 1
    b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, -1)
    assert count(1.0) == 0
    b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 0)
    assert abs(count(2.0) - 60) <= 1
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == mavlink.MAV_RESULT_DENIED


def test_request_message_answers_after_the_ack():
    b = Bench()
    out = b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "AUTOPILOT_VERSION"]
    av = out[1]
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    out = b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0))
    assert [m.get_type() for m in out] == ["COMMAND_ACK", "HOME_POSITION"]
    assert b.command(mavlink.MAV_CMD_REQUEST_MESSAGE, 12345).result == mavlink.MAV_RESULT_DENIED


@settings(max_examples=60, deadline=None)
@given(command=st.integers(0, 65535), params=st.lists(st.floats(allow_nan=True, width=32), min_size=7, max_size=7))
def test_every_command_long_gets_exactly_one_ack(command, params):
    b = Bench()
    ack = b.command(command, *params)      # asserts exactly one ACK for this command
    assert ack.target_system == 245 and ack.target_component == 190
    b.run(0.05)                             # and the vehicle keeps running


def test_unknown_command_unsupported_and_command_int_handled():
    b = Bench()
    assert b.command(mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500).result == mavlink.MAV_RESULT_UNSUPPORTED
    out = b.send(b.gcs.command_int_encode(1, 1, mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                                          0, 0, 1, 0, 0, 0, 0, 0, 0))
    assert of_type(out, "COMMAND_ACK")[0].result == A
    assert b.shim.armed


def test_commands_for_another_system_are_not_answered():
    b = Bench(sysid=3)
    out = b.send(b.gcs.command_long_encode(2, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0))
    assert out == [] and not b.shim.armed and b.shim.counters.rx_foreign == 1


# ------------------------------------------------------------------ arming
def test_arming_denied_with_failed_sensor_and_reason_given():
    b = Bench()
    assert b.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS,
                     mavlink.FAILURE_TYPE_OFF).result == mavlink.MAV_RESULT_DENIED   # SYS_FAILURE_EN = 0
    b.set_param("SYS_FAILURE_EN", float_bytes_from_int(1), mavlink.MAV_PARAM_TYPE_INT32)
    assert b.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_GPS,
                     mavlink.FAILURE_TYPE_OFF).result == A
    out = b.run(0.6)
    ss = of_type(out, "SYS_STATUS")[-1]
    assert not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    assert of_type(out, "GPS_RAW_INT")[-1].fix_type < mavlink.GPS_FIX_TYPE_3D_FIX
    b.inbox.clear()
    ack = b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    texts = [m.text for m in of_type(b.inbox, "STATUSTEXT")]
    assert any("gps" in t.lower() for t in texts), texts
    assert not b.shim.armed
    # force-arm (21196) skips the checks, as PX4 does
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196).result == A
    assert b.shim.armed
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    b.shim.inject_failure(Sensor.GPS, failed=False)
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A


def test_disarm_refused_in_the_air():
    b = Bench()
    b.arm_and_hover()
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == mavlink.MAV_RESULT_DENIED
    assert b.shim.armed


# ------------------------------------------------------------------ takeoff, hold, land, auto-disarm
def test_takeoff_nan_altitude_uses_mis_takeoff_alt_then_holds():
    b = Bench()
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert b.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, NAN).result == A
    assert b.shim.mode is FlightMode.AUTO_TAKEOFF
    assert b.shim.landed_state(b.vehicle.state()) is LandedState.ON_GROUND
    b.run(0.5)
    assert b.shim.landed_state() is LandedState.TAKEOFF
    b.run_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == FlightMode.AUTO_LOITER.custom_mode,
                10.0, "Hold")
    b.run(2.0)
    np.testing.assert_allclose(b.shim.local_position_ned_m(), (0.0, 0.0, -2.5), atol=0.06)
    assert b.shim.landed_state() is LandedState.IN_AIR


def test_takeoff_altitude_param7_is_amsl():
    ref = GeoReference(alt_amsl_m=400.0)
    b = Bench(reference=ref)
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert b.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 401.5).result == A
    b.run(6.0)
    assert abs(b.shim.local_position_ned_m()[2] + 1.5) < 0.06
    assert b.command(mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, 300.0).result == mavlink.MAV_RESULT_DENIED


def test_land_then_auto_disarm_after_com_disarm_land_vehicle_seconds():
    b = Bench(params={"COM_DISARM_LAND": 1.5})
    b.arm_and_hover()
    assert b.command(mavlink.MAV_CMD_NAV_LAND).result == A
    assert b.shim.mode is FlightMode.AUTO_LAND
    touchdown = None
    for _ in range(2000):
        b.run(TICK_S)
        st = b.vehicle.state()
        if touchdown is None and st.landed:
            touchdown = st.time_s
        if not st.armed:
            break
    assert touchdown is not None and not b.vehicle.state().armed
    assert b.vehicle.state().time_s - touchdown == pytest.approx(1.5, abs=TICK_S + 1e-9)


def test_disarm_if_no_takeoff_within_com_disarm_prflt():
    b = Bench(params={"COM_DISARM_PRFLT": 3.0})
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.run(2.9)
    assert b.shim.armed
    b.run(0.2)
    assert not b.shim.armed


# ------------------------------------------------------------------ offboard
def test_offboard_refused_without_setpoints_accepted_with_one():
    b = Bench()
    assert b.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    b.velocity(0, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    assert b.shim.mode is FlightMode.OFFBOARD


def test_offboard_refused_when_last_setpoint_older_than_com_of_loss_t():
    b = Bench()
    b.velocity(0, 0, 0)
    b.run(0.99)                   # within COM_OF_LOSS_T: still available (hysteresis on the way down)
    assert b.shim.offboard_available()
    b.run(0.03)
    assert not b.shim.offboard_available()
    assert b.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def test_mavsdk_style_velocity_moves_vehicle_at_commanded_velocity():
    b = Bench()
    b.arm_and_hover()
    b.velocity(0, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    b.run(2.0, every_tick=lambda: b.velocity(1.0, -0.5, 0.0))
    p0, t0 = b.shim.local_position_ned_m(), b.vehicle.time_s
    b.run(2.0, every_tick=lambda: b.velocity(1.0, -0.5, 0.0))
    p1, t1 = b.shim.local_position_ned_m(), b.vehicle.time_s
    v = (np.array(p1) - np.array(p0)) / (t1 - t0)
    np.testing.assert_allclose(v, (1.0, -0.5, 0.0), atol=0.02)


@pytest.mark.parametrize("action, expect", [(None, FlightMode.AUTO_LOITER), (5, FlightMode.AUTO_LOITER),
                                            (4, FlightMode.AUTO_LAND), (0, FlightMode.AUTO_LOITER)])
def test_offboard_loss_leaves_within_com_of_loss_t_plus_one_tick(action, expect):
    params = {"COM_OF_LOSS_T": 0.5}
    if action is not None:
        params["COM_OBL_RC_ACT"] = action
    b = Bench(params=params)
    b.arm_and_hover()
    b.velocity(0.5, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    b.run(1.0, every_tick=lambda: b.velocity(0.5, 0, 0))
    last_sp = b.vehicle.time_s
    b.velocity(0.5, 0, 0)
    b.inbox.clear()
    left = None
    for _ in range(200):
        b.run(TICK_S)
        if b.shim.mode is not FlightMode.OFFBOARD:
            left = b.vehicle.time_s
            break
    assert left is not None
    assert 0.5 < left - last_sp <= 0.5 + TICK_S + 1e-9
    assert b.shim.mode is expect
    # the mode change is reported at once, in the same tick's output
    hbs = of_type(b.inbox, "HEARTBEAT")
    assert hbs and hbs[-1].custom_mode == expect.custom_mode
    assert b.vehicle.state().guidance is (Guidance.LAND if expect is FlightMode.AUTO_LAND else Guidance.HOLD)


def test_setpoint_type_masks_and_frames():
    b = Bench(spawn_ned_m=(10.0, 20.0, 0.0), yaw_rad=math.pi / 2)
    b.arm_and_hover()
    vs = b.vehicle.setpoints
    b.velocity(0.0, 0.0, 0.0)
    assert b.set_mode(FlightMode.OFFBOARD) == A     # setpoints reach the vehicle in OFFBOARD only
    b.velocity(1.0, 2.0, -0.5)
    assert vs[-1].vel_ned_m_s == (1.0, 2.0, -0.5) and vs[-1].pos_ned_m is None and vs[-1].yaw_rad == 0.0
    b.position(1.0, 2.0, -3.0)            # local frame: origin is the spawn point
    np.testing.assert_allclose(vs[-1].pos_ned_m, (11.0, 22.0, -3.0))
    assert vs[-1].vel_ned_m_s is None
    # position + velocity (feed-forward)
    b.send(b.gcs.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0x09C0,
                                                      1, 2, -3, 0.5, 0, 0, 0, 0, 0, 0, 0))
    np.testing.assert_allclose(vs[-1].pos_ned_m, (11.0, 22.0, -3.0))
    assert vs[-1].vel_ned_m_s == (0.5, 0.0, 0.0)
    # BODY_NED velocity: forward at heading east (yaw pi/2) is east
    yaw = b.vehicle.state().yaw_rad
    b.velocity(1.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_BODY_NED)
    np.testing.assert_allclose(vs[-1].vel_ned_m_s, (math.cos(yaw), math.sin(yaw), 0.0), atol=1e-9)
    # LOCAL_OFFSET_NED position: relative to where the vehicle is
    here = b.vehicle.state().pos_ned_m
    b.position(1.0, 0.0, 0.0, frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED)
    np.testing.assert_allclose(vs[-1].pos_ned_m, (here[0] + 1.0, here[1], here[2]))
    # yaw rate instead of yaw
    b.send(b.gcs.set_position_target_local_ned_encode(0, 1, 1, 1, 0x05C7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0.3))
    assert vs[-1].yaw_rad is None and vs[-1].yaw_rate_rad_s == pytest.approx(0.3)
    n = len(vs)
    # everything ignored, or an unsupported frame: not a setpoint (and not a stream refresh)
    b.send(b.gcs.set_position_target_local_ned_encode(0, 1, 1, 1, 0x0DFF, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    b.send(b.gcs.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_GLOBAL, 0x09C7,
                                                      0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0))
    assert len(vs) == n and b.shim.counters.rx_ignored >= 2


# ------------------------------------------------------------------ params
def test_param_list_read_set():
    b = Bench()
    out = b.send(b.gcs.param_request_list_encode(1, 1))
    values = of_type(out, "PARAM_VALUE")
    names = [v.param_id for v in values]
    assert len(values) == values[0].param_count == len(b.shim.params)
    assert [v.param_index for v in values] == list(range(len(values)))
    for name in ("COM_OF_LOSS_T", "COM_OBL_RC_ACT", "COM_DISARM_LAND", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX",
                 "MPC_LAND_SPEED"):
        assert name in names
    by = {v.param_id: v for v in values}
    assert by["COM_OF_LOSS_T"].param_value == 1.0
    assert by["COM_DISARM_LAND"].param_value == 2.0
    assert by["MIS_TAKEOFF_ALT"].param_value == 2.5
    assert by["COM_OBL_RC_ACT"].param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert int_from_float_bytes(by["COM_OBL_RC_ACT"].param_value) == 5
    # read by name and by index
    (v,) = b.send(b.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
    assert v.param_id == "COM_OF_LOSS_T"
    (v,) = b.send(b.gcs.param_request_read_encode(1, 1, b"", by["MIS_TAKEOFF_ALT"].param_index))
    assert v.param_id == "MIS_TAKEOFF_ALT"
    # set float, set int (bytewise), write-through to the vehicle, out of range refused, unknown ignored
    (v,) = b.set_param("COM_OF_LOSS_T", 0.5)
    assert v.param_value == 0.5 and b.shim.params.get("COM_OF_LOSS_T") == 0.5
    (v,) = b.set_param("COM_OBL_RC_ACT", float_bytes_from_int(4), mavlink.MAV_PARAM_TYPE_INT32)
    assert int_from_float_bytes(v.param_value) == 4
    (v,) = b.set_param("MPC_XY_VEL_MAX", 3.0)
    assert b.vehicle.params["MPC_XY_VEL_MAX"] == 3.0
    (v,) = of_type(b.set_param("COM_OF_LOSS_T", 1e6), "PARAM_VALUE")
    assert v.param_value == 0.5 and b.shim.params.get("COM_OF_LOSS_T") == 0.5      # the old value, not 60
    assert of_type(b.set_param("NO_SUCH_PARAM", 1.0), "PARAM_VALUE") == []
    (v,) = of_type(b.set_param("MAV_SYS_ID", float_bytes_from_int(9), mavlink.MAV_PARAM_TYPE_INT32), "PARAM_VALUE")
    assert int_from_float_bytes(v.param_value) == 1


def test_unknown_param_override_is_a_config_error():
    with pytest.raises(ConfigError, match="unknown parameter 'COM_NOPE'"):
        Bench(params={"COM_NOPE": 1.0})


# ------------------------------------------------------------------ telemetry geometry
def test_local_and_global_positions_share_one_world_frame():
    ref = GeoReference(47.0, 8.0, 500.0)
    a = Bench(sysid=1, spawn_ned_m=(0.0, 0.0, 0.0), reference=ref)
    b = Bench(sysid=2, spawn_ned_m=(0.0, 0.0, 0.0), world_offset_ned_m=(30.0, -40.0, 0.0), reference=ref)
    ga = of_type(a.run(0.2), "GLOBAL_POSITION_INT")[-1]
    gb = of_type(b.run(0.2), "GLOBAL_POSITION_INT")[-1]
    la = of_type(a.inbox, "LOCAL_POSITION_NED")[-1]
    lb = of_type(b.inbox, "LOCAL_POSITION_NED")[-1]
    assert (la.x, la.y, lb.x, lb.y) == (0.0, 0.0, 0.0, 0.0)      # each its own EKF origin, as PX4
    n, e, _ = ref.to_ned(gb.lat * 1e-7, gb.lon * 1e-7, gb.alt * 1e-3)
    assert (n, e) == pytest.approx((30.0, -40.0), abs=0.02)
    assert (ga.lat, ga.lon, ga.alt) == (470000000, 80000000, 500000)
    hb = of_type(b.send(b.gcs.command_long_encode(2, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                                  mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)),
                 "HOME_POSITION")[0]
    assert (hb.latitude, hb.longitude) == (gb.lat, gb.lon)


def test_sysid_validated():
    from etasmc_sitl.plant.kinematic import KinematicVehicle

    with pytest.raises(ConfigError, match="sysid"):
        Px4Shim(KinematicVehicle(), sysid=0)


# ------------------------------------------------------------------ robustness
@settings(max_examples=150, deadline=None)
@given(st.binary(min_size=0, max_size=400))
def test_random_bytes_never_fatal(data):
    b = Bench()
    b.send_bytes(data)
    b.send_bytes(b"\xfd" + data)
    b.run(0.02)
    # still answering
    (v,) = b.send(b.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
    assert v.param_value == 1.0


@settings(max_examples=100, deadline=None)
@given(cut=st.integers(1, 40), flip=st.integers(0, 255))
def test_truncated_or_corrupt_frame_does_not_swallow_the_next(cut, flip):
    b = Bench()
    frame = b.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1).pack(b.gcs)
    assert b.send_bytes(frame[: min(cut, len(frame) - 1)]) == []
    bad = bytearray(frame)
    bad[min(cut, len(frame) - 1)] ^= 1 + flip % 255
    b.send_bytes(bytes(bad))
    (v,) = b.send(b.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1))
    assert v.param_id == "COM_OF_LOSS_T"
    assert b.shim.counters.rx_bad >= 1


def test_garbage_while_flying_keeps_hover():
    b = Bench()
    b.arm_and_hover()
    rng = np.random.default_rng(3)
    for _ in range(200):
        b.send_bytes(rng.integers(0, 256, rng.integers(1, 300)).astype(np.uint8).tobytes())
        b.run(TICK_S)
    assert b.shim.mode is FlightMode.AUTO_LOITER and b.shim.armed
    np.testing.assert_allclose(b.shim.local_position_ned_m(), (0, 0, -0.5), atol=0.06)


def test_set_mode_message_is_handled_like_do_set_mode():
    b = Bench()
    out = b.send(b.gcs.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                       FlightMode.AUTO_LAND.custom_mode))
    (ack,) = of_type(out, "COMMAND_ACK")
    assert ack.command == mavlink.MAV_CMD_DO_SET_MODE and ack.result == A
    assert b.shim.mode is FlightMode.AUTO_LAND


def test_ping_request_returned_and_timesync_answered():
    b = Bench()
    (pong,) = b.send(b.gcs.ping_encode(123456, 7, 0, 0))
    assert (pong.time_usec, pong.seq, pong.target_system, pong.target_component) == (123456, 7, 245, 190)
    b.run(1.0)
    (ts,) = b.send(b.gcs.timesync_encode(0, 42))
    assert ts.ts1 == 42 and ts.tc1 == pytest.approx(1.0e9, rel=0.02)


def test_system_time_is_the_vehicle_clock_and_odometry_is_px4_shaped():
    b = Bench()
    b.arm_and_hover()
    b.velocity(0, 0, 0)
    b.set_mode(FlightMode.OFFBOARD)
    b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ODOMETRY, 1e5)
    out = b.run(2.0, every_tick=lambda: b.velocity(1.0, 0.0, 0.0))
    t = of_type(out, "SYSTEM_TIME")
    assert len(t) == 2
    assert (t[1].time_unix_usec - t[0].time_unix_usec) == (t[1].time_boot_ms - t[0].time_boot_ms) * 1000
    odo = of_type(out, "ODOMETRY")[-1]
    assert (odo.frame_id, odo.child_frame_id) == (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_FRD)
    yaw = b.vehicle.state().yaw_rad
    # 1 m/s north seen from a body at heading `yaw`: forward cos(yaw), right -sin(yaw)
    np.testing.assert_allclose((odo.vx, odo.vy), (math.cos(yaw), -math.sin(yaw)), atol=0.05)


def test_param_the_plant_refuses_keeps_its_old_value():
    b = Bench()
    (v,) = of_type(b.set_param("MPC_XY_VEL_MAX", -3.0), "PARAM_VALUE")   # the kinematic plant wants > 0
    assert v.param_value == 12.0 and b.vehicle.params["MPC_XY_VEL_MAX"] == 12.0
