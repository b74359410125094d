"""A scripted vehicle for the flight logic's tests: the `VehiclePort` the flight drives, a toy multirotor behind
it, on the event loop's (virtual) clock. No MAVSDK, no socket, no thread: with `timebase.run_virtual` a whole
flight runs in a fraction of a second of CPU and no test of the flight's rules depends on the machine's load.

The toy: MAVSDK's repetition of the last setpoint while PX4 reports OFFBOARD; PX4's modes as MAVSDK names them (HOLD at boot, TAKEOFF, OFFBOARD, LAND, a pilot's POSCTL), arming,
offboard entry only with a setpoint stream (PX4's rule), the offboard-loss failsafe (no setpoint for
COM_OF_LOSS_T: HOLD), a first-order velocity loop, a land detector that disarms after COM_DISARM_LAND. What it
reports goes into its `latest` as the MAVSDK pumps would put it: ODOMETRY at the rate asked, the heartbeat's
mode and armed state, in_air, health, battery.

A test scripts it: `fake.at(t_s, action)` runs `action(fake)` at t_s of its own clock (a pilot's mode change, a
silence, a gust), `refuse` makes commands fail with an autopilot's result, `stuck` ignores setpoints, `drift_m_s`
pushes it, `silent` stops every report (a dead link: commands then time out).
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Callable

import numpy as np

from etasmc_sitl.fleet.link.commands import CommandRefused
from etasmc_sitl.fleet.link.setpoints import SetpointSender
from etasmc_sitl.fleet.link.telemetry import Latest
from etasmc_sitl.fleet.timebase import now
from etasmc_sitl.frames import paper_to_ned

STEP_S = 0.005
VELOCITY_TAU_S = 0.15
DEFAULT_PARAMS = {"COM_OF_LOSS_T": 1.0, "COM_OBL_RC_ACT": 5.0, "MPC_XY_VEL_MAX": 12.0, "COM_DISARM_LAND": 2.0,
                  "MIS_TAKEOFF_ALT": 2.5}


class FakeVehicle:
    def __init__(self, sysid: int, spawn_paper_m, *, url: str = "", odometry_hz: float = 100.0) -> None:
        self.sysid, self.url = sysid, url or f"fake://{sysid}"
        self.latest = Latest()
        self.sender = SetpointSender(self)
        self.setpoint_calls = 0
        self.pos = np.array(paper_to_ned(np.array([*spawn_paper_m[:2], 0.0])), float)
        self.vel = np.zeros(3)
        self.mode = "HOLD"
        self.armed = False
        self.params = dict(DEFAULT_PARAMS)
        self.odometry_hz = odometry_hz
        self.battery_percent = 100.0
        self.healthy = True
        self.silent = False
        self.stuck = False
        self.drift_m_s = np.zeros(3)
        self.refuse: dict[str, list[str]] = {}        # command -> results to answer with, in order
        self.commands: list[tuple[float, str]] = []   # (its clock, command) as received
        self.setpoints: list[tuple[float, tuple]] = []
        self._script: list[tuple[float, Callable]] = []
        self._t = 0.0                                 # its clock: time since boot
        self._boot = None
        self._setpoint_t = -math.inf
        self._setpoint = (0.0, 0.0, 0.0, 0.0)
        self._streaming = False                       # MAVSDK's repetition of the last setpoint (20 Hz)
        self._hold_at = self.pos.copy()
        self._ground_since = None
        self._climb_to = None
        self._next_odometry = 0.0

    # ------------------------------------------------------------------ the script
    def at(self, t_s: float, action: Callable[["FakeVehicle"], None]) -> "FakeVehicle":
        self._script.append((t_s, action))
        self._script.sort(key=lambda e: e[0])
        return self

    def set_mode(self, mode: str) -> None:
        self.mode = mode
        self._hold_at = self.pos.copy()

    @property
    def time_s(self) -> float:
        return self._t

    # ------------------------------------------------------------------ VehiclePort: commands
    async def _command(self, name: str) -> None:
        self.commands.append((self._t, name))
        if self.silent:
            await asyncio.Event().wait()              # no answer: the caller's deadline
        answers = self.refuse.get(name)
        if answers:
            raise CommandRefused(f"vehicle {self.sysid}: {name} failed: {answers[0]}", answers.pop(0))

    async def arm(self) -> None:
        await self._command("arm")
        if not self.healthy:
            raise CommandRefused(f"vehicle {self.sysid}: arm failed: COMMAND_DENIED", "COMMAND_DENIED")
        self.armed = True

    async def takeoff(self) -> None:
        await self._command("takeoff")
        self.mode = "TAKEOFF"
        self._climb_to = self.pos[2] - self.params["MIS_TAKEOFF_ALT"]

    async def land(self) -> None:
        await self._command("land")
        self.mode = "LAND"

    async def hold(self) -> None:
        await self._command("hold")
        self.set_mode("HOLD")

    async def offboard_start(self) -> None:
        await self._command("offboard_start")
        if self._t - self._setpoint_t > self.params["COM_OF_LOSS_T"]:
            raise CommandRefused(f"vehicle {self.sysid}: offboard start failed: COMMAND_DENIED", "COMMAND_DENIED")
        self.mode = "OFFBOARD"

    async def offboard_stop(self) -> None:
        await self._command("offboard_stop")
        self.set_mode("HOLD")

    async def set_takeoff_altitude(self, alt_m: float) -> None:
        await self._command("set_takeoff_altitude")
        self.params["MIS_TAKEOFF_ALT"] = float(alt_m)

    async def get_param(self, name: str, kind: str) -> float:
        await self._command(f"get {name}")
        if name not in self.params:
            raise CommandRefused(f"vehicle {self.sysid}: get {name} failed: NOT_FOUND", "NOT_FOUND")
        return self.params[name]

    async def set_velocity_ned(self, north_m_s: float, east_m_s: float, down_m_s: float, yaw_deg: float, *,
                               op=None) -> None:
        if self.silent:
            return
        self.setpoints.append((self._t, (north_m_s, east_m_s, down_m_s, yaw_deg)))
        self._setpoint = (north_m_s, east_m_s, down_m_s, yaw_deg)
        self._setpoint_t = self._t
        self._streaming = True

    async def set_odometry_rate(self, rate_hz: float) -> None:
        self.odometry_hz = float(rate_hz)

    def telemetry_tasks(self, lockstep: bool = False) -> list:
        return [self._fly()]

    # ------------------------------------------------------------------ the toy multirotor
    def _command_velocity(self) -> np.ndarray:
        hold = 1.5 * (self._hold_at - self.pos)
        if self.mode == "OFFBOARD" and self._streaming and not self.silent:
            self._setpoint_t = self._t             # MAVSDK repeats the last setpoint while PX4 says OFFBOARD
        if self.mode == "OFFBOARD":
            if self._t - self._setpoint_t > self.params["COM_OF_LOSS_T"]:
                self.set_mode("HOLD")              # PX4's offboard-loss failsafe (COM_OBL_RC_ACT: Hold)
                return 1.5 * (self._hold_at - self.pos)
            return np.zeros(3) if self.stuck else np.array(self._setpoint[:3])
        if self.mode == "TAKEOFF":
            if self.pos[2] <= self._climb_to + 0.02:
                self.set_mode("HOLD")
                return np.zeros(3)
            return np.array([0.0, 0.0, -1.0])
        if self.mode == "LAND":
            return np.array([0.0, 0.0, 0.7])
        return hold if self.armed and self.pos[2] < -0.01 else np.zeros(3)

    def step(self, dt: float) -> None:
        while self._script and self._script[0][0] <= self._t:
            self._script.pop(0)[1](self)
        if self.armed:
            cmd = self._command_velocity()
            self.vel += (cmd - self.vel) * min(1.0, dt / VELOCITY_TAU_S)
            self.pos += (self.vel + self.drift_m_s) * dt
        if self.pos[2] >= 0.0:                     # the ground (NED down)
            self.pos[2] = 0.0
            self.vel[2] = min(self.vel[2], 0.0)
            if self.armed and self.mode in ("LAND", "HOLD", "OFFBOARD") and self.vel[2] >= -0.05:
                self._ground_since = self._t if self._ground_since is None else self._ground_since
                if self._t - self._ground_since >= self.params["COM_DISARM_LAND"] and self.mode != "OFFBOARD" \
                        or self.mode == "OFFBOARD" and self._setpoint[2] > 0 and self._t - self._ground_since >= 0.5:
                    self.armed = False
            else:
                self._ground_since = None
        else:
            self._ground_since = None
        self._t += dt

    def _report(self) -> None:
        lt = self.latest
        lt.armed = self.armed
        lt.in_air = bool(self.armed and self.pos[2] < -0.05)
        lt.flight_mode = self.mode
        lt.health_ok = self.healthy
        lt.health_detail = f"armable={self.healthy}, local_position_ok=True"
        lt.battery_percent = self.battery_percent
        if self._t + 1e-9 >= self._next_odometry:
            self._next_odometry += 1.0 / self.odometry_hz
            lt.add_sample(round(self._t, 6), self.pos.copy(), tuple(float(v) for v in self.vel), (1.0, 0.0, 0.0, 0.0),
                          now())

    async def _fly(self) -> None:
        """Its physics and its reports, every STEP_S of the loop's clock, until cancelled."""
        while True:
            self.step(STEP_S)
            if not self.silent:
                self._report()
            await asyncio.sleep(STEP_S)
