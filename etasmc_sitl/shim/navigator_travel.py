"""How the navigator flies: to a point, along a straight line, through the plant's AUTO guidance.

Travel follows PX4's auto flight task (src/modules/flight_mode_manager/tasks/Auto/FlightTaskAuto.cpp) in
its simplest form: a position setpoint (`Carrot`) that moves along the straight line to the target at
MPC_XY_CRUISE (or the item's speed, DO_CHANGE_SPEED), climbs at MPC_Z_V_AUTO_UP and descends at
MPC_Z_V_AUTO_DN, accelerates and brakes at MPC_ACC_HOR, with its velocity as the feed-forward; the
heading turns toward the target while travelling (PX4's MIS_YAWMODE 0) or to the item's yaw. No jerk
limit and no smoothing at the corners (PX4's trajectory is smoother; the path and the arrival are the
same). A task begins where the vehicle is; a mission or a go-to started on the ground takes off first
(TAKEOFF guidance, as the commander's Takeoff mode flies it).

`Travel` is the base of `etasmc_sitl.shim.navigator.Navigator` and of its mission and Return parts: what
it flies (`Task`), the moving setpoint and its heading, arrival at a point, a plan item's altitude; the
state is the navigator's, set in `Navigator.__init__`. Positions are in the plant's NED frame;
`GeoFrame` converts global coordinates (the caller's projection).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.rotations import wrap_pi
from etasmc_sitl.shim.plan import PlanItem

Vec3 = tuple[float, float, float]
YAW_TRAVEL_MIN_M = 2.0          # turn toward the target only when farther than this (horizontally)
MAX_CARROT_LEAD_S = 1.5         # the moving setpoint stays within this many seconds of travel of the vehicle


class GeoFrame(Protocol):
    """Global coordinates <-> the plant frame, and where home is."""

    def to_plant(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Vec3: ...

    def home_plant_ned_m(self) -> Vec3: ...

    def home_alt_amsl_m(self) -> float: ...

    def set_home(self, plant_ned_m: Vec3) -> None: ...


class Task(enum.Enum):
    """What the navigator is flying."""

    IDLE = "idle"
    MISSION = "mission"
    REPOSITION = "reposition"
    ORBIT = "orbit"
    RTL = "rtl"


@dataclass(frozen=True, slots=True)
class NavOutput:
    """What to fly now: a plant guidance, its setpoint (AUTO) or take-off height (TAKEOFF)."""

    guidance: Guidance
    setpoint: Setpoint | None = None
    takeoff_alt_m: float | None = None


@dataclass(slots=True)
class Carrot:
    """A position setpoint moving toward a target at a limited speed and acceleration."""

    pos: Vec3
    speed_m_s: float = 0.0

    def step(self, target: Vec3, vehicle: Vec3, dt: float, v_xy: float, v_up: float, v_dn: float,
             acc: float, kp: float = 0.0) -> tuple[Vec3, Vec3]:
        """Move toward `target`; (setpoint position, velocity feed-forward). The feed-forward is the
        carrot's speed less what the position loop (gain `kp`) adds for the vehicle's lag behind it, so the
        vehicle travels at the carrot's speed, not faster."""
        d = [target[i] - self.pos[i] for i in range(3)]
        dist = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        if dist < 1e-6:
            self.pos, self.speed_m_s = target, 0.0
            return target, (0.0, 0.0, 0.0)
        u = [c / dist for c in d]
        h = math.hypot(u[0], u[1])
        limit = v_xy / h if h > 1e-9 else math.inf
        vz = v_up if u[2] < 0.0 else v_dn
        if abs(u[2]) > 1e-9:
            limit = min(limit, vz / abs(u[2]))
        a = acc if h > 0.5 else min(acc, 2.0 * vz)
        speed = min(limit, self.speed_m_s + a * dt, math.sqrt(2.0 * a * dist))
        lead = math.dist(self.pos, vehicle)
        if lead > max(1.0, speed * MAX_CARROT_LEAD_S):     # the vehicle fell behind: wait for it
            speed = min(speed, self.speed_m_s)
            if lead > 2.0 * max(1.0, speed * MAX_CARROT_LEAD_S):
                speed = 0.0
        step = min(speed * dt, dist)
        self.pos = tuple(self.pos[i] + u[i] * step for i in range(3))
        self.speed_m_s = speed
        behind = sum(u[i] * (self.pos[i] - vehicle[i]) for i in range(3))     # how far the vehicle lags, along u
        ff = max(0.0, speed - kp * max(behind, 0.0))
        return self.pos, tuple(u[i] * ff for i in range(3))


class Travel:
    """Flying to a point: the base of `Navigator` and its parts."""

    task: Task
    _geo: GeoFrame
    _param: Callable[[str], float]
    _carrot: Carrot | None
    _speed_m_s: float | None
    _last_s: float | None
    _yaw_rad: float | None
    _last_setpoint: Setpoint | None

    def _begin(self, task: Task, st: VehicleState) -> None:
        self.task = task
        self._carrot = Carrot(st.pos_ned_m)
        self._last_s = st.time_s
        self._yaw_rad = st.yaw_rad

    def _cruise(self) -> float:
        v = self._speed_m_s if self._speed_m_s is not None else self._param("MPC_XY_CRUISE")
        return min(v, self._param("MPC_XY_VEL_MAX"))

    def _travel(self, st: VehicleState, dt: float, target: Vec3, yaw_rad: float | None) -> NavOutput:
        c = self._carrot or Carrot(st.pos_ned_m)
        self._carrot = c
        pos, vel = c.step(target, st.pos_ned_m, dt, self._cruise(), self._param("MPC_Z_V_AUTO_UP"),
                          self._param("MPC_Z_V_AUTO_DN"), self._param("MPC_ACC_HOR"), self._param("MPC_XY_P"))
        dn, de = target[0] - st.pos_ned_m[0], target[1] - st.pos_ned_m[1]
        if math.hypot(dn, de) > YAW_TRAVEL_MIN_M:       # travelling: face the target (MIS_YAWMODE 0)
            self._yaw_rad = math.atan2(de, dn)
        elif yaw_rad is not None:                        # there: the item's heading
            self._yaw_rad = wrap_pi(yaw_rad)
        sp = Setpoint(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=self._yaw_rad)
        self._last_setpoint = sp
        return NavOutput(Guidance.AUTO, sp)

    def _hold_here(self, st: VehicleState, dt: float) -> NavOutput:
        target = self._carrot.pos if self._carrot is not None else st.pos_ned_m
        return self._travel(st, dt, target, None)

    def _takeoff_first(self, st: VehicleState, height_m: float) -> NavOutput:
        self._carrot = Carrot((st.pos_ned_m[0], st.pos_ned_m[1], self._geo.home_plant_ned_m()[2] - height_m))
        self._last_setpoint = Setpoint(pos_ned_m=self._carrot.pos)
        return NavOutput(Guidance.TAKEOFF, takeoff_alt_m=height_m)

    def _arrived(self, st: VehicleState, target: Vec3, radius_m: float) -> bool:
        p = st.pos_ned_m
        return (math.hypot(p[0] - target[0], p[1] - target[1]) <= radius_m
                and abs(p[2] - target[2]) <= self._param("NAV_MC_ALT_RAD") + 1e-6)

    def _alt_amsl(self, it: PlanItem) -> float:
        return it.z + self._geo.home_alt_amsl_m() if it.alt_relative else it.z
