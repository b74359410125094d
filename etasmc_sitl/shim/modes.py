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
        if main != 4:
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
    """What COM_OBL_RC_ACT's value does here. PX4's values 0-2 (Position, Altitude, Manual) need an RC,
    which a simulated vehicle has none of, so they fall back to Hold, as PX4 does without RC; 3 (Return)
    is not modelled and lands in place; 6 (Terminate) and 7 (Disarm) disarm."""

    HOLD = "hold"
    LAND = "land"
    DISARM = "disarm"

    @classmethod
    def from_param(cls, value: int) -> "OffboardLossAction":
        if value in (3, 4):
            return cls.LAND
        if value in (6, 7):
            return cls.DISARM
        return cls.HOLD
