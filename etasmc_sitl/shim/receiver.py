"""The MAVLink receiver: one datagram in, its messages out, each handed to its handler.

Every datagram is parsed on its own (a frame never spans datagrams), so a truncated frame cannot
swallow the next good one; undecodable bytes (bad start, length, CRC, an id outside the dialect) are
counted and reported as bad input. `MESSAGE_HANDLERS` maps each message id this vehicle answers to
its handler, which lives with its collaborator (commands, offboard setpoints, the parameter server,
the mission protocol, FTP, the log protocol, offboard attitude setpoints, stick input) or here (PING, TIMESYNC); anything else is counted in `ignored_types`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim import commands, ftp, manual_control, missions, offboard, param_server
from etasmc_sitl.shim.log_handler import LOG_HANDLERS
from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.context import ShimContext


class MavlinkReceiver:
    """pymavlink's parser for one vehicle, reset after every datagram."""

    def __init__(self, sysid: int, compid: int) -> None:
        self._rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._rx.robust_parsing = True

    def messages(self, shim: ShimContext, datagram: bytes, wall_s: float) -> list[Any]:
        """The well-formed messages of one datagram; the rest is counted as bad input."""
        c = shim.counters
        rx = self._rx
        try:
            msgs = rx.parse_buffer(datagram) or []
        except Exception as exc:   # pymavlink raises more than MAVError on hostile input
            msgs = []
            c.rx_bad += 1
            shim.bad_input.report(BadInput.UNDECODABLE, wall_s, f"parser raised {exc!r}"[:200])
        # a frame never spans datagrams: drop whatever partial frame is left
        if rx.buf_len():
            c.rx_bad += 1
            shim.bad_input.report(BadInput.UNDECODABLE, wall_s, f"{rx.buf_len()} bytes of an incomplete frame")
        rx.buf = bytearray()
        rx.buf_index = 0
        rx.expected_length = mavlink.HEADER_LEN_V1 + 2
        good = []
        for msg in msgs:
            if isinstance(msg, mavlink.MAVLink_bad_data):
                c.rx_bad += 1
                shim.bad_input.report(BadInput.UNDECODABLE, wall_s, str(msg.reason)[:120])
            elif isinstance(msg, mavlink.MAVLink_unknown):   # an id outside the dialect: its CRC cannot be checked
                c.rx_bad += 1
                shim.bad_input.report(BadInput.UNDECODABLE, wall_s, msg.get_type())
            else:
                good.append(msg)
        return good


def on_ping(shim: ShimContext, msg: Any) -> None:
    """A ping request (targets 0/0) is returned to its sender, as PX4 does; replies are ignored."""
    if msg.target_system == 0 and msg.target_component == 0:
        shim.queue(mavlink.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))


def on_timesync(shim: ShimContext, msg: Any) -> None:
    if msg.tc1 == 0:
        shim.queue(mavlink.MAVLink_timesync_message(int(shim.time_s * 1e9), msg.ts1))


def on_heartbeat(shim: ShimContext, msg: Any) -> None:
    """Another system's heartbeat: nothing to do (no GCS-loss failsafe here)."""


MESSAGE_HANDLERS: dict[int, Callable[[ShimContext, Any], None]] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: on_heartbeat,
    mavlink.MAVLINK_MSG_ID_COMMAND_LONG: commands.on_command_long,
    mavlink.MAVLINK_MSG_ID_COMMAND_INT: commands.on_command_int,
    mavlink.MAVLINK_MSG_ID_SET_MODE: commands.on_set_mode,
    mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED: offboard.on_set_position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: param_server.on_param_request_list,
    mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ: param_server.on_param_request_read,
    mavlink.MAVLINK_MSG_ID_PARAM_SET: param_server.on_param_set,
    mavlink.MAVLINK_MSG_ID_TIMESYNC: on_timesync,
    mavlink.MAVLINK_MSG_ID_PING: on_ping,
    mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: ftp.on_file_transfer_protocol,
    **missions.MISSION_HANDLERS,
    mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: offboard.on_set_attitude_target,
    mavlink.MAVLINK_MSG_ID_MANUAL_CONTROL: manual_control.on_manual_control,
    **LOG_HANDLERS,
}
