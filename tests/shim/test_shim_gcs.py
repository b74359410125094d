"""What ground stations ask at connection, answered as PX4 answers it: MAVLink FTP answered at once,
the mission protocol outside a transfer, PROTOCOL_VERSION, long STATUSTEXT chunked; the VFR_HUD and BATTERY_STATUS streams and
PX4 SITL's simulated battery."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink
from shim_bench import NAN, Bench, of_type, reassemble_statustexts
from shim_bench import parse_ftp_reply as parse_reply

from etasmc_sitl.shim import DEFAULT_STREAM_RATES_HZ, FlightMode
from etasmc_sitl.shim.battery import BatteryPack, ChargeState, SimulatedBattery
from etasmc_sitl.shim.ftp import FtpError, FtpOpcode
from etasmc_sitl.shim.messages import MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message
from etasmc_sitl.shim.params import float_bytes_from_int
from etasmc_sitl.shim.statustext import statustext_chunks

A = mavlink.MAV_RESULT_ACCEPTED


def ftp_request(b: Bench, opcode: int, *, seq: int = 41, session: int = 7, target=(1, 1), network: int = 0,
                data: bytes = b"@PARAM/param.pck"):
    header = seq.to_bytes(2, "little") + bytes([session, opcode, len(data), 0, 0, 0]) + (0).to_bytes(4, "little")
    payload = list((header + data).ljust(251, b"\0"))
    return b.gcs.file_transfer_protocol_encode(network, target[0], target[1], payload)


# ------------------------------------------------------------------ 5. MAVLink FTP
# (the full service, with a log directory, is tests/shim/test_ftp.py; here: what a vehicle without logs answers)
@pytest.mark.parametrize("opcode, error", [
    (FtpOpcode.LIST_DIRECTORY, FtpError.FILE_NOT_FOUND), (FtpOpcode.READ_FILE, FtpError.INVALID_SESSION),
    (FtpOpcode.BURST_READ_FILE, FtpError.INVALID_SESSION), (FtpOpcode.TERMINATE_SESSION, FtpError.INVALID_SESSION),
    (FtpOpcode.WRITE_FILE, FtpError.INVALID_SESSION), (FtpOpcode.CREATE_FILE, FtpError.FILE_NOT_FOUND),
    (16, FtpError.UNKNOWN_COMMAND), (200, FtpError.UNKNOWN_COMMAND),
])
def test_ftp_requests_px4_refuses_get_a_nak_at_once(opcode, error):
    b = Bench()
    (reply,) = b.send(ftp_request(b, opcode, seq=65535, network=3, data=b"/nothing/here"))
    assert reply.get_type() == "FILE_TRANSFER_PROTOCOL"
    assert (reply.target_network, reply.target_system, reply.target_component) == (3, 245, 190)
    seq, session, op, size, req_opcode, data = parse_reply(reply.payload)
    assert (seq, session, op, size, req_opcode) == (0, 7, FtpOpcode.NAK, 1, opcode)     # seq wraps
    assert data == bytes([error])


def test_ftp_replies_and_other_targets_are_not_answered():
    b = Bench(sysid=2)
    assert b.send(ftp_request(b, FtpOpcode.OPEN_FILE_RO, target=(3, 1))) == []
    assert b.send(ftp_request(b, FtpOpcode.OPEN_FILE_RO, target=(2, 100))) == []
    assert b.send(ftp_request(b, FtpOpcode.NAK, target=(2, 1))) == []
    assert b.send(ftp_request(b, FtpOpcode.ACK, target=(0, 0))) == []
    (reply,) = b.send(ftp_request(b, FtpOpcode.OPEN_FILE_RO, target=(0, 0)))       # broadcast: answered
    seq, session, op, size, _req, data = parse_reply(reply.payload)
    assert (op, size, session) == (FtpOpcode.ACK, 4, 7)     # @PARAM/param.pck opened, its size, the session asked
    assert int.from_bytes(data, "little") > 6


@settings(max_examples=100, deadline=None)
@given(st.lists(st.integers(0, 255), min_size=0, max_size=251), st.integers(0, 255))
def test_any_ftp_payload_gets_one_well_formed_answer_or_none(payload, network):
    b = Bench()
    out = b.send(b.gcs.file_transfer_protocol_encode(network, 1, 1, (payload + [0] * 251)[:251]))
    opcode = (payload + [0] * 4)[3]
    if opcode in (FtpOpcode.ACK, FtpOpcode.NAK):
        assert out == []
    else:
        (reply,) = out
        seq = int.from_bytes(bytes((payload + [0, 0])[:2]), "little")
        r_seq, r_session, r_op, _size, r_req, _data = parse_reply(reply.payload)
        assert (r_seq, r_req) == ((seq + 1) % 65536, opcode) and r_op in (FtpOpcode.ACK, FtpOpcode.NAK)
        assert r_session == (payload + [0] * 3)[2]


# ------------------------------------------------------------------ 6. STATUSTEXT chunks
@pytest.mark.parametrize("length", [0, 1, 49, 50, 51, 99, 100, 101, 150, 200, 398, 399])
def test_long_statustext_is_chunked_and_reassembles(length):
    b = Bench()
    text = "".join(chr(ord("a") + i % 26) for i in range(length))
    b.shim.statustext(mavlink.MAV_SEVERITY_WARNING, text)
    msgs = of_type(b._collect(), "STATUSTEXT")
    assert reassemble_statustexts(msgs) == [text]
    ids = {m.id for m in msgs}
    if length <= 50:
        assert len(msgs) == 1 and ids == {0}
    else:
        assert len(ids) == 1 and 0 not in ids
        assert [m.chunk_seq for m in msgs] == list(range(len(msgs)))
        assert len(msgs) == length // 50 + 1      # a multiple of 50 ends with an empty chunk
        assert all(m.severity == mavlink.MAV_SEVERITY_WARNING for m in msgs)


def test_chunked_texts_get_different_non_zero_ids_and_very_long_ones_are_cut():
    b = Bench()
    for _ in range(3):
        b.shim.statustext(mavlink.MAV_SEVERITY_INFO, "x" * 120)
    b.shim.statustext(mavlink.MAV_SEVERITY_INFO, "y" * 1000)
    msgs = of_type(b._collect(), "STATUSTEXT")
    assert len({m.id for m in msgs}) == 4 and 0 not in {m.id for m in msgs}
    assert reassemble_statustexts(msgs) == ["x" * 120] * 3 + ["y" * 399]
    assert statustext_chunks("ok\u00e9\n") == [(b"ok? ", 0)]


@settings(max_examples=80, deadline=None)
@given(st.text(alphabet=st.characters(min_codepoint=32, max_codepoint=126), max_size=399))
def test_any_printable_text_reassembles(text):
    b = Bench()
    b.shim.statustext(mavlink.MAV_SEVERITY_NOTICE, text)
    assert reassemble_statustexts(b._collect()) == [text]


# ------------------------------------------------------------------ 9. missions, protocol version
@pytest.mark.parametrize("mission_type", [mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE,
                                          mavlink.MAV_MISSION_TYPE_RALLY])
def test_mission_download_of_an_empty_plan_and_what_px4_does_outside_a_transfer(mission_type):
    """(Uploads and downloads with items: tests/shim/test_missions.py.)"""
    b = Bench()
    (count,) = b.send(b.gcs.mission_request_list_encode(1, 1, mission_type))
    assert count.get_type() == "MISSION_COUNT"
    assert (count.count, count.mission_type, count.target_system, count.target_component) == (0, mission_type, 245, 190)
    assert b.send(b.gcs.mission_ack_encode(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)) == []
    (ack,) = b.send(b.gcs.mission_clear_all_encode(1, 190, mission_type))
    assert (ack.get_type(), ack.type, ack.mission_type, ack.target_system) == ("MISSION_ACK", 0, mission_type, 245)
    (ack,) = b.send(b.gcs.mission_count_encode(1, 1, 0, mission_type))          # an empty upload: cleared
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    assert b.send(b.gcs.mission_request_int_encode(1, 1, 0, mission_type)) == []   # no transfer: PX4 ignores it
    out = b.send(b.gcs.mission_item_int_encode(1, 1, 0, 0, 16, 0, 1, NAN, NAN, NAN, NAN, 0, 0, NAN, mission_type))
    assert [m.type for m in out if m.get_type() == "MISSION_ACK"] == [mavlink.MAV_MISSION_ERROR]
    assert "IGN MISSION_ITEM: No transfer" in reassemble_statustexts(out)


def test_mission_messages_for_others_or_of_unknown_types():
    b = Bench(sysid=2)
    assert b.send(b.gcs.mission_request_list_encode(3, 1, 0)) == []
    assert b.send(b.gcs.mission_request_list_encode(2, 55, 0)) == []
    (ack,) = b.send(b.gcs.mission_request_list_encode(2, 1, 17))
    assert (ack.get_type(), ack.type) == ("MISSION_ACK", mavlink.MAV_MISSION_UNSUPPORTED)
    (ack,) = b.send(b.gcs.mission_clear_all_encode(2, 1, mavlink.MAV_MISSION_TYPE_ALL))
    assert ack.type == mavlink.MAV_MISSION_ACCEPTED


@pytest.fixture
def protocol_version_decoder(monkeypatch):
    """pymavlink's common dialect lacks PROTOCOL_VERSION: let the bench decode it for this test only."""
    monkeypatch.setitem(mavlink.mavlink_map, MAVLINK_MSG_ID_PROTOCOL_VERSION, MAVLink_protocol_version_message)


