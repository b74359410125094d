"""Malformed input refused as PX4 refuses it (issue 9, item 6): command parameters, PARAM_SET, arming,
offboard setpoints; bounded bookkeeping and rate-limited logging of bad input."""

from __future__ import annotations

import json
import logging
import math

import pytest
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, TICK_S, Bench, of_type, raw_frame_v2, reassemble_statustexts

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim import FlightMode, ParamTable, Px4Shim, commands, offboard
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.params import SHIM_PARAMS, float_bytes_from_int, int_from_float_bytes
from etasmc_sitl.shim.px4 import MAX_IGNORED_TYPES, MAX_SETPOINT_SOURCES
from etasmc_sitl.shim.receiver import MESSAGE_HANDLERS

A, D = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED
U = mavlink.MAV_RESULT_UNSUPPORTED
INF = math.inf
LPOS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
INT32 = mavlink.MAV_PARAM_TYPE_INT32


def no_tracebacks(caplog) -> None:
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"


def enable_failure_injection(b: Bench) -> None:
    (v,) = of_type(b.set_param("SYS_FAILURE_EN", float_bytes_from_int(1), INT32), "PARAM_VALUE")
    assert int_from_float_bytes(v.param_value) == 1


# ------------------------------------------------------------------ 1. command parameters
@pytest.mark.parametrize("interval_us", [NAN, INF, -INF, -2.0, -0.5, -1e30])
def test_bad_message_interval_is_denied_and_the_stream_keeps_its_rate(interval_us, caplog):
    b = Bench()
    b.run(0.5)
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, interval_us).result == D
    assert abs(len(of_type(b.run(2.0), "LOCAL_POSITION_NED")) - 60) <= 1      # still 30 Hz
    no_tracebacks(caplog)


@pytest.mark.parametrize("msg_id", [NAN, INF, -INF, -1.0, 32.5, float(1 << 24), 1e30])
def test_bad_message_id_is_denied_in_set_message_interval_and_request_message(msg_id, caplog):
    b = Bench()
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e5).result == D
    assert b.command(mavlink.MAV_CMD_REQUEST_MESSAGE, msg_id).result == D
    assert b.shim.counters.rx_refused == 2
    no_tracebacks(caplog)


def test_message_interval_minus_one_disables_zero_restores_the_default():
    b = Bench()
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, -1).result == A
    assert of_type(b.run(1.0), "LOCAL_POSITION_NED") == []
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 0).result == A
    assert abs(len(of_type(b.run(2.0), "LOCAL_POSITION_NED")) - 60) <= 1


# (command, params, why) for every command `commands.COMMAND_HANDLERS` knows and every float field it reads
MALFORMED = [
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (2,), "arm is 0 or 1"),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (-1,), "arm is 0 or 1"),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (NAN,), "arm is 0 or 1"),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,), "arm is 0 or 1"),
    (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (INF, 21196), "arm is 0 or 1, even forced"),
    (mavlink.MAV_CMD_NAV_TAKEOFF, (NAN,) * 6 + (INF,), "altitude inf"),
    (mavlink.MAV_CMD_NAV_TAKEOFF, (NAN,) * 6 + (-INF,), "altitude -inf"),
    (mavlink.MAV_CMD_DO_SET_MODE, (NAN, 4, 3), "base mode NaN"),
    (mavlink.MAV_CMD_DO_SET_MODE, (1, NAN, 3), "main mode NaN"),
    (mavlink.MAV_CMD_DO_SET_MODE, (1, 4, INF), "sub mode inf"),
    (mavlink.MAV_CMD_DO_SET_MODE, (1, 4.5, 3), "main mode not whole"),
    (mavlink.MAV_CMD_DO_SET_MODE, (1, 4, -3), "sub mode negative"),
    (mavlink.MAV_CMD_DO_SET_MODE, (257, 4, 3), "base mode > 255"),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (LPOS, NAN), "interval NaN"),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (NAN, 1e5), "message id NaN"),
    (mavlink.MAV_CMD_REQUEST_MESSAGE, (INF,), "message id inf"),
    (mavlink.MAV_CMD_INJECT_FAILURE, (NAN, mavlink.FAILURE_TYPE_OFF), "unit NaN"),
    (mavlink.MAV_CMD_INJECT_FAILURE, (mavlink.FAILURE_UNIT_SENSOR_GPS, INF), "type inf"),
    (mavlink.MAV_CMD_INJECT_FAILURE, (mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_TYPE_OFF, NAN), "instance"),
    (mavlink.MAV_CMD_INJECT_FAILURE, (mavlink.FAILURE_UNIT_SENSOR_GPS, 1.5), "type not whole"),
]


