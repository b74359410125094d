"""The geofence (shim/geofence.py and GF_ACTION in the commander), SET_MESSAGE_INTERVAL's immediate effect,
the battery parameters, REQUEST_MESSAGE's additions and the new message definitions, byte by byte."""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development
from shim_bench import Bench, of_type, reassemble_statustexts
from test_missions import FENCE, item, upload

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.shim import FlightMode
from etasmc_sitl.shim.geofence import Circle, Polygon
from etasmc_sitl.shim.messages import crc_extra
from etasmc_sitl.shim.params import float_bytes_from_int
from etasmc_sitl.shim.streams import StreamScheduler

A = mavlink.MAV_RESULT_ACCEPTED
LPOS = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
INCL_POLY, EXCL_CIRCLE = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)


def test_polygon_and_circle_geometry():
    square = Polygon(((10, -10), (10, 10), (-10, 10), (-10, -10)), True)
    assert square.contains((0, 0)) and square.contains((9.9, 9.9)) and not square.contains((10.1, 0))
    concave = Polygon(((0, 0), (10, 0), (10, 10), (5, 2), (0, 10)), True)
    assert concave.contains((8, 3)) and not concave.contains((5, 8))
    assert Circle((0, 5), 2.0, False).contains((0, 6.5)) and not Circle((0, 5), 2.0, False).contains((0, 7.5))


def _fenced(b: Bench) -> None:
    plan = [item(b, i, INCL_POLY, n, e, 0.0, p1=4.0, mission_type=FENCE)
            for i, (n, e) in enumerate([(10, -10), (10, 10), (-10, 10), (-10, -10)])]
    plan.append(item(b, 4, EXCL_CIRCLE, 0.0, 6.0, 0.0, p1=2.0, mission_type=FENCE))
    assert upload(b, plan, FENCE) == mavlink.MAV_MISSION_ACCEPTED


@pytest.mark.parametrize("gf_action, mode, armed", [(2, FlightMode.AUTO_LOITER, True), (5, FlightMode.AUTO_LAND, True),
                                                    (4, FlightMode.OFFBOARD, False), (1, FlightMode.OFFBOARD, True),
                                                    (0, FlightMode.OFFBOARD, True)])
def test_gf_action_on_crossing_the_fence(gf_action, mode, armed):
    b = Bench(params={"GF_ACTION": gf_action})
    _fenced(b)
    b.arm_and_hover(3.0)
    b.velocity(3.0, 0.0, 0.0)
    assert b.set_mode(FlightMode.OFFBOARD) == A
    b.run(5.0, every_tick=lambda: b.velocity(3.0, 0.0, 0.0))
    assert b.shim.mode is mode and b.vehicle.state().armed is armed
    texts = " ".join(reassemble_statustexts(b.inbox))
    assert ("Geofence breached (outside the geofence)" in texts) is (gf_action != 0)


def test_exclusion_zone_and_max_distances_breach_too_and_arming_outside_is_denied():
    b = Bench(params={"GF_MAX_VER_DIST": 4.0})
    _fenced(b)
    b.arm_and_hover(3.0)
    b.velocity(0.0, 3.0, 0.0)
    b.set_mode(FlightMode.OFFBOARD)
    b.run(3.0, every_tick=lambda: b.velocity(0.0, 3.0, 0.0))
    assert b.shim.mode is FlightMode.AUTO_LOITER                             # into the no-fly circle
    assert "inside an exclusion zone" in " ".join(reassemble_statustexts(b.inbox))
    b = Bench(params={"GF_MAX_VER_DIST": 4.0})
    b.arm_and_hover(3.0)
    b.velocity(0.0, 0.0, -1.0)
    b.set_mode(FlightMode.OFFBOARD)
    b.run(3.0, every_tick=lambda: b.velocity(0.0, 0.0, -1.0))
    assert b.shim.mode is FlightMode.AUTO_LOITER and b.vehicle.state().pos_ned_m[2] > -4.3
    # a vehicle standing in an exclusion zone may not arm (PX4's geofence arming check)
    b = Bench()
    assert upload(b, [item(b, 0, EXCL_CIRCLE, 0.0, 0.0, 0.0, p1=2.0, mission_type=FENCE)], FENCE) == 0
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_DENIED
    assert "Preflight Fail: Vehicle outside geofence" in reassemble_statustexts(b.inbox)


