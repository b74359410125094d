"""PX4 flight modes as MAVLink carries them, and the landed states of EXTENDED_SYS_STATE.

PX4 puts its mode into HEARTBEAT.custom_mode as `main << 16 | sub << 24` (px4_custom_mode.h);
DO_SET_MODE carries the same pair in param2 (main) and param3 (sub).
"""

from __future__ import annotations

import enum


class FlightMode(enum.Enum):
    """PX4 main/sub modes (only AUTO has sub modes)."""

    MANUAL = (1, 0)
    ALTCTL = (2, 0)
    POSCTL = (3, 0)
    ORBIT = (3, 1)            # PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT: MAV_CMD_DO_ORBIT flies it
    AUTO_READY = (4, 1)
    AUTO_TAKEOFF = (4, 2)
    AUTO_LOITER = (4, 3)      # "Hold"
    AUTO_MISSION = (4, 4)
    AUTO_RTL = (4, 5)
    AUTO_LAND = (4, 6)
    AUTO_FOLLOW_TARGET = (4, 8)
    AUTO_PRECLAND = (4, 9)
    ACRO = (5, 0)
    OFFBOARD = (6, 0)
    STABILIZED = (7, 0)

    @property
    def main(self) -> int:
        return self.value[0]

    @property
    def sub(self) -> int:
        return self.value[1]

    @property
    def custom_mode(self) -> int:
        """The HEARTBEAT custom_mode word."""
        return (self.main << 16) | (self.sub << 24)

    @property
    def is_auto(self) -> bool:
        return self.main == 4

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> "FlightMode | None":
        """The mode for a DO_SET_MODE (main, sub) pair; None when PX4 has no such mode."""
        if main != 4 and (main, sub) != FlightMode.ORBIT.value:
            sub = 0
        return _BY_MAIN_SUB.get((main, sub))


_BY_MAIN_SUB = {m.value: m for m in FlightMode}


class LandedState(enum.Enum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class OffboardLossAction(enum.Enum):
    """What COM_OBL_RC_ACT's value does (commander_params.c): 0 Position, 1 Altitude, 2 Manual (these need
    stick input, MANUAL_CONTROL; without it PX4 falls back to Hold), 3 Return, 4 Land, 5 Hold, 6 Terminate
    and 7 Disarm (both disarm here: no flight termination)."""

    POSITION = "position"
    ALTITUDE = "altitude"
    MANUAL = "manual"
    RETURN = "return"
    HOLD = "hold"
    LAND = "land"
    DISARM = "disarm"

    @classmethod
    def from_param(cls, value: int) -> "OffboardLossAction":
        return {0: cls.POSITION, 1: cls.ALTITUDE, 2: cls.MANUAL, 3: cls.RETURN, 4: cls.LAND,
                6: cls.DISARM, 7: cls.DISARM}.get(value, cls.HOLD)


class FailsafeAction(enum.Enum):
    """What a failsafe does (PX4's failsafe framework actions): NAV_RCL_ACT's and GF_ACTION's values map here."""

    NONE = "none"
    WARN = "warn"
    HOLD = "hold"
    RETURN = "return"
    LAND = "land"
    DISARM = "disarm"

    @classmethod
    def from_nav_rcl_act(cls, value: int) -> "FailsafeAction":
        """NAV_RCL_ACT: 0 disabled, 1 Hold, 2 Return, 3 Land, 5 terminate, 6 disarm (fromNavDllOrRclActParam)."""
        return {0: cls.NONE, 1: cls.HOLD, 2: cls.RETURN, 3: cls.LAND, 5: cls.DISARM, 6: cls.DISARM}.get(value, cls.HOLD)

    @classmethod
    def from_gf_action(cls, value: int) -> "FailsafeAction":
        """GF_ACTION: 0 none, 1 warning, 2 Hold, 3 Return, 4 terminate, 5 Land (fromGfActParam)."""
        return {0: cls.NONE, 1: cls.WARN, 2: cls.HOLD, 3: cls.RETURN, 4: cls.DISARM, 5: cls.LAND}.get(value, cls.WARN)
