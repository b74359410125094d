"""The MAVLink mission protocol (https://mavlink.io/en/services/mission.html) for the three plans, as PX4's
mission manager speaks it (src/modules/mavlink/mavlink_mission.cpp, `MavlinkMissionManager`).

One transfer at a time, with one partner (the sender of the MISSION_COUNT or MISSION_REQUEST_LIST):

* upload: MISSION_COUNT -> MISSION_REQUEST_INT seq 0, each MISSION_ITEM_INT (or the older MISSION_ITEM, the
  float form) -> the next request, the last one -> the plan is replaced and MISSION_ACK ACCEPTED. An item
  PX4 refuses (`etasmc_sitl.shim.plan.parse_item`) ends the upload with its MAV_MISSION_RESULT and the old
  plan stays. MISSION_COUNT 0 clears the plan. More items than the plan holds: MAV_MISSION_NO_SPACE.
  A request lost on the way is sent again after `RETRY_TIMEOUT_WALL_S` (PX4's
  MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT), a transfer nobody continues ends after `PROTOCOL_TIMEOUT_WALL_S`
  ("Operation timeout"); both on the wall clock: they are the link's.
* download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT seq (the expected one or the one
  before, a resend) -> MISSION_ITEM_INT (MISSION_REQUEST -> MISSION_ITEM); MISSION_ACK ends it.
* MISSION_CLEAR_ALL (one type or MAV_MISSION_TYPE_ALL) -> ACCEPTED; MISSION_SET_CURRENT -> the mission
  continues from that item (MISSION_CURRENT says so).
* MISSION_CURRENT (seq, total, mission_state, mission_mode) at 1 Hz (the stream table's) and at once when
  the current item changes; MISSION_ITEM_REACHED when an item is done, then again once a second, ten
  times (PX4's `send()`), so a ground station that missed one still learns it.

PX4's errors keep its words: "WPM: REJ. CMD: partner id mismatch", "IGN MISSION_ITEM: No transfer",
"WPM: REJ. CMD: Busy"... A message for another system or component is counted and ignored
(CHECK_SYSID_COMPID_MISSION: the autopilot, the mission planner component or all).
"""

from __future__ import annotations

import enum
import logging
import math
from dataclasses import dataclass, field
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.shim.badinput import BadInput
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.plan import MAX_ITEMS, ItemRefused, MissionType, PlanItem, parse_item

_log = logging.getLogger(__name__)

# the components PX4's mission manager answers for (CHECK_SYSID_COMPID_MISSION)
MISSION_COMPONENTS = (0, mavlink.MAV_COMP_ID_AUTOPILOT1, mavlink.MAV_COMP_ID_MISSIONPLANNER)
MISSION_TYPES = tuple(int(t) for t in MissionType)
RETRY_TIMEOUT_WALL_S = 0.25
PROTOCOL_TIMEOUT_WALL_S = 5.0
REACHED_REPEATS = 10
REACHED_REPEAT_WALL_S = 1.0
_FLOAT_FRAME = {mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
                mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT}


class TransferState(enum.Enum):
    IDLE = "idle"
    SENDLIST = "sendlist"     # a download
    GETLIST = "getlist"       # an upload


