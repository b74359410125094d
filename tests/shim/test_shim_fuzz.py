"""Fuzzing the shim at the byte level (issue 9, item 6), on a vehicle hovering in OFFBOARD.

Input: random bytes; valid frames (MAVLink 1 and 2) with bits flipped, cut short, or glued together;
and structured hostile values (NaN, +inf, -inf, huge, negative) in every float field of every message
the shim handles, for COMMAND_LONG / COMMAND_INT every command it knows.

Properties: no exception escapes, no traceback is logged, every COMMAND_LONG/INT addressed to us gets
exactly one COMMAND_ACK, parameters stay inside their range (and a refused PARAM_SET leaves them as
they were), a rejected setpoint never extends the offboard stream, a stream never turns off from a bad
interval, and the vehicle keeps flying with a finite state and keeps answering.
"""

from __future__ import annotations

import contextlib
import logging
import math
import random
from collections.abc import Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, TICK_S, VEL_MASK, Bench, of_type

from etasmc_sitl.shim import FlightMode, ParamType
from etasmc_sitl.shim.ftp import FtpOpcode
from etasmc_sitl.shim.params import float_bytes_from_int

INF = math.inf
F32_MAX = 3.4028234663852886e38
HOSTILE = (NAN, INF, -INF, F32_MAX, -F32_MAX, 1e30, -1e30, -1.5, -1e6, -0.0, 1.4e-45)
INT_EXTREMES = {"int8": (-128, 127), "uint8": (0, 255), "int16": (-32768, 32767), "uint16": (0, 65535),
                "int32": (-(1 << 31), (1 << 31) - 1), "uint32": (0, (1 << 32) - 1),
                "int64": (-(1 << 63), (1 << 63) - 1), "uint64": (0, (1 << 64) - 1)}
LPOS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
HOME = mavlink.MAVLINK_MSG_ID_HOME_POSITION

