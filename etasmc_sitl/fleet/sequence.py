"""The flight's steps before the law, each keyed to what PX4 reports (never to a sleep), on `VehiclePort`s:

  preflight  telemetry rates set (ODOMETRY at `links.telemetry_rate_hz`: twice the law's rate when every
             link carries it); every vehicle healthy, with local and home position and a battery
             report; the local frames put into the paper frame; MIS_TAKEOFF_ALT set
  gate       `preflight.py`: slot distance, battery, health, PX4 parameters, link budget; nothing arms
             unless every vehicle passes (`--dry-run` stops here and prints the table)
  takeoff    ground height read before arming; per vehicle (all at once) arm, armed reported, take
             off; until every vehicle is in the air at 90 % of the take-off altitude above its ground
             (indoors, `take_off_offboard`: arm in OFFBOARD and climb on setpoints)
  offboard   per vehicle: a zero-velocity setpoint stream at 20 Hz for OFFBOARD_PRESTREAM_S of
             vehicle time, then offboard start (repeated while PX4 refuses: TEMPORARILY_REJECTED or
             a lost answer) until its heartbeat reports OFFBOARD
The landing is `landing.py`; the order of the steps and the phases, `flight.py`.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math

from etasmc_sitl import rotations
from etasmc_sitl.errors import LinkError
from etasmc_sitl.fleet import preflight as pf
from etasmc_sitl.fleet.inputs import CentralInputs, Fleet
from etasmc_sitl.fleet.link.commands import command
from etasmc_sitl.fleet.link.mocap import MocapSource
from etasmc_sitl.fleet.link.port import VehiclePort
from etasmc_sitl.fleet.link.telemetry import NO_HEALTH_REPORT
from etasmc_sitl.fleet.links import (GROUND_ODOMETRY_BUDGET_HZ, TELEMETRY_PER_LAW_TICK, ground_station_ok,
                                     link_budgets)
from etasmc_sitl.fleet.lockstep import participant
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.fleet.modes import OFFBOARD
from etasmc_sitl.fleet.state import FlightState
from etasmc_sitl.fleet.tasks import run_all
from etasmc_sitl.fleet.timebase import Pace, now, wait_until, wait_vehicle_time

log = logging.getLogger(__name__)

SAFETY_TIMEOUT_S = 5.0
MAVSDK_SETPOINT_RATE_HZ = 20.0   # MAVSDK repeats the last offboard setpoint at this wall rate
# PX4 enters OFFBOARD only with a setpoint stream of at least 2 Hz already arriving; PX4's own ROS 2
# offboard example (px4_ros_com offboard_control.cpp) streams for 1 s (10 setpoints at 10 Hz) first.
OFFBOARD_PRESTREAM_S = 1.0
PRESTREAM_PERIOD_S = 1.0 / MAVSDK_SETPOINT_RATE_HZ
# offboard start is repeated while PX4 refuses it for now (MAVSDK reads TEMPORARILY_REJECTED as
# UNKNOWN or COMMAND_DENIED), its answer was lost, or MAVSDK forgot the pre-stream's setpoint: any heartbeat
# without OFFBOARD resets MAVSDK's offboard state (OffboardImpl::process_heartbeat -> stop_sending_setpoints), so
# one arriving between a set_velocity_ned and start() makes start() answer NO_SETPOINT_SET until the stream's next
# setpoint (seen in lockstep on a loaded machine: the simulator's keep-alive heartbeat while standing still)
OFFBOARD_RETRY = frozenset({"TIMEOUT", "BUSY", "COMMAND_DENIED", "UNKNOWN", "NO_SETPOINT_SET"})
OFFBOARD_ATTEMPTS = 8
HEALTH_WAIT_S = 5.0              # for every vehicle to report armable before the gate judges it


def yaw_deg(q_wxyz: tuple[float, float, float, float]) -> float:
    yaw = math.degrees(rotations.yaw_from_quat(q_wxyz))
    return yaw if math.isfinite(yaw) else 0.0


class Sequence:
    """The steps of one flight on `fleet` (module docstring). `inputs` places the frames and gives positions;
    `mocap` the motion-capture client, if the positions come from one."""

    def __init__(self, mission: Mission, algorithm: str, fleet: Fleet, state: FlightState, inputs: CentralInputs, *,
                 pace: Pace, telemetry_rate_hz: float, urls: list[str], preflight_csv, mocap: MocapSource | None) -> None:
        self.m, self.algorithm, self.fleet, self.state, self.inputs = mission, algorithm, fleet, state, inputs
        self.pace, self.telemetry_rate_hz, self.urls = pace, telemetry_rate_hz, urls
        self.preflight_csv, self.mocap = preflight_csv, mocap
        self.checks: list[pf.VehicleCheck] = []

    def _within_vehicle_s(self, predicate, vehicle_s: float, what: str):
        return self.pace.within_vehicle_s(predicate, list(self.fleet), vehicle_s, what, self.m.safety.vehicle_timeout_s)

    # ------------------------------------------------------------------ preflight
    def missing(self, i: int) -> list[str]:
        """What follower i's vehicle has not reported yet that the flight needs before its gate."""
        lt = self.fleet[i].latest
        need_home = self.m.frame.mode == "home_offsets"
        body = self.inputs.bodies[i] if self.mocap is not None else ""
        seen = self.mocap is None or self.mocap.bodies[body].pos_m is not None
        return [what for what, ok in (
            ("a health report", lt.health_detail != NO_HEALTH_REPORT),
            ("ODOMETRY (position and clock)", lt.time_s is not None),
            ("BATTERY_STATUS", math.isfinite(lt.battery_percent)),
            ("HOME_POSITION", lt.home_lat_lon_alt is not None or not need_home),
            (f"its motion-capture body {body!r} in the mocap frames", seen)) if not ok]

    async def preflight(self) -> None:
        rate = self.telemetry_rate_hz
        law_rate = self.m.law.rate_hz
        if rate < TELEMETRY_PER_LAW_TICK * law_rate and participant() is None:
            high = TELEMETRY_PER_LAW_TICK * law_rate
            if not ground_station_ok(len(self.fleet), high, self.pace.speed):
                why = (f"{len(self.fleet)} vehicles x {high:g} Hz at speed {self.pace.speed:g} would be more than the "
                       f"ground station's {GROUND_ODOMETRY_BUDGET_HZ:g} samples per wall second")
            else:
                budgets = link_budgets(self.urls, len(self.fleet), high, self.m.safety.link_bytes_per_s)
                why = "the links cannot carry it: " + "; ".join(b.describe() for b in budgets)
            log.warning("ODOMETRY at %g Hz, the law's rate, not %g Hz (%s): a late or lost sample costs no tick, it is "
                        "extrapolated by its velocity for up to %.0f ms", rate, high, why, 2e3 / rate)
        for v in self.fleet:
            await v.set_odometry_rate(rate)
        try:
            await wait_until(lambda: not any(self.missing(i) for i in self.fleet.followers),
                             self.m.safety.connect_timeout_s,
                             "every vehicle's health report, position, clock, battery and home"
                             + (" and its mocap body" if self.mocap is not None else ""))
        except LinkError as exc:
            raise LinkError(f"{exc}: " + "; ".join(f"vehicle {v.sysid} lacks {', '.join(self.missing(i))}"
                                                    for i, v in self.fleet.items() if self.missing(i))) from None
        # PX4 reports armable once its own checks pass (a few seconds after boot on a real vehicle); one
        # that stays unhealthy is refused by the gate, which names why
        with contextlib.suppress(LinkError):
            await wait_until(lambda: all(v.latest.health_ok for v in self.fleet), HEALTH_WAIT_S, "health")
        self.inputs.place()
        alt = self.m.sequence.takeoff_alt_m
        for v in self.fleet:
            await command(lambda v=v: v.set_takeoff_altitude(alt), SAFETY_TIMEOUT_S,
                          f"vehicle {v.sysid}: set takeoff altitude")

    async def healthy_in_offboard(self) -> None:
        """Indoors, after OFFBOARD on the ground: PX4's health follows the mode within a report or two."""
        with contextlib.suppress(LinkError):
            await wait_until(lambda: all(v.latest.health_ok for v in self.fleet), self.pace.wall(3.0),
                             "every vehicle armable in OFFBOARD")

    # ------------------------------------------------------------------ the gate
    async def gate(self) -> list[pf.VehicleCheck]:
        """Every pre-arm check of every vehicle; PreflightRefused (nothing armed) when any fails."""
        fleet = self.fleet
        budgets = link_budgets(self.urls, len(fleet), self.telemetry_rate_hz, self.m.safety.link_bytes_per_s) \
            if self.urls else []
        pos = self.inputs.positions()
        own = self.inputs.paper_positions()
        forwarding = self.mocap is not None and self.m.positions.mocap.forward != "none"
        checks = []
        for p, (i, v) in enumerate(fleet.items()):
            params, problems = await pf.read_params(v, mocap=forwarding)
            if self.mocap is not None:
                problems += pf.body_problems(self.inputs.bodies[i], pos[i], own[i])
            if forwarding:
                problems += pf.shared_link_problems(v, list(fleet))
            link = budgets[min(p * len(budgets) // len(fleet), len(budgets) - 1)] if budgets else None
            checks.append(pf.check_vehicle(self.m, i, v, pos[i], params, problems, link))
        self.checks = checks
        pf.write_csv(checks, self.preflight_csv)
        table = pf.format_table(checks)
        problems = [f"follower {c.follower} (sysid {c.sysid}): {p}" for c in checks for p in c.problems]
        if problems:
            raise pf.PreflightRefused(problems, table)
        return checks

    # ------------------------------------------------------------------ take-off
    async def _arm(self, v: VehiclePort) -> None:
        await command(v.arm, 10.0, f"vehicle {v.sysid}: arm")
        await wait_until(lambda: v.latest.armed, self.pace.wall(3.0), f"vehicle {v.sysid} to report armed")

    async def take_off(self) -> None:
        """PX4's Takeoff mode, every vehicle at once."""
        alt = self.m.sequence.takeoff_alt_m
        ground = {i: float(v.latest.pos_ned_m[2]) for i, v in self.fleet.items()}     # before anything arms
        self.state.armed_any = True                                      # from here on, land on the way out

        async def one(v: VehiclePort) -> None:
            await self._arm(v)
            await command(v.takeoff, 10.0, f"vehicle {v.sysid}: takeoff")

        await run_all([one(v) for v in self.fleet])
        await self._within_vehicle_s(
            lambda: all(v.latest.in_air and ground[i] - v.latest.pos_ned_m[2] >= 0.9 * alt
                        for i, v in self.fleet.items()),
            self.m.safety.takeoff_timeout_s,
            f"every vehicle in the air at {0.9 * alt:.2f} m or more above its ground: "
            + ", ".join(f"{v.sysid}: {ground[i] - v.latest.pos_ned_m[2]:.2f} m, in_air={v.latest.in_air}"
                        for i, v in self.fleet.items()))

    async def take_off_offboard(self) -> None:
        """Indoor take-off without PX4's Takeoff mode, the vehicles already in OFFBOARD on the ground
        (`start_offboard`): arm in OFFBOARD, climb at `climb_m_s` until 95 % of the take-off altitude above
        the vehicle's own ground, then hold (zero velocity). Needs only a local position (the mocap's)."""
        seq = self.m.sequence
        alt = seq.takeoff_alt_m
        ground = {i: float(v.latest.pos_ned_m[2]) for i, v in self.fleet.items()}     # before anything arms
        self.state.armed_any = True
        yaw = self.state.yaw_deg

        async def one(i: int, v: VehiclePort) -> None:
            await self._arm(v)
            v.sender.send(0.0, 0.0, -seq.climb_m_s, yaw[i])
            await self._within_vehicle_s(lambda: ground[i] - v.latest.pos_ned_m[2] >= 0.95 * alt,
                                         self.m.safety.takeoff_timeout_s,
                                         f"vehicle {v.sysid} at {0.95 * alt:.2f} m above its ground (climbing in "
                                         "OFFBOARD)")
            v.sender.send(0.0, 0.0, 0.0, yaw[i])

        await run_all([one(i, v) for i, v in self.fleet.items()])

    # ------------------------------------------------------------------ offboard
    async def start_offboard(self) -> None:
        async def stream(i: int, v: VehiclePort) -> None:
            # MAVSDK stops its own repetition at the first heartbeat without OFFBOARD (OffboardImpl::
            # process_heartbeat), so until PX4 reports OFFBOARD the stream is ours
            while True:
                v.sender.send(0.0, 0.0, 0.0, self.state.yaw_deg[i])
                await asyncio.sleep(PRESTREAM_PERIOD_S)

        async def start(v: VehiclePort) -> None:
            t_start = v.latest.pos_time_s
            await wait_vehicle_time(v, t_start + OFFBOARD_PRESTREAM_S,
                                    self.pace.wall(self.m.safety.vehicle_timeout_s + OFFBOARD_PRESTREAM_S))
            await command(v.offboard_start, 5.0, f"vehicle {v.sysid}: offboard start",
                          attempts=OFFBOARD_ATTEMPTS, retry_on=OFFBOARD_RETRY, pause_s=0.2)
            await wait_until(lambda: v.latest.flight_mode == OFFBOARD, self.pace.wall(3.0),
                             f"vehicle {v.sysid} to report OFFBOARD (it reports {v.latest.flight_mode})")

        async def one(i: int, v: VehiclePort) -> None:
            self.state.yaw_deg[i] = yaw_deg(v.latest.q_wxyz)
            async with asyncio.TaskGroup() as tg:
                streaming = tg.create_task(stream(i, v), name=f"prestream-{v.sysid}")
                try:
                    await start(v)
                finally:
                    streaming.cancel()
            self.state.offboard_began(i, now())

        await run_all([one(i, v) for i, v in self.fleet.items()])