@pytest.mark.parametrize("command, params, why", MALFORMED, ids=[f"{c}-{w}" for c, _, w in MALFORMED])
def test_malformed_parameter_of_a_known_command_is_denied_and_changes_nothing(command, params, why, caplog):
    b = Bench()
    enable_failure_injection(b)
    b.run(0.1)
    mode, armed = b.shim.mode, b.shim.armed
    assert b.command(command, *params).result == D, why
    # the same through COMMAND_INT (param5/6 are x/y integers there; param7 is z)
    p = list(params) + [0.0] * (7 - len(params))
    out = b.send(b.gcs.command_int_encode(1, 1, mavlink.MAV_FRAME_GLOBAL, command, 0, 0, *p[:4], 0, 0, p[6]))
    (ack,) = of_type(out, "COMMAND_ACK")
    assert ack.result == D, why
    b.run(0.5)
    assert (b.shim.mode, b.shim.armed) == (mode, armed)
    assert not b.shim.commander.failed and not b.shim.battery.forced_empty
    assert b.shim.counters.rx_refused == 2 and b.shim.counters.handler_errors == 0
    no_tracebacks(caplog)


@pytest.mark.parametrize("command, params", [
    (mavlink.MAV_CMD_NAV_LAND, (NAN,) * 7),
    (mavlink.MAV_CMD_NAV_TAKEOFF, (NAN,) * 7),                        # NaN altitude: MIS_TAKEOFF_ALT
    (mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, (NAN,) * 7),
    (mavlink.MAV_CMD_GET_HOME_POSITION, (INF,) * 7),
    (mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, (NAN,) * 7),
    (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, (LPOS, 1e5, NAN, INF, NAN, NAN, NAN)),   # params 3-7 unread
])
def test_fields_a_command_does_not_read_are_not_checked(command, params):
    b = Bench()
    assert b.command(command, *params).result == A


def test_unknown_command_is_unsupported_whatever_its_parameters():
    b = Bench()
    assert b.command(mavlink.MAV_CMD_DO_SET_SERVO, NAN, INF, -INF).result == U
    assert b.shim.counters.rx_refused == 0


