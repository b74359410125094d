"""PX4's navigator for one multicopter, with no MAVLink in it: AUTO.MISSION, Hold's go-to (DO_REPOSITION),
orbit (DO_ORBIT) and AUTO.RTL, flown through the same guidance as every other mode.

What the navigator decides is a `NavOutput` per commander tick: the plant guidance to fly (TAKEOFF and
LAND as the commander's own Takeoff and Land modes fly them, AUTO with a `Setpoint` for everything that
travels) and nothing of how it travels. `Navigator` holds the state, the requests and the tick, and flies
go-to and orbit; its other parts, one job each:

    navigator_travel    the base of them all: flying to a point (PX4's auto flight task), what it flies
    navigator_mission   the mission item by item, and its progress for the mission protocol
    navigator_rtl       Return, to home or the closest rally point

Go-to (navigator_main.cpp, VEHICLE_CMD_DO_REPOSITION): travel to the point (a NaN coordinate keeps the
current one) at param1 m/s (-1: MPC_XY_CRUISE) and hold there; param4 yaw (rad, NaN: toward the target).
On the ground (armed) it takes off first. Orbit (FlightTaskOrbit): a circle of param1 m (NaN: the
current distance to the centre) at param2 m/s about a centre, heading toward the centre.

Positions are in the plant's NED frame; `GeoFrame` converts global coordinates (the caller's projection).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass

from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.rotations import wrap_pi
from etasmc_sitl.shim.navigator_mission import ItemRun, MissionItems, MissionState, NavEvents
from etasmc_sitl.shim.navigator_rtl import ReturnToLaunch, Rtl
from etasmc_sitl.shim.navigator_travel import Carrot, GeoFrame, NavOutput, Task, Vec3
from etasmc_sitl.shim.plan import MissionType, Plans

# the names other modules take from here (defined in the navigator's parts)
__all__ = ["GeoFrame", "MissionState", "NavEvents", "NavOutput", "Navigator", "Task", "Vec3"]

_log = logging.getLogger(__name__)


@dataclass(slots=True)
class _Orbit:
    center: Vec3
    radius_m: float
    speed_m_s: float
    angle_rad: float


class Navigator(MissionItems, ReturnToLaunch):
    """One vehicle's navigator. `param(name)` reads a parameter (MPC_XY_CRUISE, NAV_ACC_RAD, ...)."""

    def __init__(self, plans: Plans, geo: GeoFrame, param: Callable[[str], float]) -> None:
        self.plans = plans
        self._geo = geo
        self._param = param
        self.task = Task.IDLE
        self.events = NavEvents()
        self.notices: list[str] = []              # for the operator (the commander says them)
        self.return_requested = False             # a mission's NAV_RETURN_TO_LAUNCH: the commander enters Return
        self.reached_seq = -1
        self.mission_complete = False
        self._run: ItemRun | None = None
        self._carrot: Carrot | None = None
        self._speed_m_s: float | None = None     # DO_CHANGE_SPEED / reposition speed (None: MPC_XY_CRUISE)
        self._jumps: dict[int, int] = {}          # DO_JUMP seq -> jumps done
        self._plan_version = plans.version
        self._reposition: Vec3 | None = None
        self._reposition_yaw: float | None = None
        self._rtl: Rtl | None = None
        self._orbit: _Orbit | None = None
        self._last_s: float | None = None
        self._yaw_rad: float | None = None
        self._last_setpoint: Setpoint | None = None

    # ================================================================== what it reports
    def position_target(self) -> Setpoint | None:
        """The setpoint the navigator flies now (for POSITION_TARGET_LOCAL_NED), None when idle."""
        return self._last_setpoint if self.task is not Task.IDLE else None

    # ================================================================== requests
    def reposition(self, st: VehicleState, target: Vec3, speed_m_s: float | None, yaw_rad: float | None) -> None:
        self._reposition = target
        self._reposition_yaw = yaw_rad
        self._speed_m_s = speed_m_s
        self._begin(Task.REPOSITION, st)

    def orbit(self, st: VehicleState, center: Vec3, radius_m: float, speed_m_s: float) -> None:
        p = st.pos_ned_m
        angle = math.atan2(p[1] - center[1], p[0] - center[0])
        self._orbit = _Orbit(center, radius_m, speed_m_s, angle)
        self._begin(Task.ORBIT, st)

    def set_speed(self, speed_m_s: float | None) -> None:
        """DO_CHANGE_SPEED: travel at this ground speed from now on (None: MPC_XY_CRUISE)."""
        self._speed_m_s = speed_m_s

    def stop(self) -> None:
        """The commander left the navigator's modes: a mission keeps its current item (it resumes there)."""
        if self.task is Task.REPOSITION:
            self._speed_m_s = None
        self.task = Task.IDLE
        self._carrot = None
        self._rtl = None
        self._orbit = None
        self._reposition = None
        self._last_s = None
        if self._run is not None:
            self._run = None

    # ================================================================== the tick
    def update(self, st: VehicleState) -> NavOutput | None:
        """What to fly now (None: nothing; the commander keeps what it has)."""
        if self.task is Task.IDLE:
            return None
        dt = 0.0 if self._last_s is None else max(0.0, st.time_s - self._last_s)
        self._last_s = st.time_s
        if self.task is Task.MISSION:
            if self.plan_changed() and self.plans.count(MissionType.MISSION) == 0:
                return self._hold_here(st, dt)
            return self._mission(st, dt)
        if self.task is Task.RTL:
            return self._return(st, dt)
        if self.task is Task.ORBIT:
            return self._circle(st, dt)
        target = self._reposition
        if st.landed:
            return self._takeoff_first(st, max(self._param("MIS_TAKEOFF_ALT"),
                                                self._geo.home_plant_ned_m()[2] - target[2]))
        return self._travel(st, dt, target, self._reposition_yaw)

    # ----------------------------------------------------------------- Orbit
    def _circle(self, st: VehicleState, dt: float) -> NavOutput:
        o = self._orbit
        o.angle_rad = wrap_pi(o.angle_rad + o.speed_m_s / max(o.radius_m, 0.1) * dt)
        ca, sa = math.cos(o.angle_rad), math.sin(o.angle_rad)
        pos = (o.center[0] + o.radius_m * ca, o.center[1] + o.radius_m * sa, o.center[2])
        vel = (-o.speed_m_s * sa, o.speed_m_s * ca, 0.0)
        p = st.pos_ned_m
        if math.dist(p, pos) > 2.0 * max(1.0, o.speed_m_s):      # not on the circle yet: go there first
            return self._travel(st, dt, pos, None)
        self._carrot = Carrot(pos, o.speed_m_s)
        yaw = math.atan2(o.center[1] - p[1], o.center[0] - p[0])
        sp = Setpoint(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=yaw)
        self._last_setpoint = sp
        return NavOutput(Guidance.AUTO, sp)