def test_protocol_version_on_request(protocol_version_decoder):
    b = Bench()
    for request in (b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION, 0, 1, 0, 0, 0, 0, 0, 0),
                    b.gcs.command_long_encode(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                              MAVLINK_MSG_ID_PROTOCOL_VERSION, 0, 0, 0, 0, 0, 0)):
        ack, pv = b.send(request)
        assert ack.get_type() == "COMMAND_ACK" and ack.result == A
        assert pv.get_type() == "PROTOCOL_VERSION"
        assert (pv.version, pv.min_version, pv.max_version) == (200, 100, 200)
        assert pv.get_srcSystem() == 1 and pv.get_srcComponent() == 1


# ------------------------------------------------------------------ 9. VFR_HUD and battery
def test_default_stream_rates_include_vfr_hud_and_battery_status():
    assert DEFAULT_STREAM_RATES_HZ[mavlink.MAVLINK_MSG_ID_VFR_HUD] == 4.0
    assert DEFAULT_STREAM_RATES_HZ[mavlink.MAVLINK_MSG_ID_BATTERY_STATUS] == 0.5
    b = Bench()
    b.run(0.5)
    out = b.run(4.0)
    assert abs(len(of_type(out, "VFR_HUD")) - 16) <= 1 and abs(len(of_type(out, "BATTERY_STATUS")) - 2) <= 1