@dataclass(slots=True)
class MissionManager:
    """One vehicle's side of the protocol: the transfer in progress and what it owes the ground station."""

    state: TransferState = TransferState.IDLE
    mission_type: MissionType = MissionType.MISSION
    partner: tuple[int, int] = (0, 0)
    count: int = 0
    seq: int = 0                         # the next item expected (upload) or asked for (download)
    int_mode: bool = True
    received: list[PlanItem] = field(default_factory=list)
    last_rx_wall_s: float = -math.inf
    last_tx_wall_s: float = -math.inf
    reached: int = -1
    reached_repeats: int = 0
    reached_next_wall_s: float = math.inf

    # ----------------------------------------------------------------- sending
    def ack(self, shim: ShimContext, result: int, mission_type: int | None = None) -> None:
        sysid, compid = self.partner
        mt = int(self.mission_type) if mission_type is None else mission_type
        shim.queue(mavlink.MAVLink_mission_ack_message(sysid, compid, result, mt))

    def request(self, shim: ShimContext) -> None:
        sysid, compid = self.partner
        if self.int_mode:
            msg = mavlink.MAVLink_mission_request_int_message(sysid, compid, self.seq, int(self.mission_type))
        else:
            msg = mavlink.MAVLink_mission_request_message(sysid, compid, self.seq, int(self.mission_type))
        shim.queue(msg)
        self.last_tx_wall_s = shim.wall_s

    def send_item(self, shim: ShimContext, seq: int, int_mode: bool) -> None:
        it = shim.plans.items[self.mission_type][seq]
        sysid, compid = self.partner
        current = shim.plans.current_seq if self.mission_type is MissionType.MISSION else -1
        if int_mode:
            shim.queue(it.to_message(sysid, compid, current))
        else:
            x, y = (it.lat_deg, it.lon_deg) if it.is_global else (float(it.x), float(it.y))
            shim.queue(mavlink.MAVLink_mission_item_message(
                sysid, compid, it.seq, _FLOAT_FRAME.get(it.frame, it.frame), it.command, int(it.seq == current),
                it.autocontinue, it.param1, it.param2, it.param3, it.param4, x, y, it.z, int(it.mission_type)))
        self.last_tx_wall_s = shim.wall_s

    def idle(self) -> None:
        self.state = TransferState.IDLE
        self.received = []

    # ----------------------------------------------------------------- each update
    def pump(self, shim: ShimContext) -> None:
        """Progress messages (MISSION_CURRENT at a change, MISSION_ITEM_REACHED and its repeats) and the
        transfer's time-outs."""
        nav = shim.navigator
        ev = nav.drain_events()
        if ev.reached:
            for seq in ev.reached:
                shim.queue(mavlink.MAVLink_mission_item_reached_message(seq))
            self.reached = ev.reached[-1]
            self.reached_repeats = 0
            self.reached_next_wall_s = shim.wall_s + REACHED_REPEAT_WALL_S
        elif self.reached >= 0 and self.reached_repeats < REACHED_REPEATS and shim.wall_s >= self.reached_next_wall_s:
            shim.queue(mavlink.MAVLink_mission_item_reached_message(self.reached))
            self.reached_repeats += 1
            self.reached_next_wall_s = shim.wall_s + REACHED_REPEAT_WALL_S
        if ev.current_changed or ev.reached:
            shim.send_message(mavlink.MAVLINK_MSG_ID_MISSION_CURRENT)
        if self.state is TransferState.GETLIST and shim.wall_s - self.last_tx_wall_s > RETRY_TIMEOUT_WALL_S:
            self.request(shim)               # our request (or its answer) was lost: ask again
        if self.state is not TransferState.IDLE and shim.wall_s - self.last_rx_wall_s > PROTOCOL_TIMEOUT_WALL_S:
            shim.statustext(mavlink.MAV_SEVERITY_CRITICAL, "Operation timeout")
            self.idle()


def _for_me(shim: ShimContext, msg: Any) -> bool:
    if msg.target_system == shim.sysid and msg.target_component in MISSION_COMPONENTS:
        return True
    shim.counters.rx_foreign += 1
    return False


def _reply_ack(shim: ShimContext, msg: Any, result: int) -> None:
    """An ACK to the sender of `msg` (not the transfer partner), for its mission type."""
    shim.queue(mavlink.MAVLink_mission_ack_message(msg.get_srcSystem(), msg.get_srcComponent(), result,
                                                   msg.mission_type))


def _mission_type(shim: ShimContext, msg: Any) -> MissionType | None:
    if msg.mission_type in MISSION_TYPES:
        return MissionType(msg.mission_type)
    _reply_ack(shim, msg, mavlink.MAV_MISSION_UNSUPPORTED)
    return None


def _partner(msg: Any) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _busy(shim: ShimContext, text: str) -> None:
    shim.refuse(BadInput.MISSION, text, text, mavlink.MAV_SEVERITY_CRITICAL)


