"""Issue 24 with pymavlink, a QGroundControl-style probe of `etasmc-sitl sim`: the parameters QGroundControl
reads at connection, REQUEST_MESSAGE's answers, the streams PX4 adds for a ground station, calibration,
and SET_MESSAGE_INTERVAL taking effect at once whatever the interval before (issue item 8)."""

from __future__ import annotations

import time
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development
from sim_harness import RawClient, running_sim

from etasmc_sitl.shim.params import int_from_float_bytes

pytestmark = pytest.mark.timeout(90)
A = mavlink.MAV_RESULT_ACCEPTED
LPOS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def _ask(c: RawClient, msg_id: int, name: str | None, param2: float = 0.0) -> tuple[Any, list[Any]]:
    """REQUEST_MESSAGE `msg_id`: its COMMAND_ACK and the messages named `name` that came with or after it
    (the answer shares the ACK's datagram)."""
    c.send(c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, param2, 0, 0, 0, 0, 0))
    ack, got = None, []
    for msgs in c.datagrams(3.0):
        for m in msgs:
            if m.get_type() == "COMMAND_ACK" and m.command == mavlink.MAV_CMD_REQUEST_MESSAGE:
                ack = m
            elif ack is not None and m.get_type() == name:
                got.append(m)
        if ack is not None and (name is None or got):
            break
    assert ack is not None, f"no COMMAND_ACK for REQUEST_MESSAGE {msg_id}"
    return ack, got


def _count(c: RawClient, name: str, wall_s: float) -> int:
    n = 0
    for msgs in c.datagrams(wall_s):
        n += sum(m.get_type() == name for m in msgs)
    return n


def test_set_message_interval_takes_effect_at_once_after_1e30_us():
    """LOCAL_POSITION_NED off by a 1e30 us interval, then back to its default (0) and to 33 333 us: the
    next message comes at the next update, not after the old interval (shim/streams.py kept the old
    next-due time: 0 Hz for good). At speed 1, 30 Hz."""
    with running_sim(1, "--speed", "1") as sim, RawClient(sim.vehicle_port(0)) as c:
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 10.0, "the stream")
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 1e30).result == A
        c.wait_for(lambda m: m.get_type() == "HEARTBEAT", 3.0, "a heartbeat")     # past what was in flight
        assert _count(c, "LOCAL_POSITION_NED", 1.0) == 0
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 0).result == A
        t0 = time.monotonic()
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "LOCAL_POSITION_NED again")
        assert time.monotonic() - t0 < 1.0                   # at once (3.5 s before the fix after 5e6 us)
        assert 10 <= _count(c, "LOCAL_POSITION_NED", 1.0) <= 45       # back at its 30 Hz (a loaded machine: fewer)
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 5e6).result == A    # the second case
        assert c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 33_333).result == A
        t0 = time.monotonic()
        c.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "LOCAL_POSITION_NED at 30 Hz")
        assert time.monotonic() - t0 < 1.0