# ------------------------------------------------------------------ 2. PARAM_SET
@pytest.mark.parametrize("name, wire, ptype", [
    ("COM_OBL_RC_ACT", NAN, INT32),                         # NaN's bytes as an INT32: 2143289344
    ("COM_OBL_RC_ACT", float_bytes_from_int(8), INT32),     # out of 0..7
    ("COM_OBL_RC_ACT", float_bytes_from_int(-1), INT32),
    ("COM_OBL_RC_ACT", 4.0, INT32),                          # a float where the bytes of an int belong
    ("COM_OBL_RC_ACT", float_bytes_from_int(4), mavlink.MAV_PARAM_TYPE_REAL32),   # wrong type
    ("COM_OF_LOSS_T", NAN, mavlink.MAV_PARAM_TYPE_REAL32),
    ("COM_OF_LOSS_T", INF, mavlink.MAV_PARAM_TYPE_REAL32),
    ("COM_OF_LOSS_T", -1.0, mavlink.MAV_PARAM_TYPE_REAL32),
    ("COM_OF_LOSS_T", 61.0, mavlink.MAV_PARAM_TYPE_REAL32),
    ("COM_OF_LOSS_T", 0.5, INT32),                           # wrong type
    ("COM_OF_LOSS_T", 0.5, mavlink.MAV_PARAM_TYPE_UINT8),    # wrong type
    ("MPC_XY_VEL_MAX", 25.0, mavlink.MAV_PARAM_TYPE_REAL32),  # the plant's documented range is 0..20
    ("MPC_XY_VEL_MAX", NAN, mavlink.MAV_PARAM_TYPE_REAL32),
])
def test_refused_param_set_is_echoed_with_the_old_value(name, wire, ptype, caplog):
    b = Bench()
    before = b.shim.params.get(name)
    vehicle_before = dict(b.vehicle.params)
    (v,) = of_type(b.set_param(name, wire, ptype), "PARAM_VALUE")
    assert v.param_id == name
    assert b.shim.params.get(name) == before
    assert v.param_value == b.shim.params.wire_value(name)    # the old value, as PX4 echoes a refusal
    assert b.vehicle.params == vehicle_before
    assert b.shim.counters.rx_refused == 1
    texts = reassemble_statustexts(b.inbox)
    assert len(texts) == 1 and texts[0].startswith(f"Param {name} refused: parameter {name}"), texts
    no_tracebacks(caplog)


def test_nan_com_obl_rc_act_does_not_become_disarm_on_offboard_loss():
    b = Bench()
    b.set_param("COM_OBL_RC_ACT", NAN, INT32)
    assert int(b.shim.params.get("COM_OBL_RC_ACT")) == 5        # Hold, not 7 (disarm)


def test_param_table_set_raises_with_name_value_and_range():
    t = ParamTable(SHIM_PARAMS)
    with pytest.raises(ConfigError, match=r"COM_OBL_RC_ACT: value 8\.0 out of range; accepted: a whole number in \[0, 7\]"):
        t.set("COM_OBL_RC_ACT", 8)
    with pytest.raises(ConfigError, match=r"COM_OBL_RC_ACT: value 4\.5 is not a whole number.*\[0, 7\]"):
        t.set("COM_OBL_RC_ACT", 4.5)
    with pytest.raises(ConfigError, match=r"COM_OF_LOSS_T: value nan is not finite.*\[0, 60\]"):
        t.set("COM_OF_LOSS_T", NAN)
    with pytest.raises(ConfigError, match=r"COM_OF_LOSS_T: value 1000\.0 out of range.*\[0, 60\]"):
        t.set("COM_OF_LOSS_T", 1000)
    with pytest.raises(ConfigError, match=r"COM_OBL_RC_ACT is INT32 .*MAV_PARAM_TYPE 9"):
        t.from_wire("COM_OBL_RC_ACT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert t.get("COM_OBL_RC_ACT") == 5 and t.get("COM_OF_LOSS_T") == 1.0
    assert t.set("COM_OF_LOSS_T", 60) == 60.0


def test_out_of_range_overrides_and_vehicle_values_are_config_errors():
    with pytest.raises(ConfigError, match=r"COM_OF_LOSS_T: value 100\.0 out of range"):
        Bench(params={"COM_OF_LOSS_T": 100.0})
    # a vehicle reporting 30 m/s where the PARAM table documents 0..20: refused, not clamped to 20 (the
    # kinematic vehicle itself now checks the same definition and refuses 30 m/s at construction)
    class Fast(KinematicVehicle):
        @property
        def params(self) -> dict[str, float]:
            return {**super().params, "MPC_XY_VEL_MAX": 30.0}

    with pytest.raises(ConfigError, match=r"vehicle parameter MPC_XY_VEL_MAX = 30\.0 is outside its documented range"):
        Px4Shim(Fast(), sysid=1)
    with pytest.raises(ConfigError, match=r"MPC_XY_VEL_MAX: value 30\.0 out of range"):
        KinematicVehicle(params={"MPC_XY_VEL_MAX": 30.0})


def test_set_param_raises_when_the_vehicle_refuses_and_keeps_the_old_value():
    b = Bench()
    with pytest.raises(Exception, match="MPC_XY_VEL_MAX"):
        b.shim.set_param("MPC_XY_VEL_MAX", 0.0)        # in the documented range, refused by the plant
    assert b.shim.params.get("MPC_XY_VEL_MAX") == 12.0 and b.vehicle.params["MPC_XY_VEL_MAX"] == 12.0


def test_param_refusal_statustext_and_log_are_rate_limited(caplog):
    caplog.set_level(logging.WARNING)
    b = Bench()
    for _ in range(20):
        b.set_param("COM_OF_LOSS_T", NAN)
    assert len(reassemble_statustexts(b.inbox)) == 1
    assert len([r for r in caplog.records if "PARAM_SET refused" in r.getMessage()]) == 1
    b.wall_s += 10.0
    b.set_param("COM_OF_LOSS_T", NAN)
    assert len(reassemble_statustexts(b.inbox)) == 2
    lines = [r.getMessage() for r in caplog.records if "PARAM_SET refused" in r.getMessage()]
    assert len(lines) == 2 and "20 in the last 10 s" in lines[1], lines
    assert b.shim.counters.rx_refused == 21


# ------------------------------------------------------------------ 3. arming
@pytest.mark.parametrize("param1", [2.0, -1.0, NAN, 0.5, 65536.0])
def test_arm_disarm_param1_other_than_0_or_1_is_denied(param1):
    b = Bench()
    ack = b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, param1)
    assert ack.result == D and not b.shim.armed
    assert f"Unsupported ARM_DISARM param: {param1:.3f}" in reassemble_statustexts(b.inbox)
    b.arm_and_hover()
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, param1).result == D
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, param1, 21196).result == D
    b.run(0.5)
    assert b.shim.armed and not b.vehicle.state().landed