# ================================================================== handlers
def on_mission_request_list(shim: ShimContext, msg: Any) -> None:
    """A download: MISSION_COUNT of that plan to the sender."""
    if not _for_me(shim, msg):
        return
    mt = _mission_type(shim, msg)
    if mt is None:
        return
    mm = shim.mission_manager
    if mm.state is TransferState.SENDLIST and mm.seq >= mm.count:
        mm.idle()                            # a finished download whose ACK was lost
    if mm.state is TransferState.IDLE or (mm.state is TransferState.SENDLIST and mm.mission_type is mt):
        mm.state, mm.mission_type, mm.partner = TransferState.SENDLIST, mt, _partner(msg)
        mm.seq, mm.count = 0, shim.plans.count(mt)
        mm.last_rx_wall_s = shim.wall_s
        shim.queue(mavlink.MAVLink_mission_count_message(mm.partner[0], mm.partner[1], mm.count, int(mt)))
        mm.last_tx_wall_s = shim.wall_s
    else:
        shim.statustext(mavlink.MAV_SEVERITY_INFO, "Mission download request ignored, already active")


def _on_request(shim: ShimContext, msg: Any, int_mode: bool) -> None:
    if not _for_me(shim, msg):
        return
    mm = shim.mission_manager
    if _partner(msg) != mm.partner:
        _busy(shim, "WPM: REJ. CMD: partner id mismatch")
        return
    if mm.state is TransferState.IDLE:
        return                              # PX4 ignores it silently (some OSDs send these)
    if mm.state is not TransferState.SENDLIST:
        _busy(shim, "WPM: REJ. CMD: Busy")
        return
    if msg.mission_type != int(mm.mission_type):
        return
    mm.last_rx_wall_s = shim.wall_s
    if msg.seq == mm.seq and mm.seq < mm.count:
        mm.seq += 1
    elif msg.seq != mm.seq - 1 or msg.seq < 0:
        mm.idle()
        mm.ack(shim, mavlink.MAV_MISSION_ERROR)
        _busy(shim, "WPM: REJ. CMD: Req. WP was unexpected")
        return
    if msg.seq < shim.plans.count(mm.mission_type):
        mm.send_item(shim, msg.seq, int_mode)
    else:
        mm.idle()
        mm.ack(shim, mavlink.MAV_MISSION_ERROR)


def on_mission_request_int(shim: ShimContext, msg: Any) -> None:
    _on_request(shim, msg, True)


def on_mission_request(shim: ShimContext, msg: Any) -> None:
    _on_request(shim, msg, False)


def on_mission_ack(shim: ShimContext, msg: Any) -> None:
    """The end of a download (or the partner cancelling an upload)."""
    if not _for_me(shim, msg):
        return
    mm = shim.mission_manager
    if _partner(msg) != mm.partner or msg.mission_type != int(mm.mission_type):
        return
    mm.last_rx_wall_s = shim.wall_s
    if mm.state is TransferState.SENDLIST:
        mm.idle()
    elif mm.state is TransferState.GETLIST:
        if msg.type == mavlink.MAV_MISSION_UNSUPPORTED:      # the partner wants the other form of request
            mm.int_mode = not mm.int_mode
            mm.request(shim)
        elif msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED:
            mm.idle()


def on_mission_count(shim: ShimContext, msg: Any) -> None:
    """An upload begins (or, with count 0, a plan is cleared)."""
    if not _for_me(shim, msg):
        return
    mt = _mission_type(shim, msg)
    if mt is None:
        return
    mm = shim.mission_manager
    if mm.state is TransferState.GETLIST:
        mm.last_rx_wall_s = shim.wall_s
        if mm.seq == 0 and _partner(msg) == mm.partner and mt is mm.mission_type:
            mm.request(shim)                 # our first request was lost
        else:
            _busy(shim, "WPM: REJ. CMD: Busy")
            _reply_ack(shim, msg, mavlink.MAV_MISSION_ERROR)
        return
    if mm.state is TransferState.SENDLIST and mm.seq < mm.count:
        _busy(shim, "WPM: IGN MISSION_COUNT: Busy")
        _reply_ack(shim, msg, mavlink.MAV_MISSION_ERROR)
        return
    mm.state, mm.mission_type, mm.partner = TransferState.IDLE, mt, _partner(msg)
    mm.last_rx_wall_s = shim.wall_s
    if msg.count > MAX_ITEMS[mt]:
        mm.ack(shim, mavlink.MAV_MISSION_NO_SPACE)
        return
    if msg.count == 0:
        shim.plans.clear(mt)
        mm.ack(shim, mavlink.MAV_MISSION_ACCEPTED)
        return
    mm.state, mm.count, mm.seq, mm.received = TransferState.GETLIST, msg.count, 0, []
    mm.int_mode = True
    mm.request(shim)