def test_qgroundcontrol_connection_probe(monkeypatch):
    """The parameters QGroundControl reads (PX4's names, types and values), AUTOPILOT_VERSION's capabilities,
    REQUEST_MESSAGE answered for everything the issue lists, the ground-station streams present, and
    PREFLIGHT_CALIBRATION answered as PX4's calibration reports itself."""
    for msg_id, cls in ((development.MAVLINK_MSG_ID_CURRENT_MODE, development.MAVLink_current_mode_message),
                        (development.MAVLINK_MSG_ID_AVAILABLE_MODES, development.MAVLink_available_modes_message)):
        monkeypatch.setitem(mavlink.mavlink_map, msg_id, cls)
    with running_sim(1, "--speed", "4") as sim, RawClient(sim.vehicle_port(0)) as c:
        c.send(c.mav.param_request_list_encode(1, 1))
        params: dict[str, tuple[float, int]] = {}
        count = None
        for msgs in c.datagrams(10.0):
            for m in msgs:
                if m.get_type() == "PARAM_VALUE":
                    params[m.param_id] = (m.param_value, m.param_type)
                    count = m.param_count
            if count is not None and len(params) == count:
                break
        assert count is not None and len(params) == count
        ints = {k: int_from_float_bytes(v) for k, (v, t) in params.items() if t == mavlink.MAV_PARAM_TYPE_INT32}
        assert ints["SYS_AUTOSTART"] == 4052 and ints["MAV_TYPE"] == mavlink.MAV_TYPE_QUADROTOR
        assert ints["SYS_HITL"] == 0 and ints["BAT1_N_CELLS"] == 4 and ints["COM_RC_IN_MODE"] == 3
        assert ints["CAL_ACC0_ID"] != 0 and ints["CAL_GYRO0_ID"] != 0 and ints["CAL_MAG0_ID"] != 0
        assert ints["GF_ACTION"] == 2 and ints["NAV_RCL_ACT"] == 2
        assert params["RTL_RETURN_ALT"] == (60.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert params["NAV_ACC_RAD"] == (10.0, mavlink.MAV_PARAM_TYPE_REAL32)

        _ack, (av, *_) = _ask(c, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
        for cap in (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT, mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY, mavlink.MAV_PROTOCOL_CAPABILITY_FTP,
                    mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET):
            assert av.capabilities & cap, cap
        answers = {mavlink.MAVLINK_MSG_ID_FLIGHT_INFORMATION: "FLIGHT_INFORMATION",
                   mavlink.MAVLINK_MSG_ID_STORAGE_INFORMATION: "STORAGE_INFORMATION",
                   mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: "ESTIMATOR_STATUS",
                   mavlink.MAVLINK_MSG_ID_VIBRATION: "VIBRATION",
                   mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: "SERVO_OUTPUT_RAW",
                   mavlink.MAVLINK_MSG_ID_RC_CHANNELS: "RC_CHANNELS",
                   development.MAVLINK_MSG_ID_CURRENT_MODE: "CURRENT_MODE",
                   development.MAVLINK_MSG_ID_AVAILABLE_MODES: "AVAILABLE_MODES"}
        for msg_id, name in answers.items():
            ack, got = _ask(c, msg_id, name)
            assert ack.result == A and got, name
        for msg_id in (395, 397):            # COMPONENT_INFORMATION, COMPONENT_METADATA: not in this dialect
            assert _ask(c, msg_id, None)[0].result == A
        # AVAILABLE_MODES lists every mode, numbered 1..n of n
        ack, got = _ask(c, development.MAVLINK_MSG_ID_AVAILABLE_MODES, "AVAILABLE_MODES", 0)
        modes = {m.mode_index: (m.number_modes, m.mode_name, m.custom_mode) for m in got}
        names = {v[1] for v in modes.values()}
        assert {"Position", "Altitude", "Mission", "Hold", "Return", "Offboard"} <= names, modes
        assert sorted(modes) == list(range(1, len(modes) + 1))
        # the ground-station streams (PX4's normal-link rates: 0.1 to 5 Hz; the setpoints' while flying)
        assert c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A
        nan = float("nan")
        assert c.command(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan).result == A
        wanted = {"ALTITUDE", "ESTIMATOR_STATUS", "VIBRATION", "SERVO_OUTPUT_RAW", "RC_CHANNELS",
                  "ATTITUDE_TARGET", "POSITION_TARGET_LOCAL_NED", "MISSION_CURRENT"}
        seen = set()
        for msgs in c.datagrams(15.0):
            seen |= {m.get_type() for m in msgs}
            if wanted <= seen:
                break
        assert wanted <= seen, wanted - seen
        # gyro calibration, as PX4's routine reports it (on the ground, disarmed)
        c.send(c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, 0, 0, 0, 0, 0))
        c.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED,
                   20.0, "landed and disarmed")
        c.send(c.mav.command_long_encode(1, 1, mavlink.MAV_CMD_PREFLIGHT_CALIBRATION, 0, 1, 0, 0, 0, 0, 0, 0))
        texts = []
        for msgs in c.datagrams(3.0):
            texts += [m.text for m in msgs if m.get_type() == "STATUSTEXT"]
            if "[cal] calibration done: gyro" in texts:
                break
        assert texts[:3] == ["[cal] calibration started: 2 gyro", "[cal] progress <100>",
                             "[cal] calibration done: gyro"], texts