@pytest.mark.parametrize("param2", [NAN, 21195.0, 21197.0, -21196.0, INF, 0.0, 1.0])
def test_only_21196_forces_a_disarm_in_the_air(param2):
    b = Bench()
    b.arm_and_hover()
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, param2).result == D
    assert b.shim.armed
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196).result == A
    assert not b.shim.armed


def test_nan_param2_arms_normally_and_21196_skips_the_checks():
    b = Bench()
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, NAN).result == A
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    enable_failure_injection(b)
    b.command(mavlink.MAV_CMD_INJECT_FAILURE, mavlink.FAILURE_UNIT_SENSOR_BARO, mavlink.FAILURE_TYPE_OFF)
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, NAN).result == D
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196).result == A


# ------------------------------------------------------------------ 4. offboard setpoints
VEL, POS, YAW_ONLY = 0x09C7, 0x09F8, 0x0DFF & ~(1 << 10)
SETPOINT_FIELDS = ["x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate"]


def _setpoint(b: Bench, mask: int, **values: float):
    f = {name: 0.0 for name in SETPOINT_FIELDS}
    f.update(values)
    return b.gcs.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, f["x"], f["y"], f["z"], f["vx"], f["vy"], f["vz"],
        f["afx"], f["afy"], f["afz"], f["yaw"], f["yaw_rate"])


@pytest.mark.parametrize("mask, field", [(VEL, "vx"), (VEL, "vy"), (VEL, "vz"), (VEL, "yaw"), (POS, "x"),
                                         (POS, "y"), (POS, "z"), (0x05C7, "yaw_rate"), (0x0907, "afx"),
                                         (YAW_ONLY, "yaw")])
