"""One vehicle's offboard velocity setpoints, handed to MAVSDK by a task of the flight (`SetpointSender.run`)."""

from __future__ import annotations

import asyncio
import logging
import math
from typing import Any

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.link.commands import bounded
from etasmc_sitl.fleet.lockstep import participant
from etasmc_sitl.lockstep import op_key
from etasmc_sitl.fleet.modes import OFFBOARD

log = logging.getLogger(__name__)

SETPOINT_TIMEOUT_S = 2.0
# in lockstep the repetition is ours, on a grid of the vehicles' clock that the law's ticks share (every 0.1 s: at
# 20 and 50 Hz a tick; PX4 needs 2 Hz, its COM_OF_LOSS_T sees ten)
LOCKSTEP_REPEAT_S = 0.1


class SetpointSender:
    """One vehicle's offboard velocity setpoints, handed to MAVSDK by a task of the flight (`run`).

    `send()` never waits: it keeps the newest setpoint and wakes the task, which passes it to MAVSDK's public
    `set_velocity_ned` (which MAVSDK then repeats at 20 Hz until the next one). The law's tick so never
    waits for MAVSDK's call, which its asyncio wrapper runs in a thread pool; a setpoint superseded before
    the task took it is not sent (the newer one is). In lockstep `send()` notes the setpoint with the
    participant at once (fleet.lockstep: the vehicles' clock must not move before it has reached its vehicle,
    even while the task is still handing an older one to MAVSDK); a superseded one is forgotten."""

    def __init__(self, v: Any) -> None:
        """`v`: the vehicle (a `port.VehiclePort`: its `set_velocity_ned` and `setpoint_calls`)."""
        self.v = v
        self._latest: tuple[float, float, float, float] | None = None
        self._new = asyncio.Event()
        self._pending = None                 # lockstep: the noted operation of the setpoint not yet handed over
        self._repeat_at: asyncio.TimerHandle | None = None   # lockstep: the next repetition, on the vehicles' clock
        self.failures = 0

    def send(self, north_m_s: float, east_m_s: float, down_m_s: float, yaw_deg: float = 0.0) -> None:
        self._latest = (float(north_m_s), float(east_m_s), float(down_m_s), float(yaw_deg))
        self.v.setpoint_calls += 1
        self._note()
        self._new.set()

    def _note(self) -> None:
        p = participant()
        if p is None:
            return
        if self._pending is not None:
            p.forget(self._pending)
        self._pending = p.expect(self.v.sysid, "setpoint", op_key("setpoint", *self._latest[:3]))
        self._arm_repeat(p.t_s)

    def _arm_repeat(self, noted_s: float) -> None:
        """Lockstep: the repetition at the first multiple of LOCKSTEP_REPEAT_S of the vehicles' clock after
        `noted_s`, as a timer of the event loop, armed now: the loop's grant never lets vehicle time pass it, so
        it comes at that time in every run (a deadline taken only after MAVSDK's call returned would depend on
        the wall clock: it may have passed meanwhile, and a repetition at another time is another setpoint
        offer over an impaired link and another stop)."""
        if self._repeat_at is not None:
            self._repeat_at.cancel()
        loop = asyncio.get_running_loop()
        k = math.floor(noted_s / LOCKSTEP_REPEAT_S + 1e-6)
        self._repeat_at = loop.call_at(loop.loop_time((k + 1) * LOCKSTEP_REPEAT_S), self._repeat)

    def _repeat(self) -> None:
        """Lockstep, at a repetition's time: the newest setpoint again (noted as one of its own) while the vehicle
        is in OFFBOARD; else only the next repetition's timer."""
        self._repeat_at = None
        p = participant()
        if p is None:
            return
        if self._latest is None or self.v.latest.flight_mode != OFFBOARD:
            self._arm_repeat(p.t_s)
            return
        self._note()
        self._new.set()

    def close(self) -> None:
        """Cancel the repetition's timer (the flight's end)."""
        if self._repeat_at is not None:
            self._repeat_at.cancel()
            self._repeat_at = None

    async def run(self) -> None:
        """Until cancelled: each new setpoint to MAVSDK. In lockstep also the newest one again every LOCKSTEP_REPEAT_S
        of the vehicles' clock while the vehicle is in OFFBOARD (`_repeat`, a timer of the loop): MAVSDK's own
        repetition runs on the wall clock, which in lockstep at speed 'max' would leave PX4's offboard-loss timeout
        (vehicle time) unfed."""
        v = self.v
        try:
            while True:
                await self._new.wait()
                self._new.clear()
                op, self._pending = self._pending, None
                try:
                    await bounded(v.set_velocity_ned(*self._latest, op=op), SETPOINT_TIMEOUT_S,
                                  f"vehicle {v.sysid}: velocity setpoint")
                except LinkError as exc:     # counted; the vehicle's own failsafe handles a dead link
                    self.failures += 1
                    log.warning("%s", exc)
        finally:
            self.close()
