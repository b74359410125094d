"""PX4's flight modes as MAVSDK's telemetry names them (`FlightMode` enum member names), in groups the flight's
rules read: whose is a vehicle in a given mode (ours, its pilot's, a failsafe landing it)."""

from __future__ import annotations

OFFBOARD = "OFFBOARD"
UNKNOWN = "UNKNOWN"                # no heartbeat decoded yet
# a pilot flies it (a radio or a ground station's joystick)
MANUAL_MODES = frozenset({"MANUAL", "ALTCTL", "POSCTL", "ACRO", "STABILIZED", "RATTITUDE"})
# PX4 is landing it: Land, or its Descend failsafe (MAVSDK names both LAND)
LANDING_MODES = frozenset({"LAND"})


def piloted(mode: str) -> bool:
    return mode in MANUAL_MODES


def landing(mode: str) -> bool:
    return mode in LANDING_MODES
