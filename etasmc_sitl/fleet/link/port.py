"""`VehiclePort`: what the flight's sequence and ticks need of one vehicle, and nothing else.

The MAVSDK link (`link.vehicles.VehicleLink`) is the real one; the flight-logic tests drive the same sequence
through a scripted fake (tests/fleet/fake_link.py) on a virtual clock. Commands return a fresh awaitable each
call and carry no deadline (the caller's `link.commands.command` adds it, and repeats on a lost answer); a
refusal raises `link.commands.CommandRefused` with the autopilot's result name (MAVSDK's: COMMAND_DENIED,
TEMPORARILY_REJECTED read as UNKNOWN, TIMEOUT ...).
"""

from __future__ import annotations

from collections.abc import Awaitable, Coroutine
from typing import Any, Protocol

from etasmc_sitl.fleet.link.setpoints import SetpointSender
from etasmc_sitl.fleet.link.telemetry import Latest


class VehiclePort(Protocol):
    sysid: int
    url: str                    # the link it was found on (two vehicles on one link share it)
    latest: Latest              # its telemetry, as the last messages said
    sender: SetpointSender      # its offboard velocity setpoints (never waits)
    setpoint_calls: int         # SetpointSender.send calls so far

    def arm(self) -> Awaitable[Any]: ...
    def takeoff(self) -> Awaitable[Any]: ...
    def land(self) -> Awaitable[Any]: ...
    def hold(self) -> Awaitable[Any]: ...
    def offboard_start(self) -> Awaitable[Any]: ...
    def offboard_stop(self) -> Awaitable[Any]: ...
    def set_takeoff_altitude(self, alt_m: float) -> Awaitable[Any]: ...
    def get_param(self, name: str, kind: str) -> Awaitable[float]: ...
    def set_velocity_ned(self, north_m_s: float, east_m_s: float, down_m_s: float, yaw_deg: float, *,
                         op: Any = None) -> Awaitable[Any]: ...
    async def set_odometry_rate(self, rate_hz: float) -> None: ...
    def telemetry_tasks(self, lockstep: bool = False) -> list[Coroutine[Any, Any, None]]: ...
