"""The impairment draw's key in lockstep (`lockstep.content_key`): the same for the same message at the same
vehicle time in every run, whatever MAVLink sequence number or wall-clock stamp the sender gave it."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink2

from etasmc_sitl import lockstep


def _setpoint(time_boot_ms: int, vn: float, seq: int) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=245, srcComponent=190)
    mav.seq = seq
    return mavlink2.MAVLink_set_position_target_local_ned_message(
        time_boot_ms, 1, 1, 1, 0x09C7, 0, 0, 0, vn, 0.5, 0.0, 0, 0, 0, 0.0, 0).pack(mav)


def test_a_setpoint_keys_the_same_whatever_its_senders_clock_and_sequence_number():
    a, b = _setpoint(653_508, 1.25, 3), _setpoint(664_719, 1.25, 200)
    assert a != b
    assert lockstep.content_key(a) == lockstep.content_key(b)
    assert lockstep.content_key(_setpoint(653_508, 1.5, 3)) != lockstep.content_key(a)     # its content counts


def test_several_messages_in_a_datagram_key_each_without_its_stamp():
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    t1 = mavlink2.MAVLink_system_time_message(1_700_000_000_000_000, 5_000).pack(mav)
    t2 = mavlink2.MAVLink_system_time_message(1_700_000_123_000_000, 5_000).pack(mav)
    hb = mavlink2.MAVLink_heartbeat_message(2, 12, 0x81, 6 << 16, 4, 3).pack(mav)
    assert lockstep.content_key(t1 + hb) == lockstep.content_key(t2 + hb)
    assert lockstep.content_key(hb) != lockstep.content_key(t1 + hb)
    assert lockstep.content_key(b"not mavlink") == b"not mavlink"


def test_mavlink1_frames_are_found_and_keyed_like_mavlink2_ones():
    """MAVSDK speaks MAVLink 1 on some links (the 20th of 25 instances in one process, measured): the simulator
    must still see a participant's setpoints in them."""
    from pymavlink.dialects.v10 import common as mavlink1

    mav1 = mavlink1.MAVLink(None, srcSystem=245, srcComponent=190)
    sp = mavlink1.MAVLink_set_position_target_local_ned_message(
        653_508, 20, 1, 1, 0x09C7, 0, 0, 0, 1.25, 0.5, 0.0, 0, 0, 0, 0.0, 0).pack(mav1)
    later = mavlink1.MAVLink_set_position_target_local_ned_message(
        664_719, 20, 1, 1, 0x09C7, 0, 0, 0, 1.25, 0.5, 0.0, 0, 0, 0, 0.0, 0).pack(mav1)
    v2 = _setpoint(653_508, 1.25, 3)
    assert sp[0] == 0xFE
    assert lockstep.frame_ids(sp) == [(0, len(sp), lockstep.SET_POSITION_TARGET_LOCAL_NED)]
    assert lockstep.frame_ids(v2 + sp) == [(0, len(v2), 84), (len(v2), len(sp), 84)]
    assert lockstep.content_key(sp) == lockstep.content_key(later)       # its wall-clock stamp left out
    assert lockstep.frame_ids(sp[:-1]) == []                             # a truncated frame is none
