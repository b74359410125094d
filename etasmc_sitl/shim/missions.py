"""The mission protocol, answered as PX4 answers it with an empty plan.

Missions (and fences and rally points) are not modelled: this vehicle holds none and accepts none.
What a ground station asks at connection is answered as PX4's mission manager answers it with an
empty plan, so that QGroundControl and MAVProxy connect without errors or time-outs; an upload is
refused (MAV_MISSION_UNSUPPORTED), an empty one (how a ground station clears a plan) accepted.
"""

from __future__ import annotations

from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim.context import ShimContext

# the components PX4's mission manager answers for (CHECK_SYSID_COMPID_MISSION)
MISSION_COMPONENTS = (0, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_COMP_ID_MISSIONPLANNER)
MISSION_TYPES = (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY)


def _for_me(shim: ShimContext, msg: Any) -> bool:
    if msg.target_system == shim.sysid and msg.target_component in MISSION_COMPONENTS:
        return True
    shim.counters.rx_foreign += 1
    return False


def _ack(shim: ShimContext, msg: Any, result: int) -> None:
    shim.queue(mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                   msg.mission_type))


def on_mission_request_list(shim: ShimContext, msg: Any) -> None:
    """MISSION_REQUEST_LIST -> MISSION_COUNT 0 of the same mission type, to the sender."""
    if not _for_me(shim, msg):
        return
    if msg.mission_type in MISSION_TYPES:
        shim.queue(mavlink.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), 0,
                                                         msg.mission_type))
    else:
        _ack(shim, msg, mavlink.MAV_MISSION_UNSUPPORTED)


def on_mission_clear_all(shim: ShimContext, msg: Any) -> None:
    """MISSION_CLEAR_ALL -> MISSION_ACK accepted (there is nothing to clear)."""
    if not _for_me(shim, msg):
        return
    ok = msg.mission_type in MISSION_TYPES or msg.mission_type == mavlink.MAV_MISSION_TYPE_ALL
    _ack(shim, msg, mavlink.MAV_MISSION_ACCEPTED if ok else mavlink.MAV_MISSION_UNSUPPORTED)


def on_mission_count(shim: ShimContext, msg: Any) -> None:
    """An upload (MISSION_COUNT to us) -> MISSION_ACK MAV_MISSION_UNSUPPORTED; an empty one (count 0,
    which is how a ground station clears a plan by uploading it) is accepted, as PX4 does."""
    if not _for_me(shim, msg):
        return
    empty = msg.count == 0 and msg.mission_type in MISSION_TYPES
    _ack(shim, msg, mavlink.MAV_MISSION_ACCEPTED if empty else mavlink.MAV_MISSION_UNSUPPORTED)


def on_mission_request(shim: ShimContext, msg: Any) -> None:
    """MISSION_REQUEST(_INT) for an item of an empty plan: there is no such sequence number."""
    if _for_me(shim, msg):
        _ack(shim, msg, mavlink.MAV_MISSION_INVALID_SEQUENCE)


def on_mission_item(shim: ShimContext, msg: Any) -> None:
    """MISSION_ITEM(_INT) outside an upload (none is ever accepted)."""
    if _for_me(shim, msg):
        _ack(shim, msg, mavlink.MAV_MISSION_UNSUPPORTED)


def on_mission_ack(shim: ShimContext, msg: Any) -> None:
    """The ground station's end of an (empty) download: nothing to do."""
