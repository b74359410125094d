"""The vehicle's three plans (mission, geofence, rally points) as PX4's mission manager stores them.

An item arrives as MISSION_ITEM_INT (or the older MISSION_ITEM) and is checked the way PX4's
`MavlinkMissionManager::parse_mavlink_mission_item` (src/modules/mavlink/mavlink_mission.cpp) checks it:
a global frame (GLOBAL, GLOBAL_RELATIVE_ALT and their _INT forms) for the commands that carry a
position, MAV_FRAME_MISSION for those that do not, and only the commands PX4 knows; anything else is
MAV_MISSION_UNSUPPORTED (an unknown command) or MAV_MISSION_UNSUPPORTED_FRAME (another frame). A fence
polygon needs at least three vertices (PX4: "Fence: too few vertices", MAV_MISSION_ERROR), a circle a
positive radius; a mission holds no fence or rally items and the other way round (MAV_MISSION_ERROR).

Items are kept as PX4 sends them back on a download in int mode: global frames as their _INT form,
latitude and longitude in 1e-7 degrees (`PlanItem`). Each plan is bounded as PX4's dataman is
(src/lib/dataman/dataman.h: DM_KEY_FENCE_POINTS_MAX 64 and DM_KEY_SAFE_POINTS_MAX 32, one slot each
for the statistics; missions `MAX_MISSION_ITEMS` here), so hostile input cannot grow a table.

What a plan means to the vehicle is `etasmc_sitl.shim.navigator` (missions, rally points) and
`etasmc_sitl.shim.geofence` (the fence); this module knows no vehicle.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink


class MissionType(enum.IntEnum):
    """MAV_MISSION_TYPE: which of the three plans."""

    MISSION = mavlink.MAV_MISSION_TYPE_MISSION
    FENCE = mavlink.MAV_MISSION_TYPE_FENCE
    RALLY = mavlink.MAV_MISSION_TYPE_RALLY


MAX_MISSION_ITEMS = 1000
MAX_ITEMS = {MissionType.MISSION: MAX_MISSION_ITEMS, MissionType.FENCE: 63, MissionType.RALLY: 31}

_GLOBAL_FRAMES = {mavlink.MAV_FRAME_GLOBAL: mavlink.MAV_FRAME_GLOBAL_INT,
                  mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                  mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL_INT,
                  mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,)

# commands PX4 takes with a position (parse_mavlink_mission_item, global frames)
POSITION_COMMANDS = frozenset({
    mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_UNLIM, mavlink.MAV_CMD_NAV_LOITER_TIME,
    mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_LOITER_TO_ALT,
    mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_NAV_VTOL_TAKEOFF, mavlink.MAV_CMD_NAV_VTOL_LAND,
    mavlink.MAV_CMD_CONDITION_GATE, mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT,
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    mavlink.MAV_CMD_NAV_RALLY_POINT, mavlink.MAV_CMD_NAV_ROI, mavlink.MAV_CMD_DO_SET_ROI,
})
# commands PX4 takes in MAV_FRAME_MISSION (no position)
MISSION_FRAME_COMMANDS = frozenset({
    mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_CMD_NAV_ROI, mavlink.MAV_CMD_DO_SET_ROI, mavlink.MAV_CMD_DO_CHANGE_SPEED,
    mavlink.MAV_CMD_DO_SET_HOME, mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_CMD_DO_LAND_START,
    mavlink.MAV_CMD_DO_TRIGGER_CONTROL, mavlink.MAV_CMD_DO_DIGICAM_CONTROL, mavlink.MAV_CMD_DO_MOUNT_CONFIGURE,
    mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
    mavlink.MAV_CMD_SET_CAMERA_FOCUS, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
    mavlink.MAV_CMD_IMAGE_START_CAPTURE, mavlink.MAV_CMD_IMAGE_STOP_CAPTURE, mavlink.MAV_CMD_VIDEO_START_CAPTURE,
    mavlink.MAV_CMD_VIDEO_STOP_CAPTURE, mavlink.MAV_CMD_DO_CONTROL_VIDEO, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
    mavlink.MAV_CMD_OBLIQUE_SURVEY, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL, mavlink.MAV_CMD_SET_CAMERA_MODE,
    mavlink.MAV_CMD_SET_CAMERA_ZOOM, mavlink.MAV_CMD_DO_VTOL_TRANSITION, mavlink.MAV_CMD_NAV_DELAY,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET, mavlink.MAV_CMD_DO_SET_ROI_NONE,
    mavlink.MAV_CMD_CONDITION_DELAY, mavlink.MAV_CMD_CONDITION_DISTANCE,
})
FENCE_POLYGONS = (mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
FENCE_CIRCLES = (mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION)
FENCE_COMMANDS = frozenset((*FENCE_POLYGONS, *FENCE_CIRCLES, mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT))
RALLY_COMMANDS = frozenset((mavlink.MAV_CMD_NAV_RALLY_POINT,))


class ItemRefused(Exception):
    """An item PX4 would refuse; `result` is the MAV_MISSION_RESULT of the MISSION_ACK."""

    def __init__(self, result: int, detail: str) -> None:
        super().__init__(detail)
        self.result = result
        self.detail = detail


@dataclass(frozen=True, slots=True)
class PlanItem:
    """One stored item, as PX4 returns it in int mode (global frames *_INT, x/y in 1e-7 degrees)."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: MissionType
    current: bool = False

    @property
    def is_global(self) -> bool:
        return self.frame != mavlink.MAV_FRAME_MISSION

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def alt_relative(self) -> bool:
        """The altitude z is above home (GLOBAL_RELATIVE_ALT), not AMSL."""
        return self.frame in RELATIVE_FRAMES

    def has_position(self) -> bool:
        """A usable latitude and longitude (PX4 takes 0/0 of a NAV item as 'here')."""
        return self.is_global and not (self.x == 0 and self.y == 0)

    def to_message(self, target_system: int, target_component: int, current_seq: int) -> Any:
        """MISSION_ITEM_INT for a download."""
        return mavlink.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, int(self.seq == current_seq),
            self.autocontinue, self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z,
            int(self.mission_type))


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def parse_item(msg: Any, mission_type: MissionType, *, int_mode: bool) -> PlanItem:
    """A MISSION_ITEM(_INT) as PX4 would store it; ItemRefused (with PX4's MAV_MISSION_RESULT) otherwise."""
    frame, command = int(msg.frame), int(msg.command)
    if frame in _GLOBAL_FRAMES:
        if command not in POSITION_COMMANDS:
            raise ItemRefused(mavlink.MAV_MISSION_UNSUPPORTED, f"command {command} unsupported in frame {frame}")
        if int_mode or frame in (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            x, y = int(msg.x), int(msg.y)
        else:
            if not _finite(msg.x, msg.y):
                raise ItemRefused(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"latitude/longitude {msg.x!r}, {msg.y!r}")
            x, y = int(round(msg.x * 1e7)), int(round(msg.y * 1e7))
        if not (-900_000_000 <= x <= 900_000_000):
            raise ItemRefused(mavlink.MAV_MISSION_INVALID_PARAM5_X, f"latitude {x * 1e-7!r} outside -90..90")
        if not (-1_800_000_000 <= y <= 1_800_000_000):
            raise ItemRefused(mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {y * 1e-7!r} outside -180..180")
        if not math.isfinite(msg.z) and command not in (mavlink.MAV_CMD_NAV_LAND,):
            raise ItemRefused(mavlink.MAV_MISSION_INVALID_PARAM7, f"altitude {msg.z!r}")
        frame = _GLOBAL_FRAMES[frame]
    elif frame == mavlink.MAV_FRAME_MISSION:
        if command not in MISSION_FRAME_COMMANDS:
            raise ItemRefused(mavlink.MAV_MISSION_UNSUPPORTED, f"command {command} unsupported")
        x, y = (int(msg.x), int(msg.y)) if int_mode else (int(round(msg.x)) if math.isfinite(msg.x) else 0,
                                                            int(round(msg.y)) if math.isfinite(msg.y) else 0)
    else:
        raise ItemRefused(mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {frame} unsupported")
    # each plan takes its own kind of item (PX4's hardening against wrong clients)
    if mission_type is MissionType.MISSION and command in FENCE_COMMANDS | RALLY_COMMANDS:
        raise ItemRefused(mavlink.MAV_MISSION_ERROR, f"fence/rally command {command} in a mission")
    if mission_type is MissionType.FENCE and command not in FENCE_COMMANDS:
        raise ItemRefused(mavlink.MAV_MISSION_ERROR, f"command {command} in a geofence")
    if mission_type is MissionType.RALLY and command not in RALLY_COMMANDS:
        raise ItemRefused(mavlink.MAV_MISSION_ERROR, f"command {command} in a rally plan")
    if command in FENCE_POLYGONS and not (math.isfinite(msg.param1) and int(msg.param1 + 0.5) >= 3):
        raise ItemRefused(mavlink.MAV_MISSION_ERROR, f"fence polygon with {msg.param1!r} vertices (at least 3)")
    if command in FENCE_CIRCLES and not (math.isfinite(msg.param1) and msg.param1 > 0.0):
        raise ItemRefused(mavlink.MAV_MISSION_INVALID_PARAM1, f"fence circle radius {msg.param1!r} m")
    return PlanItem(int(msg.seq), frame, command, int(msg.autocontinue), float(msg.param1), float(msg.param2),
                    float(msg.param3), float(msg.param4), x, y, float(msg.z), mission_type, bool(msg.current))


class Plans:
    """The three stored plans and the mission's current item; `version` counts changes (the navigator and
    the geofence rebuild from it)."""

    def __init__(self) -> None:
        self.items: dict[MissionType, tuple[PlanItem, ...]] = {t: () for t in MissionType}
        self.current_seq = 0
        self.version = 0

    def count(self, mission_type: MissionType) -> int:
        return len(self.items[mission_type])

    def store(self, mission_type: MissionType, items: list[PlanItem]) -> None:
        """Replace one plan (an upload completed, or a clear with no items); a mission's current item is
        the one flagged current, else the first (PX4's update_active_mission)."""
        items = [replace(it, seq=i) for i, it in enumerate(items)]
        self.items[mission_type] = tuple(items)
        if mission_type is MissionType.MISSION:
            flagged = [it.seq for it in items if it.current]
            self.current_seq = flagged[0] if flagged else 0
        self.version += 1

    def clear(self, mission_type: MissionType) -> None:
        self.store(mission_type, [])