def test_set_message_interval_is_at_once_whatever_the_old_interval():
    s = StreamScheduler({LPOS: 30.0})
    assert s.due(0.0) == [LPOS]
    s.set_rate(LPOS, 1e6 / 1e30)                      # 1e30 us
    assert not any(s.due(0.01 * i) for i in range(1, 200))
    s.set_rate(LPOS, 30.0)                            # default again: due at once (the last one was 2 s ago)
    assert s.due(2.0) == [LPOS] and sum(LPOS in s.due(2.0 + 0.01 * i) for i in range(1, 101)) == 30
    s.set_rate(LPOS, 0.2)                             # 5e6 us: next 5 s after the last one
    assert not any(s.due(3.0 + 0.01 * i) for i in range(100))
    s.set_rate(LPOS, 30.0)                            # then the default: at once (the 3.5 s wait)
    assert s.due(4.0) == [LPOS]
    b = Bench()
    b.run(0.5)
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 1e30).result == A
    assert not of_type(b.run(1.0), "LOCAL_POSITION_NED")
    assert b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LPOS, 0).result == A
    assert of_type(b.run(0.01), "LOCAL_POSITION_NED")           # the next update


def test_battery_parameters_set_the_simulated_pack():
    b = Bench()
    b.set_param("BAT1_N_CELLS", float_bytes_from_int(6), mavlink.MAV_PARAM_TYPE_INT32)
    assert b.shim.battery.pack.cells == 6 and b.shim.battery.voltage_v == pytest.approx(6 * 4.05)
    with pytest.raises(ConfigError, match="battery cell voltages"):
        b.shim.set_param("BAT1_V_EMPTY", 4.2)                   # above BAT1_V_CHARGED: refused, nothing changes
    assert b.shim.params.get("BAT1_V_EMPTY") == 3.6


def test_message_definitions_this_pymavlink_lacks_have_mavgens_crc():
    assert crc_extra("PROTOCOL_VERSION", [("uint16_t", "version", 0), ("uint16_t", "min_version", 0),
                                          ("uint16_t", "max_version", 0), ("uint8_t", "spec_version_hash", 8),
                                          ("uint8_t", "library_version_hash", 8)]) == 217
    assert crc_extra("CURRENT_MODE", [("uint32_t", "custom_mode", 0), ("uint32_t", "intended_custom_mode", 0),
                                      ("uint8_t", "standard_mode", 0)]) == development.MAVLink_current_mode_message.crc_extra


def test_request_message_answers_component_metadata_and_available_modes(monkeypatch):
    monkeypatch.setitem(mavlink.mavlink_map, development.MAVLINK_MSG_ID_AVAILABLE_MODES,
                        development.MAVLink_available_modes_message)
    b = Bench()
    out = b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           development.MAVLINK_MSG_ID_AVAILABLE_MODES, 4, 0, 0, 0, 0, 0))
    ack, mode = out
    assert ack.result == A and (mode.mode_index, mode.mode_name, mode.custom_mode) == (
        4, "Position", FlightMode.POSCTL.custom_mode)
    out = b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           development.MAVLINK_MSG_ID_AVAILABLE_MODES, 99, 0, 0, 0, 0, 0))
    assert out[0].result == mavlink.MAV_RESULT_DENIED                       # no mode 99
    ack, *rest = b.send(b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 397, 0, 0, 0, 0, 0, 0))
    assert ack.result == A and len(rest) == 1                               # COMPONENT_METADATA (unknown here)