def test_vfr_hud_reports_speed_heading_throttle_altitude_and_climb():
    b = Bench()
    hud = of_type(b.run(0.3), "VFR_HUD")[-1]
    assert (hud.groundspeed, hud.throttle, hud.climb) == (0.0, 0, 0.0) and hud.alt == pytest.approx(488.0)
    b.arm_and_hover(alt_m=1.0)
    b.velocity(0, 0, 0)
    b.set_mode(FlightMode.OFFBOARD)
    out = b.run(3.0, every_tick=lambda: b.velocity(0.0, 2.0, -0.5, yaw=math.pi / 2))
    hud = of_type(out, "VFR_HUD")[-1]
    st_ = b.vehicle.state()
    assert hud.groundspeed == pytest.approx(math.hypot(*st_.vel_ned_m_s[:2]), abs=0.05)
    assert hud.groundspeed == pytest.approx(2.0, abs=0.05) and hud.airspeed == hud.groundspeed
    assert abs(hud.heading - round(math.degrees(st_.yaw_rad))) <= 2 and 80 <= hud.heading <= 90
    assert hud.climb == pytest.approx(0.5, abs=0.05)
    assert hud.alt == pytest.approx(488.0 - b.shim.local_position_ned_m()[2], abs=0.1)
    assert hud.throttle == 50          # the kinematic vehicle has no collective: PX4's hover thrust


def test_vfr_hud_throttle_from_the_plant_collective_when_it_has_one():
    b = Bench()
    state = b.vehicle.state
    b.vehicle.state = lambda: dataclasses.replace(state(), thrust_fraction=13.0 / 40.0)
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    hud = of_type(b.run(0.3), "VFR_HUD")[-1]
    assert hud.throttle == round(100 * 13.0 / 40.0)


def _last(msgs, name):
    return of_type(msgs, name)[-1]


def test_battery_drains_while_armed_to_sim_bat_min_pct_and_refills_on_disarm():
    b = Bench(params={"SIM_BAT_DRAIN": 20.0, "SIM_BAT_MIN_PCT": 20.0, "COM_DISARM_PRFLT": -1.0})
    b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 1e5)
    out = b.run(0.5)
    bs, ss = _last(out, "BATTERY_STATUS"), _last(out, "SYS_STATUS")
    assert bs.battery_remaining == 100 and bs.voltages[:5] == [4050, 4050, 4050, 4050, 65535]
    assert (bs.type, bs.current_battery, bs.charge_state) == (mavlink.MAV_BATTERY_TYPE_LIPO, -1,
                                                              mavlink.MAV_BATTERY_CHARGE_STATE_OK)
    assert ss.voltage_battery == 16200 and ss.battery_remaining == 100 and ss.current_battery == -1
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    out = b.run(8.0)                                  # 8 s of 20 s from full to empty: 60 % left
    assert b.shim.battery.remaining_fraction == pytest.approx(0.6, abs=0.002)
    bs, ss = _last(out, "BATTERY_STATUS"), _last(out, "SYS_STATUS")
    assert bs.battery_remaining == pytest.approx(60, abs=1)
    cell_mv = round(1000 * (3.6 + b.shim.battery.remaining_fraction * 0.45))
    assert bs.voltages[0] == pytest.approx(cell_mv, abs=3)
    assert ss.battery_remaining == pytest.approx(bs.battery_remaining, abs=3)    # 2 Hz against 10 Hz
    out = b.run(12.0)                                 # floor: SIM_BAT_MIN_PCT
    bs, ss = _last(out, "BATTERY_STATUS"), _last(out, "SYS_STATUS")
    assert bs.battery_remaining == 20 and bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_OK
    assert bs.voltages[:4] == [3690] * 4                               # 3.6 + 0.2 * (4.05 - 3.6) V
    assert (ss.battery_remaining, ss.voltage_battery) == (20, 4 * 3690)   # SYS_STATUS agrees
    b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert _last(b.run(0.3), "BATTERY_STATUS").battery_remaining == 100


