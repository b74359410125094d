"""One vehicle's offboard velocity setpoints, handed to MAVSDK by a task of the flight (`SetpointSender.run`)."""

from __future__ import annotations

import asyncio
import logging
from typing import Any

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.link.commands import bounded

log = logging.getLogger(__name__)

SETPOINT_TIMEOUT_S = 2.0


class SetpointSender:
    """One vehicle's offboard velocity setpoints, handed to MAVSDK by a task of the flight (`run`).

    `send()` never waits: it keeps the newest setpoint and wakes the task, which passes it to MAVSDK's public
    `set_velocity_ned` (which MAVSDK then repeats at 20 Hz until the next one). The law's tick so never
    waits for MAVSDK's call, which its asyncio wrapper runs in a thread pool; a setpoint superseded before
    the task took it is not sent (the newer one is)."""

    def __init__(self, v: Any) -> None:
        """`v`: the vehicle (a `port.VehiclePort`: its `set_velocity_ned` and `setpoint_calls`)."""
        self.v = v
        self._latest: tuple[float, float, float, float] | None = None
        self._new = asyncio.Event()
        self.failures = 0

    def send(self, north_m_s: float, east_m_s: float, down_m_s: float, yaw_deg: float = 0.0) -> None:
        self._latest = (float(north_m_s), float(east_m_s), float(down_m_s), float(yaw_deg))
        self.v.setpoint_calls += 1
        self._new.set()

    async def run(self) -> None:
        v = self.v
        while True:
            await self._new.wait()
            self._new.clear()
            try:
                await bounded(v.set_velocity_ned(*self._latest), SETPOINT_TIMEOUT_S,
                              f"vehicle {v.sysid}: velocity setpoint")
            except LinkError as exc:     # counted; the vehicle's own failsafe handles a dead link
                self.failures += 1
                log.warning("%s", exc)
