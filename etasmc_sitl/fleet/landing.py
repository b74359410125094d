"""The landing: whatever ended the flight (its end, a signal, a safety stop, an error), every vehicle we still
command and that answers stops offboard (Hold) and lands; then the flight waits for every one to report landed
and disarmed, under `[safety] land_timeout_s`, and for any taken-over vehicle that PX4 is landing on its own.

A second stop request during the wait stops waiting (the vehicles were told to land). A vehicle that fell silent
is asked once; one whose link is known to be gone (the simulator ended) is not asked at all. The decentralized
ground station lands an orphaned follower's vehicle with the same `land_one` and `wait_down`.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable
from dataclasses import dataclass

from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet.link.commands import command
from etasmc_sitl.fleet.link.port import VehiclePort
from etasmc_sitl.fleet.modes import OFFBOARD, landing, piloted
from etasmc_sitl.fleet.tasks import first_of
from etasmc_sitl.fleet.timebase import Pace, now

log = logging.getLogger(__name__)

SAFETY_TIMEOUT_S = 5.0
SILENT_ATTEMPT = (1, 2.0)          # a vehicle heard from lately is asked until it answers; a silent one once


def down(v: VehiclePort) -> bool:
    """Landed and disarmed, or a pilot flies it now (the landing is not ours to wait for)."""
    lt = v.latest
    return piloted(lt.flight_mode) or (not lt.armed and not lt.in_air)


@dataclass
class LandingPlan:
    """How to land: in OFFBOARD (indoors: `descent_m_s` down) or by PX4's Land; the vehicles' silence limit."""

    offboard_descent_m_s: float | None      # None: PX4's Land mode
    silent_after_s: float                   # the ground station's clock: no telemetry this long = silent


async def land_one(v: VehiclePort, plan: LandingPlan, *, in_offboard_before: bool, yaw_deg: float = 0.0,
                   gone: bool = False) -> str:
    """Tell vehicle `v` to land (never raises for the link): "" when it was told (or needs nothing), else what
    happened instead. `in_offboard_before`: we had it in OFFBOARD (offboard stop first); `gone`: its link is known
    to be dead (nothing is sent)."""
    lt = v.latest
    if piloted(lt.flight_mode) or down(v):
        return ""
    if gone:
        return "its link is gone: not told to land"
    if plan.offboard_descent_m_s is not None and lt.flight_mode == OFFBOARD:
        # indoors: descend in OFFBOARD (PX4's Hold, which `offboard stop` asks for, needs a global position); PX4's
        # land detector disarms it on the ground
        v.sender.send(0.0, 0.0, plan.offboard_descent_m_s, yaw_deg)
        return ""
    attempts, timeout_s = SILENT_ATTEMPT if now() - lt.wall_s > plan.silent_after_s else (3, SAFETY_TIMEOUT_S)
    if lt.flight_mode == OFFBOARD or in_offboard_before:
        try:
            await command(v.offboard_stop, timeout_s, f"vehicle {v.sysid}: offboard stop", attempts=attempts)
        except LinkError as exc:
            log.warning("vehicle %d: offboard stop failed: %s", v.sysid, exc)
    if lt.in_air or lt.armed:
        try:
            await command(v.land, timeout_s, f"vehicle {v.sysid}: land", attempts=attempts)
        except LinkError as exc:
            log.warning("vehicle %d: land failed: %s", v.sysid, exc)
            return f"land failed: {exc}"
    return ""


async def wait_down(vehicles: list[VehiclePort], pace: Pace, land_timeout_s: float, vehicle_timeout_s: float,
                    silent_after_s: float, second_stop: asyncio.Event | None, *, simulated: bool,
                    gone: Callable[[], bool] = lambda: False) -> str:
    """Until every one of `vehicles` is down (or silent, or its link gone), under `land_timeout_s` of vehicle
    time; a second stop request ends the wait. "" when every one came down, else what was left undone."""

    def silent(v: VehiclePort) -> bool:
        return gone() or now() - v.latest.wall_s > silent_after_s

    def waiting() -> list[VehiclePort]:
        return [v for v in vehicles if not down(v) and not silent(v)]

    note = ""
    wait = pace.within_vehicle_s(lambda: not waiting(), vehicles, land_timeout_s,
                                 f"every vehicle landed and disarmed within [safety] land_timeout_s = "
                                 f"{land_timeout_s:g} s", vehicle_timeout_s)
    try:
        if second_stop is None:
            await wait
        else:
            first, _ = await first_of(wait, second_stop.wait())
            if first == 1:
                left = [v.sysid for v in waiting()]
                if simulated:
                    note = (f"second interrupt: not waiting for vehicles {left} to touch down and disarm; the "
                            "simulator stops now with them where they are (its stop record shows them)")
                else:
                    note = (f"second interrupt: not waiting for vehicles {left} to touch down and disarm "
                            "(Land was sent; PX4 lands them on its own)")
                log.warning("%s", note)
    except LinkError as exc:
        note = str(exc) + ": still up " + str([v.sysid for v in waiting()])
        log.error("%s", note)
    unconfirmed = [v.sysid for v in vehicles if silent(v) and not down(v)]
    if unconfirmed:
        why = "their link is gone" if gone() else "fell silent"
        note = (note + "; " if note else "") + f"vehicles {unconfirmed} {why}: landing not confirmed"
    return note


def landing_by_px4(v: VehiclePort) -> bool:
    """A vehicle PX4 is landing on its own (Land, or its Descend failsafe)."""
    return landing(v.latest.flight_mode)