@pytest.mark.parametrize("bad", [NAN, INF, -INF])
def test_setpoint_with_a_non_finite_used_field_does_not_keep_offboard_alive(mask, field, bad, caplog):
    b = Bench(params={"COM_OF_LOSS_T": 0.5})
    b.arm_and_hover()
    b.velocity(0, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    b.run(0.3, every_tick=lambda: b.velocity(0, 0, 0))
    last_good, n = b.vehicle.time_s, len(b.vehicle.setpoints)
    bad_msg = _setpoint(b, mask, **{field: bad})
    left = None
    for _ in range(100):
        b.send(bad_msg)
        b.run(TICK_S)
        if b.shim.mode is not FlightMode.OFFBOARD:
            left = b.vehicle.time_s
            break
    assert left is not None and left - last_good <= 0.5 + TICK_S + 1e-9
    assert len(b.vehicle.setpoints) == n                # none of them applied
    assert b.shim.counters.rx_refused >= 50
    no_tracebacks(caplog)


def test_nan_in_an_ignored_field_does_not_matter():
    b = Bench()
    b.send(_setpoint(b, VEL, x=NAN, y=NAN, z=INF, afx=NAN, yaw_rate=NAN))   # all masked out by 0x09C7
    assert b.shim.offboard_available() and b.shim.counters.setpoints == 1


def test_only_nan_setpoints_never_make_offboard_available():
    b = Bench()
    for field in SETPOINT_FIELDS:
        b.send(_setpoint(b, 0, **{field: NAN}))
    assert b.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    assert b.shim.counters.setpoints == 0 and b.shim.counters.rx_refused == len(SETPOINT_FIELDS)


def test_huge_setpoints_are_passed_on_not_clamped_and_the_plant_limits_speed():
    b = Bench()
    b.arm_and_hover()
    b.velocity(0, 0, 0)
    b.set_mode(FlightMode.OFFBOARD)
    b.velocity(3e38, 0, 0)
    assert b.vehicle.setpoints[-1].vel_ned_m_s == (pytest.approx(3e38, rel=1e-6), 0.0, 0.0)
    b.run(3.0, every_tick=lambda: b.velocity(3e38, -3e38, 0))
    st = b.vehicle.state()
    assert all(math.isfinite(v) for v in (*st.pos_ned_m, *st.vel_ned_m_s))
    assert math.hypot(st.vel_ned_m_s[0], st.vel_ned_m_s[1]) <= 12.0 + 1e-6      # MPC_XY_VEL_MAX


# ------------------------------------------------------------------ 7. bounded bookkeeping
HANDLED = set(MESSAGE_HANDLERS)        # the receiver's table (commands, params, setpoints, log protocol...)


def test_ignored_types_hold_at_most_32_names_then_other():
    b = Bench()
    ids = [i for i, cls in sorted(mavlink.mavlink_map.items())
           if i not in HANDLED and not cls.msgname.startswith("MISSION")][:100]
    for i in ids:
        cls = mavlink.mavlink_map[i]
        b.send_bytes(raw_frame_v2(i, b"\x00", cls.crc_extra))
    ignored = b.shim.ignored_types
    assert len(ignored) == MAX_IGNORED_TYPES + 1 and ignored["other"] == len(ids) - MAX_IGNORED_TYPES
    assert sum(ignored.values()) == len(ids) == b.shim.counters.rx_ignored
    # ids outside the dialect are undecodable, not 'ignored types'
    for i in range(20000, 20200):
        b.send_bytes(raw_frame_v2(i, b"\x01\x02", 0))
    assert len(ignored) == MAX_IGNORED_TYPES + 1 and b.shim.counters.rx_bad == 200


def test_setpoint_sources_keep_the_16_most_recent():
    b = Bench()
    for src in range(1, 41):
        gcs = mavlink.MAVLink(None, srcSystem=src, srcComponent=190)
        for _ in range(src % 3 + 1):
            b.shim.receive(_setpoint(b, VEL).pack(gcs), b.wall_s)
    sources = b.shim.setpoint_sources
    assert len(sources) == MAX_SETPOINT_SOURCES
    assert sorted(sources) == [(s, 190) for s in range(41 - MAX_SETPOINT_SOURCES, 41)]
    assert sources[(40, 190)]["count"] == 40 % 3 + 1
    b.shim.receive(_setpoint(b, VEL).pack(mavlink.MAVLink(None, srcSystem=24, srcComponent=190)), b.wall_s)
    assert (24, 190) in sources and (25, 190) not in sources and len(sources) == MAX_SETPOINT_SOURCES


# ------------------------------------------------------------------ 8. rate-limited logging
def test_each_kind_of_bad_input_is_logged_once_then_once_per_10_s_with_a_count(caplog):
    caplog.set_level(logging.WARNING)
    b = Bench()
    bad_frame = bytearray(b.frame(b.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)))
    bad_frame[-1] ^= 0xFF
    for _ in range(50):
        b.send_bytes(bytes(bad_frame))
        b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, NAN, 0, 0, 0, 0, 0, 0))
        b.send(_setpoint(b, VEL, vx=NAN))
        b.wall_s += 0.1
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 3, lines
    assert {BadInput.UNDECODABLE.value, BadInput.COMMAND_PARAM.value, BadInput.SETPOINT.value} == {
        next(k.value for k in BadInput if k.value in line) for line in lines}
    b.wall_s += 10.0
    b.send_bytes(bytes(bad_frame))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 4 and "50 in the last" in lines[-1], lines[-1]
    assert all(r.levelno == logging.WARNING for r in caplog.records)
    no_tracebacks(caplog)
    assert b.shim.bad_input.counts == {"undecodable": 51, "command_param": 50, "setpoint": 50}