# every command `commands.COMMAND_HANDLERS` knows, with a valid baseline (harmless for a vehicle hovering in
# OFFBOARD), plus unknown ones
COMMANDS: dict[int, tuple[float, ...]] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: (1, 0, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_NAV_TAKEOFF: (NAN,) * 7,
    mavlink.MAV_CMD_NAV_LAND: (0, 0, 0, NAN, NAN, NAN, NAN),
    mavlink.MAV_CMD_DO_SET_MODE: (mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: (LPOS, 1e5, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_REQUEST_MESSAGE: (HOME, 0, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (1, 0, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION: (1, 0, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_GET_HOME_POSITION: (0,) * 7,
    mavlink.MAV_CMD_INJECT_FAILURE: (mavlink.FAILURE_UNIT_SENSOR_GPS, mavlink.FAILURE_TYPE_OK, 0, 0, 0, 0, 0),
    mavlink.MAV_CMD_DO_SET_SERVO: (1, 1500, 0, 0, 0, 0, 0),          # unknown here: UNSUPPORTED
    0: (0,) * 7,
    65535: (0,) * 7,
}
SETPOINT_FIELDS = ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")
SETPOINT_BITS = dict(zip(SETPOINT_FIELDS, (0, 1, 2, 3, 4, 5, 6, 7, 8, 10, 11)))


@contextlib.contextmanager
def shim_log() -> Iterator[list[logging.LogRecord]]:
    """Every record the package logs meanwhile (Hypothesis cannot use the function-scoped caplog)."""
    records: list[logging.LogRecord] = []
    handler = logging.Handler(logging.DEBUG)
    handler.emit = records.append
    logger = logging.getLogger("etasmc_sitl")
    logger.addHandler(handler)
    try:
        yield records
    finally:
        logger.removeHandler(handler)


def assert_no_traceback(records: list[logging.LogRecord]) -> None:
    bad = [r for r in records if r.exc_info or "Traceback" in r.getMessage() or r.levelno >= logging.ERROR]
    assert not bad, [r.getMessage() for r in bad]


def flying_bench(**params: float) -> Bench:
    b = Bench(params={"COM_DISARM_PRFLT": -1.0, **params})
    b.arm_and_hover(alt_m=2.0)
    b.velocity(0, 0, 0)
    assert b.set_mode(FlightMode.OFFBOARD) == mavlink.MAV_RESULT_ACCEPTED
    b.run(0.2, every_tick=lambda: b.velocity(0, 0, 0))
    return b


def assert_params_in_range(b: Bench) -> None:
    for name in b.shim.params.names:
        spec, v = b.shim.params.spec(name), b.shim.params.get(name)
        assert math.isfinite(v) and spec.min_value <= v <= spec.max_value, (name, v)
        if spec.type is ParamType.INT32:
            assert v == int(v), (name, v)


def assert_flying_and_answering(b: Bench) -> None:
    b.run(0.3, every_tick=lambda: b.velocity(0, 0, 0))
    s = b.vehicle.state()
    assert all(math.isfinite(x) for x in (*s.pos_ned_m, *s.vel_ned_m_s, *s.quat_wxyz, *s.rates_frd_rad_s))
    assert b.shim.counters.handler_errors == 0
    assert b.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    (v,) = of_type(b.send(b.gcs.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1)), "PARAM_VALUE")
    assert v.param_id == "COM_OF_LOSS_T"
    assert_params_in_range(b)


def stream_intervals(b: Bench) -> dict[int, float]:
    return {k: s.interval_s for k, s in b.shim.streams.streams.items()}


def _variants(base: tuple[float, ...]) -> Iterator[tuple[int, tuple[float, ...]]]:
    for i in range(len(base)):
        for value in HOSTILE:
            yield i, base[:i] + (value,) + base[i + 1:]


def _is_bad_interval(x: float) -> bool:
    return not math.isfinite(x) or (x < 0.0 and x != -1.0)


# ------------------------------------------------------------------ structured: commands
@pytest.mark.parametrize("command", list(COMMANDS))
def test_hostile_values_in_every_command_field_get_exactly_one_ack(command):
    b = flying_bench(SYS_FAILURE_EN=1)
    with shim_log() as records:
        for use_int in (False, True):
            for i, p in _variants(COMMANDS[command]):
                if use_int and i in (4, 5):
                    continue                       # COMMAND_INT's x, y are integers: their extremes below
                before = stream_intervals(b)
                if use_int:
                    msg = b.gcs.command_int_encode(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, command, 0, 0, *p[:4],
                                                   0, 0, p[6])
                else:
                    msg = b.gcs.command_long_encode(1, 1, command, 0, *p)
                acks = of_type(b.send(msg), "COMMAND_ACK")
                assert len(acks) == 1 and acks[0].command == command, (command, i, p)
                assert (acks[0].target_system, acks[0].target_component) == (245, 190)
                if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and (_is_bad_interval(p[1]) or i == 0):
                    assert stream_intervals(b) == before, p        # a bad interval or id changes no stream
                if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
                    assert b.shim.armed                           # nothing hostile disarms it in the air
                b.velocity(0, 0, 0)
                b.run(TICK_S)
            for x, y in ((-(1 << 31), (1 << 31) - 1), ((1 << 31) - 1, -(1 << 31))):
                p = COMMANDS[command]
                out = b.send(b.gcs.command_int_encode(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, command, 0, 0, *p[:4],
                                                      x, y, p[6]))
                assert len(of_type(out, "COMMAND_ACK")) == 1
        assert_flying_and_answering(b)
    assert_no_traceback(records)


# ------------------------------------------------------------------ structured: setpoints
@pytest.mark.parametrize("mask", [VEL_MASK, 0x09F8, 0x09C0, 0x05C7, 0x0C38, 0x0000])
def test_hostile_values_in_every_setpoint_field(mask):
    b = flying_bench()
    with shim_log() as records:
        for field in SETPOINT_FIELDS:
            for value in HOSTILE:
                f = dict.fromkeys(SETPOINT_FIELDS, 0.0)
                f["z"] = -2.0
                f[field] = value
                last_rx, n = b.shim.commander._offboard.last_rx_s, len(b.vehicle.setpoints)
                b.run(TICK_S)
                b.send(b.gcs.set_position_target_local_ned_encode(
                    0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, *(f[k] for k in SETPOINT_FIELDS)))
                used = not mask & (1 << SETPOINT_BITS[field])
                if used and not math.isfinite(value):          # refused: no proof of life, not applied
                    assert b.shim.commander._offboard.last_rx_s == last_rx and len(b.vehicle.setpoints) == n
                else:
                    assert b.shim.commander._offboard.last_rx_s > last_rx
                b.velocity(0, 0, 0)                            # the stream itself stays alive
        # hostile integer fields too
        for frame in (0, 7, 255):
            for m in (0, 0xFFFF):
                b.send(b.gcs.set_position_target_local_ned_encode((1 << 32) - 1, 1, 1, frame, m, *[NAN] * 11))
        b.velocity(0, 0, 0)
        assert b.shim.mode is FlightMode.OFFBOARD
        assert_flying_and_answering(b)
    assert_no_traceback(records)


def test_a_stream_of_refused_setpoints_ends_offboard_after_com_of_loss_t():
    b = flying_bench(COM_OF_LOSS_T=0.5)
    last_good = b.vehicle.time_s
    rng = random.Random(5)
    for _ in range(100):
        f = {k: rng.choice(HOSTILE[:5]) if rng.random() < 0.5 else 1.0 for k in SETPOINT_FIELDS}
        f["vx"] = NAN                                          # always used by VEL_MASK
        b.send(b.gcs.set_position_target_local_ned_encode(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, VEL_MASK, *(f[k] for k in SETPOINT_FIELDS)))
        b.run(TICK_S)
        if b.shim.mode is not FlightMode.OFFBOARD:
            break
    assert b.shim.mode is FlightMode.AUTO_LOITER
    assert b.vehicle.time_s - last_good <= 0.5 + TICK_S + 1e-9


# ------------------------------------------------------------------ structured: parameters and the rest
def test_hostile_param_sets_never_leave_a_parameter_out_of_range():
    b = flying_bench()
    types = (mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT8,
             mavlink.MAV_PARAM_TYPE_REAL64, 0, 255)
    with shim_log() as records:
        for name in b.shim.params.names:
            if name in ("SYS_FAILURE_EN", "COM_OF_LOSS_T"):
                continue                   # valid values there would end the flight, hostile ones are below
            for value in HOSTILE + tuple(float_bytes_from_int(i) for i in (-1, 8, 1 << 30)):
                for ptype in types:
                    before = b.shim.params.get(name)
                    out = b.set_param(name, value, ptype)
                    (v,) = of_type(out, "PARAM_VALUE")
                    after = b.shim.params.get(name)
                    assert v.param_id == name and v.param_value == pytest.approx(b.shim.params.wire_value(name),
                                                                                  nan_ok=True)
                    assert after == before or b.shim.params.spec(name).min_value <= after
                    assert_params_in_range(b)
        for value in (v for v in HOSTILE if v not in (0.0, 1.4e-45)):     # -0.0 and 1.4e-45 (INT32 1) are valid
            for ptype in types:
                b.set_param("COM_OF_LOSS_T", value, ptype)
                b.set_param("SYS_FAILURE_EN", value, ptype)
            b.velocity(0, 0, 0)
        assert b.shim.params.get("COM_OF_LOSS_T") == 1.0 and b.shim.params.get("SYS_FAILURE_EN") == 0
        # names: unknown, empty, non-ASCII, no terminator
        for raw in (b"", b"\xff" * 16, b"NO_SUCH_PARAM_XY", b"COM_OF_LOSS_T\x00junk", bytes(range(1, 17))):
            b.send(b.gcs.param_set_encode(1, 1, raw, NAN, mavlink.MAV_PARAM_TYPE_REAL32))
            for index in (-32768, -1, 0, len(b.shim.params), 32767):
                assert len(of_type(b.send(b.gcs.param_request_read_encode(1, 1, raw, index)), "PARAM_VALUE")) <= 1
        assert_flying_and_answering(b)
    assert_no_traceback(records)


def test_hostile_integers_in_set_mode_timesync_ping_ftp_and_missions():
    b = flying_bench()
    g = b.gcs
    with shim_log() as records:
        for custom in (0, (1 << 32) - 1, 6 << 16, (4 << 16) | (0xFF << 24), 0xFF << 16):
            for base in (0, 1, 255):
                acks = of_type(b.send(g.set_mode_encode(1, base, custom)), "COMMAND_ACK")
                assert len(acks) == 1 and acks[0].command == mavlink.MAV_CMD_DO_SET_MODE
                b.send(g.set_mode_encode(1, 1, FlightMode.OFFBOARD.custom_mode))
                b.velocity(0, 0, 0)
        lo, hi = INT_EXTREMES["int64"]
        for tc1 in (0, lo, hi, -1):
            for ts1 in (lo, hi, 0):
                b.send(g.timesync_encode(tc1, ts1))
        for t in INT_EXTREMES["uint64"]:
            for seq in INT_EXTREMES["uint32"]:
                for target in ((0, 0), (255, 255), (1, 1)):
                    b.send(g.ping_encode(t, seq, *target))
        for opcode in (*FtpOpcode, 255, 16):
            for size in (0, 239, 255):
                for seq in (0, 65535):
                    payload = [seq & 0xFF, seq >> 8, 255, int(opcode), size, 255, 255, 255, 255, 255, 255, 255]
                    out = b.send(g.file_transfer_protocol_encode(255, 1, 1, payload + [0xFF] * 239))
                    assert len(out) == (0 if opcode in (FtpOpcode.ACK, FtpOpcode.NAK) else 1)
        # PX4's mission manager answers each at most once (a MISSION_REQUEST outside a download: not at all;
        # a refusal's STATUSTEXT is rate-limited)
        for mission_type in (0, 1, 2, 3, 254, 255):
            for count in (0, 1, 65535):
                assert len(b.send(g.mission_count_encode(1, 1, count, mission_type))) <= 1
            assert len(b.send(g.mission_request_list_encode(1, 1, mission_type))) <= 1
            assert len(b.send(g.mission_clear_all_encode(1, 1, mission_type))) <= 1
            for seq in (0, 65535):
                assert len(b.send(g.mission_request_int_encode(1, 1, seq, mission_type))) <= 1
                assert len(b.send(g.mission_request_encode(1, 1, seq, mission_type))) <= 1
                for value in HOSTILE:
                    b.send(g.mission_item_int_encode(1, 1, seq, 255, 65535, 255, 255, value, value, value, value,
                                                     lo >> 32, hi >> 32, value, mission_type))
                    b.send(g.mission_item_encode(1, 1, seq, 255, 65535, 255, 255, value, value, value, value,
                                                 value, value, value, mission_type))
            b.send(g.mission_ack_encode(1, 1, 255, mission_type))
            b.velocity(0, 0, 0)
        assert b.shim.mode is FlightMode.OFFBOARD
        assert_flying_and_answering(b)
    assert_no_traceback(records)


# ------------------------------------------------------------------ random: frames and bytes
def _float32() -> st.SearchStrategy[float]:
    return st.one_of(st.sampled_from(HOSTILE), st.floats(width=32, allow_nan=True, allow_infinity=True))


def _message(g: mavlink.MAVLink) -> st.SearchStrategy[Any]:
    f = _float32()
    cmd = st.sampled_from(list(COMMANDS))
    u8, i16 = st.integers(0, 255), st.integers(-32768, 32767)
    # commands that could legitimately end the flight (LAND, a forced disarm) are left to the
    # structured tests: here everything is fuzzed except what would make "keeps flying" untrue
    return st.one_of(
        st.builds(lambda c, p: g.command_long_encode(1, 1, c, 0, *p), cmd.filter(lambda c: c != mavlink.MAV_CMD_NAV_LAND),
                  st.tuples(*[f] * 7).filter(lambda p: not (math.isfinite(p[1]) and round(p[1]) == 21196))),
        st.builds(lambda c, p, x, y: g.command_int_encode(1, 1, 0, c, 0, 0, *p[:4], x, y, p[4]),
                  cmd.filter(lambda c: c != mavlink.MAV_CMD_NAV_LAND),
                  st.tuples(*[f] * 5).filter(lambda p: not (math.isfinite(p[1]) and round(p[1]) == 21196)),
                  st.integers(-(1 << 31), (1 << 31) - 1), st.integers(-(1 << 31), (1 << 31) - 1)),
        st.builds(lambda m, fr, p: g.set_position_target_local_ned_encode(0, 1, 1, fr, m, *p),
                  st.integers(0, 0xFFFF), st.sampled_from([1, 7, 8, 9, 0, 255]), st.tuples(*[f] * 11)),
        st.builds(lambda n, v, t: g.param_set_encode(1, 1, n.encode(), v, t),
                  st.sampled_from(["COM_OBL_RC_ACT", "COM_DISARM_LAND", "MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX",
                                   "SIM_BAT_MIN_PCT", "NAV_MC_ALT_RAD", "X"]), f, u8),
        st.builds(lambda n, i: g.param_request_read_encode(1, 1, n, i), st.binary(max_size=16), i16),
        st.builds(lambda t: g.param_request_list_encode(*t), st.tuples(u8, u8)),
        st.builds(lambda a, b: g.timesync_encode(a, b), st.integers(-(1 << 63), (1 << 63) - 1),
                  st.integers(-(1 << 63), (1 << 63) - 1)),
        st.builds(lambda p: g.file_transfer_protocol_encode(0, 1, 1, p), st.lists(u8, min_size=251, max_size=251)),
        st.builds(lambda t, c: g.mission_count_encode(1, 1, c, t), u8, st.integers(0, 65535)),
        st.builds(lambda t: g.mission_request_list_encode(1, 1, t), u8),
    )


def _mangle(frame: bytes, how: str, n: int) -> bytes:
    if how == "flip":
        out = bytearray(frame)
        i = n % len(out)
        out[i] ^= 1 << (n % 8)
        return bytes(out)
    if how == "cut":
        return frame[: n % len(frame)]
    return frame


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_random_messages_frames_and_bytes_never_break_the_vehicle(data):
    b = flying_bench()
    ack_counts: list[tuple[int, int]] = []
    with shim_log() as records:
        for _ in range(data.draw(st.integers(1, 12), label="datagrams")):
            kind = data.draw(st.sampled_from(["message", "v1", "flip", "cut", "glued", "bytes", "v2-junk"]))
            if kind == "bytes":
                datagram = data.draw(st.binary(max_size=300))
            elif kind == "v2-junk":
                datagram = b"\xfd" + data.draw(st.binary(max_size=280))
            else:
                msg = data.draw(_message(b.gcs))
                v1 = kind == "v1" and msg.get_msgId() < 256
                frame = b.frame(msg, mavlink1=v1)
                if kind in ("flip", "cut"):
                    datagram = _mangle(frame, kind, data.draw(st.integers(0, 10_000)))
                elif kind == "glued":
                    datagram = frame + data.draw(st.binary(max_size=40)) + b.frame(msg)
                else:
                    datagram = frame
                is_command = msg.get_msgId() in (mavlink.MAVLINK_MSG_ID_COMMAND_LONG, mavlink.MAVLINK_MSG_ID_COMMAND_INT)
                if is_command and kind in ("message", "v1"):
                    ack_counts.append((msg.command, len(of_type(b.send_bytes(datagram), "COMMAND_ACK"))))
                    datagram = b""
            if datagram:
                b.send_bytes(datagram)
            b.velocity(0, 0, 0)
            b.run(TICK_S)
        assert all(n == 1 for _, n in ack_counts), ack_counts
        assert_params_in_range(b)
        assert_flying_and_answering(b)
    assert_no_traceback(records)


def test_mavlink1_frames_are_handled_like_mavlink2():
    b = flying_bench()
    out = b.send_bytes(b.frame(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, NAN,
                                                         0, 0, 0, 0, 0, 0), mavlink1=True))
    assert [m.result for m in of_type(out, "COMMAND_ACK")] == [mavlink.MAV_RESULT_DENIED]
    last = b.shim.commander._offboard.last_rx_s
    b.run(TICK_S)
    b.send_bytes(b.frame(b.gcs.set_position_target_local_ned_encode(0, 1, 1, 1, VEL_MASK, 0, 0, 0, NAN, 0, 0,
                                                                     0, 0, 0, 0, 0), mavlink1=True))
    assert b.shim.commander._offboard.last_rx_s == last
    b.send_bytes(b.frame(b.gcs.set_position_target_local_ned_encode(0, 1, 1, 1, VEL_MASK, 0, 0, 0, 0.5, 0, 0,
                                                                     0, 0, 0, 0, 0), mavlink1=True))
    assert b.shim.commander._offboard.last_rx_s > last