def test_battery_failure_reads_empty_and_denies_arming_as_px4():
    b = Bench()
    b.set_param("SYS_FAILURE_EN", float_bytes_from_int(1), mavlink.MAV_PARAM_TYPE_INT32)
    unit = mavlink.FAILURE_UNIT_SYSTEM_BATTERY
    assert b.command(mavlink.MAV_CMD_INJECT_FAILURE, unit, mavlink.FAILURE_TYPE_OFF, 1).result == \
        mavlink.MAV_RESULT_UNSUPPORTED                      # PX4: instance 0 only
    assert b.command(mavlink.MAV_CMD_INJECT_FAILURE, unit, mavlink.FAILURE_TYPE_SLOW).result == \
        mavlink.MAV_RESULT_UNSUPPORTED
    assert b.command(mavlink.MAV_CMD_INJECT_FAILURE, unit, mavlink.FAILURE_TYPE_OFF).result == A
    b.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_BATTERY_STATUS, 1e5)
    out = b.run(0.6)
    bs, ss = _last(out, "BATTERY_STATUS"), _last(out, "SYS_STATUS")
    assert bs.battery_remaining == 0 and bs.voltages[:4] == [3600] * 4
    assert bs.charge_state == mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    assert ss.voltage_battery == 14400 and ss.battery_remaining == 0
    assert not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
    assert not ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    b.inbox.clear()
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_DENIED
    assert reassemble_statustexts(b.inbox) == ["Low battery level", "Arming denied: Resolve system health failures first"]
    assert not b.shim.armed
    assert b.command(mavlink.MAV_CMD_INJECT_FAILURE, unit, mavlink.FAILURE_TYPE_OK).result == A
    ss = _last(b.run(0.6), "SYS_STATUS")
    assert ss.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK and ss.battery_remaining == 100
    assert b.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == A


def test_battery_model_follows_px4_thresholds():
    bat = SimulatedBattery(BatteryPack())
    bat.update(0.0, True, 10.0, 0.0)
    for t, state in ((8.6, ChargeState.LOW), (9.4, ChargeState.CRITICAL), (9.6, ChargeState.EMERGENCY)):
        bat.update(t, True, 10.0, 0.0)
        assert bat.charge_state is state and bat.warning
    bat.update(20.0, True, 10.0, 0.0)
    assert bat.remaining_fraction == 0.0 and bat.voltage_v == pytest.approx(14.4)
    bat.update(21.0, False, 10.0, 0.0)
    assert bat.remaining_fraction == 1.0 and bat.voltage_v == pytest.approx(16.2)


def test_vfr_hud_throttle_of_the_jsbsim_qav250_at_hover_is_its_hover_thrust():
    # hover thrust / the four rotors' maximum: 0.843 kg x g / (4 x 12.75 N) = 16 % (thrust/weight 6.2)
    from etasmc_sitl.plant import make_vehicle
    from etasmc_sitl.shim import Px4Shim

    shim = Px4Shim(make_vehicle("qav250"), sysid=1, params={"MIS_TAKEOFF_ALT": 1.0})
    gcs = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    rx = mavlink.MAVLink(None)
    shim.receive(gcs.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs))
    shim.receive(gcs.command_long_encode(1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, *[NAN] * 7).pack(gcs))
    huds = []
    for i in range(600):
        shim.step(0.01, i * 0.01)
        for data, _ in shim.drain():
            huds += [m for m in rx.parse_buffer(data) or [] if m.get_type() == "VFR_HUD"]
    assert huds[-1].throttle == round(100 * 0.843 * 9.80665 / (4 * 12.75))