def test_an_internal_error_is_a_counter_and_a_line_not_a_traceback(caplog, monkeypatch):
    b = Bench()

    def broken(*_a, **_k):
        raise RuntimeError("boom")

    monkeypatch.setitem(commands.COMMAND_HANDLERS, mavlink.MAV_CMD_DO_SET_MODE, broken)
    for _ in range(5):
        ack = b.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 4, 6)    # still exactly one ACK, FAILED
        assert ack.result == mavlink.MAV_RESULT_FAILED
    monkeypatch.setattr(offboard, "setpoint_from", broken)
    b.velocity(1, 0, 0)
    assert b.shim.counters.handler_errors == 6
    assert len([r for r in caplog.records if "boom" in r.getMessage()]) == 1
    no_tracebacks(caplog)


# ------------------------------------------------------------------ 10. hooks for the simulator's stop record
def test_command_log_and_setpoint_sources_are_json_ready():
    b = Bench()
    b.run(0.5)
    b.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    b.send(b.gcs.command_int_encode(1, 1, 0, mavlink.MAV_CMD_DO_SET_SERVO, 0, 0, 1, 1500, 0, 0, 0, 0, 0))
    b.send(b.gcs.set_mode_encode(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, FlightMode.AUTO_LAND.custom_mode))
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 2)
    b.velocity(0, 0, 0)
    log = list(b.shim.command_log)
    assert [(e["command"], e["result"]) for e in log] == [
        (mavlink.MAV_CMD_REQUEST_MESSAGE, A), (mavlink.MAV_CMD_DO_SET_SERVO, U), (mavlink.MAV_CMD_DO_SET_MODE, A),
        (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, D)]
    assert all((e["src_system"], e["src_component"]) == (245, 190) for e in log)
    assert log[0]["time_s"] == pytest.approx(0.5) and isinstance(log[0]["time_s"], float)
    assert log[0]["wall_s"] == b.wall_s        # the arrival's wall clock, as the simulator handed it over
    assert b.shim.setpoint_sources == {(245, 190): {"count": 1, "last_time_s": pytest.approx(0.5),
                                                    "last_wall_s": b.wall_s}}
    json.dumps(log)
    json.dumps(list(b.shim.setpoint_sources.values()))
    record = json.loads(json.dumps(b.shim.input_record()))
    assert record["setpoint_sources"] == [{"src_system": 245, "src_component": 190, "count": 1,
                                           "last_time_s": pytest.approx(0.5), "last_wall_s": b.wall_s}]
    assert record["bad_input"] == {"command_param": 1}
    for _ in range(300):
        b.command(mavlink.MAV_CMD_GET_HOME_POSITION)
    assert len(b.shim.command_log) == 256 and b.shim.command_log.maxlen == 256