def _on_item(shim: ShimContext, msg: Any, int_mode: bool) -> None:
    if not _for_me(shim, msg):
        return
    mm = shim.mission_manager
    if msg.mission_type != int(mm.mission_type):
        _reply_ack(shim, msg, mavlink.MAV_MISSION_ERROR)
        return
    if mm.state is TransferState.IDLE:
        if mm.seq == msg.seq + 1 and _partner(msg) == mm.partner:
            mm.ack(shim, mavlink.MAV_MISSION_ACCEPTED)        # the last item again: our ACK was lost
        else:
            _busy(shim, "IGN MISSION_ITEM: No transfer")
            _reply_ack(shim, msg, mavlink.MAV_MISSION_ERROR)
        return
    if mm.state is not TransferState.GETLIST:
        _busy(shim, "IGN MISSION_ITEM: Busy")
        _reply_ack(shim, msg, mavlink.MAV_MISSION_ERROR)
        return
    if _partner(msg) != mm.partner:
        _busy(shim, "WPM: REJ. CMD: partner id mismatch")
        return
    mm.last_rx_wall_s = shim.wall_s
    if msg.seq != mm.seq:
        return                                   # not the one expected: ignored (the retry asks again)
    try:
        item = parse_item(msg, mm.mission_type, int_mode=int_mode)
    except ItemRefused as refused:
        mm.idle()
        mm.ack(shim, refused.result)
        shim.refuse(BadInput.MISSION, f"mission item {msg.seq}: {refused.detail}", "IGN MISSION_ITEM: Invalid item",
                    mavlink.MAV_SEVERITY_CRITICAL)
        return
    mm.received.append(item)
    mm.seq = msg.seq + 1
    if mm.seq < mm.count:
        mm.request(shim)
        return
    shim.plans.store(mm.mission_type, mm.received)
    mm.idle()
    mm.ack(shim, mavlink.MAV_MISSION_ACCEPTED)
    _log.info("sysid %d: %s plan of %d items stored", shim.sysid, mm.mission_type.name.lower(), mm.count)


def on_mission_item_int(shim: ShimContext, msg: Any) -> None:
    _on_item(shim, msg, True)


def on_mission_item(shim: ShimContext, msg: Any) -> None:
    _on_item(shim, msg, False)


def on_mission_clear_all(shim: ShimContext, msg: Any) -> None:
    if not _for_me(shim, msg):
        return
    mm = shim.mission_manager
    if mm.state is not TransferState.IDLE:
        _busy(shim, "WPM: IGN CLEAR CMD: Busy")
        return
    if msg.mission_type == mavlink.MAV_MISSION_TYPE_ALL:
        for mt in MissionType:
            shim.plans.clear(mt)
    elif msg.mission_type in MISSION_TYPES:
        shim.plans.clear(MissionType(msg.mission_type))
    else:
        _reply_ack(shim, msg, mavlink.MAV_MISSION_UNSUPPORTED)
        return
    mm.partner = _partner(msg)
    _reply_ack(shim, msg, mavlink.MAV_MISSION_ACCEPTED)


def on_mission_set_current(shim: ShimContext, msg: Any) -> None:
    """MISSION_SET_CURRENT (deprecated for DO_SET_MISSION_CURRENT, which `commands` handles the same way)."""
    if not _for_me(shim, msg):
        return
    if shim.mission_manager.state is not TransferState.IDLE:
        _busy(shim, "WPM: IGN WP CURR CMD: Busy")
    elif not set_current(shim, msg.seq):
        _busy(shim, "WPM: WP CURR CMD: Not in list")


def set_current(shim: ShimContext, seq: int) -> bool:
    """Continue the mission from item `seq`; False when there is no such item."""
    if not 0 <= seq < shim.plans.count(MissionType.MISSION):
        return False
    shim.navigator.set_current(seq)
    return True


MISSION_HANDLERS = {
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST: on_mission_request_list,
    mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL: on_mission_clear_all,
    mavlink.MAVLINK_MSG_ID_MISSION_COUNT: on_mission_count,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST: on_mission_request,
    mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT: on_mission_request_int,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM: on_mission_item,
    mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT: on_mission_item_int,
    mavlink.MAVLINK_MSG_ID_MISSION_ACK: on_mission_ack,
    mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT: on_mission_set_current,
}
