"""The MAVLink receiver (etasmc_sitl.shim.receiver): one datagram at a time, bad bytes counted, the table."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.kinematic import KinematicVehicle
from etasmc_sitl.shim import Px4Shim
from etasmc_sitl.shim.receiver import MESSAGE_HANDLERS, MavlinkReceiver

GCS = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)


def frame() -> bytes:
    return GCS.param_request_read_encode(1, 1, b"COM_OF_LOSS_T", -1).pack(GCS)


def test_glued_frames_parse_and_a_cut_or_corrupt_one_is_counted_not_carried_over():
    shim = Px4Shim(KinematicVehicle(), sysid=1)
    rx = MavlinkReceiver(1, 1)
    assert [m.get_type() for m in rx.messages(shim, frame() + frame(), 0.0)] == ["PARAM_REQUEST_READ"] * 2
    assert rx.messages(shim, frame()[:10], 0.0) == [] and shim.counters.rx_bad == 1
    bad = bytearray(frame())
    bad[-1] ^= 0xFF
    assert rx.messages(shim, bytes(bad), 0.0) == [] and shim.counters.rx_bad == 2
    assert len(rx.messages(shim, frame(), 0.0)) == 1          # the cut frame did not swallow this one
    assert shim.bad_input.counts == {"undecodable": 2}


def test_the_table_holds_every_message_this_vehicle_answers():
    names = {mavlink.mavlink_map[i].msgname for i in MESSAGE_HANDLERS}
    assert names == {"HEARTBEAT", "COMMAND_LONG", "COMMAND_INT", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
                     "PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET", "TIMESYNC", "PING",
                     "FILE_TRANSFER_PROTOCOL", "MISSION_REQUEST_LIST", "MISSION_CLEAR_ALL", "MISSION_COUNT",
                     "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_ACK",
                     "LOG_REQUEST_LIST", "LOG_REQUEST_DATA", "LOG_REQUEST_END", "LOG_ERASE",
                     "MISSION_SET_CURRENT", "SET_ATTITUDE_TARGET", "MANUAL_CONTROL"}
