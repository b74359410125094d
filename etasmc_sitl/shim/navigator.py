"""PX4's navigator for one multicopter, with no MAVLink in it: AUTO.MISSION, Hold's go-to (DO_REPOSITION),
orbit (DO_ORBIT) and AUTO.RTL, flown through the same guidance as every other mode.

What the navigator decides is a `NavOutput` per commander tick: the plant guidance to fly (TAKEOFF and
LAND as the commander's own Takeoff and Land modes fly them, AUTO with a `Setpoint` for everything that
travels) and nothing of how it travels. Travel follows PX4's auto flight task (src/modules/
flight_mode_manager/tasks/Auto/FlightTaskAuto.cpp) in its simplest form: a position setpoint that moves
along the straight line to the target at MPC_XY_CRUISE (or the item's speed, DO_CHANGE_SPEED), climbs at
MPC_Z_V_AUTO_UP and descends at MPC_Z_V_AUTO_DN, accelerates and brakes at MPC_ACC_HOR, with its
velocity as the feed-forward; the heading turns toward the target while travelling (PX4's MIS_YAWMODE 0)
or to the item's yaw. No jerk limit and no smoothing at the corners (PX4's trajectory is smoother; the
path and the arrival are the same).

Mission (src/modules/navigator/mission.cpp, mission_block.cpp): items in order from the current one;
NAV_TAKEOFF climbs vertically to its altitude (on the ground; in the air it is flown to as a waypoint),
NAV_WAYPOINT is reached within its acceptance radius (param2, or NAV_ACC_RAD when not positive) and
NAV_MC_ALT_RAD vertically, then held for param1 seconds; NAV_LOITER_TIME holds param1 seconds,
NAV_LOITER_UNLIM forever, NAV_DELAY param1 seconds where the vehicle is; NAV_LAND flies to its position
(or lands where it is) and lands; NAV_RETURN_TO_LAUNCH hands over to Return; DO_CHANGE_SPEED (param2 > 0,
-2 back to the default) sets the travel speed, DO_SET_HOME sets home (param1 1: here, else the item's
position), DO_JUMP jumps to param1 param2 times (-1 forever); other DO items (camera, gimbal...) have
nothing to act on here and are passed. A mission started on the ground takes off first, to the higher of
MIS_TAKEOFF_ALT and the first item's height (PX4's `do_need_vertical_takeoff`). Each item done is
'reached' (MISSION_ITEM_REACHED); after the last one the vehicle holds there, mission complete; a
mission ending in NAV_LAND lands and the commander disarms it (COM_DISARM_LAND).

Return (src/modules/navigator/rtl*.cpp, RTL_TYPE 0): to the closest of home and the rally points; climb
to RTL_RETURN_ALT above home if lower, travel, descend to RTL_DESCEND_ALT, hover RTL_LAND_DELAY (-1:
forever), land. PX4's return cone (RTL_CONE_ANG) and mission landings (RTL_TYPE 1-3) are not modelled.

Go-to (navigator_main.cpp, VEHICLE_CMD_DO_REPOSITION): travel to the point (a NaN coordinate keeps the
current one) at param1 m/s (-1: MPC_XY_CRUISE) and hold there; param4 yaw (rad, NaN: toward the target).
On the ground (armed) it takes off first. Orbit (FlightTaskOrbit): a circle of param1 m (NaN: the
current distance to the centre) at param2 m/s about a centre, heading toward the centre.

Positions are in the plant's NED frame; `GeoFrame` converts global coordinates (the caller's projection).
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.rotations import wrap_pi
from etasmc_sitl.shim.plan import MissionType, PlanItem, Plans

_log = logging.getLogger(__name__)

Vec3 = tuple[float, float, float]
YAW_TRAVEL_MIN_M = 2.0          # turn toward the target only when farther than this (horizontally)
LAND_APPROACH_M = 0.3           # a land item descends once this close to its position
MAX_CARROT_LEAD_S = 1.5         # the moving setpoint stays within this many seconds of travel of the vehicle
_PASSED = frozenset({mavlink.MAV_CMD_DO_SET_SERVO, mavlink.MAV_CMD_DO_LAND_START, mavlink.MAV_CMD_DO_TRIGGER_CONTROL,
                     mavlink.MAV_CMD_DO_DIGICAM_CONTROL, mavlink.MAV_CMD_DO_MOUNT_CONFIGURE,
                     mavlink.MAV_CMD_DO_MOUNT_CONTROL, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW,
                     mavlink.MAV_CMD_SET_CAMERA_FOCUS, mavlink.MAV_CMD_DO_GIMBAL_MANAGER_CONFIGURE,
                     mavlink.MAV_CMD_IMAGE_START_CAPTURE, mavlink.MAV_CMD_IMAGE_STOP_CAPTURE,
                     mavlink.MAV_CMD_VIDEO_START_CAPTURE, mavlink.MAV_CMD_VIDEO_STOP_CAPTURE,
                     mavlink.MAV_CMD_DO_CONTROL_VIDEO, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_DIST,
                     mavlink.MAV_CMD_OBLIQUE_SURVEY, mavlink.MAV_CMD_DO_SET_CAM_TRIGG_INTERVAL,
                     mavlink.MAV_CMD_SET_CAMERA_MODE, mavlink.MAV_CMD_SET_CAMERA_ZOOM,
                     mavlink.MAV_CMD_DO_VTOL_TRANSITION, mavlink.MAV_CMD_DO_SET_ROI_WPNEXT_OFFSET,
                     mavlink.MAV_CMD_DO_SET_ROI_NONE, mavlink.MAV_CMD_NAV_ROI, mavlink.MAV_CMD_DO_SET_ROI,
                     mavlink.MAV_CMD_DO_SET_ROI_LOCATION, mavlink.MAV_CMD_CONDITION_DELAY,
                     mavlink.MAV_CMD_CONDITION_DISTANCE, mavlink.MAV_CMD_CONDITION_GATE,
                     mavlink.MAV_CMD_NAV_LOITER_TO_ALT, mavlink.MAV_CMD_NAV_VTOL_TAKEOFF,
                     mavlink.MAV_CMD_NAV_VTOL_LAND})
_GOTO_COMMANDS = (mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_CMD_NAV_LOITER_TIME, mavlink.MAV_CMD_NAV_LOITER_UNLIM)


class GeoFrame(Protocol):
    """Global coordinates <-> the plant frame, and where home is."""

    def to_plant(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> Vec3: ...

    def home_plant_ned_m(self) -> Vec3: ...

    def home_alt_amsl_m(self) -> float: ...

    def set_home(self, plant_ned_m: Vec3) -> None: ...


class MissionState(enum.IntEnum):
    """MISSION_CURRENT.mission_state (MAVLink MISSION_STATE)."""

    UNKNOWN = mavlink.MISSION_STATE_UNKNOWN
    NO_MISSION = mavlink.MISSION_STATE_NO_MISSION
    NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
    ACTIVE = mavlink.MISSION_STATE_ACTIVE
    PAUSED = mavlink.MISSION_STATE_PAUSED
    COMPLETE = mavlink.MISSION_STATE_COMPLETE


class Task(enum.Enum):
    """What the navigator is flying."""

    IDLE = "idle"
    MISSION = "mission"
    REPOSITION = "reposition"
    ORBIT = "orbit"
    RTL = "rtl"


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LOITER = "loiter"
    LAND = "land"


@dataclass(frozen=True, slots=True)
class NavOutput:
    """What to fly now: a plant guidance, its setpoint (AUTO) or take-off height (TAKEOFF)."""

    guidance: Guidance
    setpoint: Setpoint | None = None
    takeoff_alt_m: float | None = None


@dataclass(slots=True)
class _Carrot:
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


@dataclass(slots=True)
class _ItemRun:
    """Progress through the current mission item."""

    seq: int
    target: Vec3 | None = None
    arrived_at_s: float | None = None
    started_at_s: float | None = None
    landing: bool = False
    taking_off: bool = False


@dataclass(slots=True)
class _Rtl:
    destination: Vec3                 # plant NED of the destination at ground level
    phase: RtlPhase = RtlPhase.CLIMB
    altitude_down_m: float = 0.0      # the return altitude (plant down)
    loiter_since_s: float | None = None


@dataclass(slots=True)
class _Orbit:
    center: Vec3
    radius_m: float
    speed_m_s: float
    angle_rad: float


@dataclass(slots=True)
class NavEvents:
    """For the mission protocol, since its last drain: items reached, the current item changed."""

    reached: list[int] = field(default_factory=list)
    current_changed: bool = False


class Navigator:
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
        self._run: _ItemRun | None = None
        self._carrot: _Carrot | None = None
        self._speed_m_s: float | None = None     # DO_CHANGE_SPEED / reposition speed (None: MPC_XY_CRUISE)
        self._jumps: dict[int, int] = {}          # DO_JUMP seq -> jumps done
        self._plan_version = plans.version
        self._reposition: Vec3 | None = None
        self._reposition_yaw: float | None = None
        self._rtl: _Rtl | None = None
        self._orbit: _Orbit | None = None
        self._last_s: float | None = None
        self._yaw_rad: float | None = None
        self._last_setpoint: Setpoint | None = None

    # ================================================================== what it reports
    @property
    def current_seq(self) -> int:
        return self.plans.current_seq

    def mission_state(self, in_mission_mode: bool) -> MissionState:
        if self.plans.count(MissionType.MISSION) == 0:
            return MissionState.NO_MISSION
        if self.mission_complete:
            return MissionState.COMPLETE
        if self.reached_seq < 0 and self._run is None:
            return MissionState.NOT_STARTED
        return MissionState.ACTIVE if in_mission_mode else MissionState.PAUSED

    def position_target(self) -> Setpoint | None:
        """The setpoint the navigator flies now (for POSITION_TARGET_LOCAL_NED), None when idle."""
        return self._last_setpoint if self.task is not Task.IDLE else None

    def drain_events(self) -> NavEvents:
        out = self.events
        if out.reached or out.current_changed:      # a fresh holder only when something happened
            self.events = NavEvents()
        return out

    # ================================================================== requests
    def plan_changed(self) -> bool:
        """The mission was replaced: progress starts again from its current item."""
        if self.plans.version == self._plan_version:
            return False
        self._plan_version = self.plans.version
        self.reached_seq = -1
        self.mission_complete = False
        self._jumps.clear()
        self._run = None
        self.events.current_changed = True
        return True

    def set_current(self, seq: int) -> None:
        """MISSION_SET_CURRENT / DO_SET_MISSION_CURRENT: continue from item `seq` (checked by the caller)."""
        self.plans.current_seq = seq
        self.mission_complete = False
        self._run = None
        self.events.current_changed = True

    def start_mission(self, st: VehicleState) -> None:
        """AUTO.MISSION entered while armed (or armed in it): continue from the current item."""
        self.plan_changed()
        self._begin(Task.MISSION, st)
        if self.mission_complete:       # restarting a finished mission: from the start again (PX4 resets)
            self.mission_complete = False
            self.plans.current_seq = 0
            self.reached_seq = -1
            self.events.current_changed = True
        self._run = None

    def start_rtl(self, st: VehicleState) -> None:
        home = self._geo.home_plant_ned_m()
        dest = home
        best = math.hypot(home[0] - st.pos_ned_m[0], home[1] - st.pos_ned_m[1])
        for it in self.plans.items[MissionType.RALLY]:
            alt = self._alt_amsl(it)
            p = self._geo.to_plant(it.lat_deg, it.lon_deg, alt)
            d = math.hypot(p[0] - st.pos_ned_m[0], p[1] - st.pos_ned_m[1])
            if d < best:
                best, dest = d, (p[0], p[1], home[2])
        return_down = min(st.pos_ned_m[2], home[2] - self._param("RTL_RETURN_ALT"))
        self._rtl = _Rtl(dest, RtlPhase.CLIMB, return_down)
        self._begin(Task.RTL, st)
        self.notices.append("RTL: start return at {:.0f} m ({:.0f} m above destination)".format(
            -return_down, home[2] - return_down))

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

    def _begin(self, task: Task, st: VehicleState) -> None:
        self.task = task
        self._carrot = _Carrot(st.pos_ned_m)
        self._last_s = st.time_s
        self._yaw_rad = st.yaw_rad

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

    # ----------------------------------------------------------------- flying to a point
    def _cruise(self) -> float:
        v = self._speed_m_s if self._speed_m_s is not None else self._param("MPC_XY_CRUISE")
        return min(v, self._param("MPC_XY_VEL_MAX"))

    def _travel(self, st: VehicleState, dt: float, target: Vec3, yaw_rad: float | None) -> NavOutput:
        c = self._carrot or _Carrot(st.pos_ned_m)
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
        self._carrot = _Carrot((st.pos_ned_m[0], st.pos_ned_m[1], self._geo.home_plant_ned_m()[2] - height_m))
        self._last_setpoint = Setpoint(pos_ned_m=self._carrot.pos)
        return NavOutput(Guidance.TAKEOFF, takeoff_alt_m=height_m)

    def _arrived(self, st: VehicleState, target: Vec3, radius_m: float) -> bool:
        p = st.pos_ned_m
        return (math.hypot(p[0] - target[0], p[1] - target[1]) <= radius_m
                and abs(p[2] - target[2]) <= self._param("NAV_MC_ALT_RAD") + 1e-6)

    # ----------------------------------------------------------------- the mission
    def _alt_amsl(self, it: PlanItem) -> float:
        return it.z + self._geo.home_alt_amsl_m() if it.alt_relative else it.z

    def _item_target(self, it: PlanItem, st: VehicleState) -> Vec3:
        """The item's position in the plant frame; 0/0 means here, a NaN altitude the current one."""
        here = st.pos_ned_m
        if not it.has_position():
            down = here[2] if not math.isfinite(it.z) else self._geo.to_plant(0.0, 0.0, self._alt_amsl(it))[2]
            return (here[0], here[1], down)
        alt = self._alt_amsl(it) if math.isfinite(it.z) else None
        p = self._geo.to_plant(it.lat_deg, it.lon_deg, alt if alt is not None else 0.0)
        return (p[0], p[1], p[2] if alt is not None else here[2])

    def _advance(self, seq: int) -> None:
        """Item `seq` is done: reached, and on to the next one (or the end)."""
        self.reached_seq = seq
        self.events.reached.append(seq)
        n = self.plans.count(MissionType.MISSION)
        if seq + 1 >= n:
            self.mission_complete = True
            self.notices.append("Mission finished, loitering")
        else:
            self.plans.current_seq = seq + 1
        self.events.current_changed = True
        self._run = None

    def _mission(self, st: VehicleState, dt: float) -> NavOutput | None:
        items = self.plans.items[MissionType.MISSION]
        if not items or self.mission_complete:
            if st.landed:
                return None                      # a mission that ended on the ground stays there
            return self._hold_here(st, dt)
        for _ in range(len(items) + 1):          # DO items are done at once, then the next item in this tick
            seq = self.plans.current_seq
            if not 0 <= seq < len(items):
                self.plans.current_seq = 0
                return self._hold_here(st, dt)
            it = items[seq]
            out = self._fly_item(it, st, dt)
            if out is not None or self.mission_complete:
                return out if out is not None else self._hold_here(st, dt)
        return self._hold_here(st, dt)

    def _fly_item(self, it: PlanItem, st: VehicleState, dt: float) -> NavOutput | None:
        """Fly item `it`; None when it was done at once (a DO item), so the next one flies this tick."""
        run = self._run
        if run is None or run.seq != it.seq:
            run = self._run = _ItemRun(it.seq, started_at_s=st.time_s)
        cmd = it.command
        now = st.time_s
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if it.param2 > 0.0:
                self._speed_m_s = it.param2
            elif it.param2 == -2.0:
                self._speed_m_s = None
            self._advance(it.seq)
            return None
        if cmd == mavlink.MAV_CMD_DO_SET_HOME:
            home = st.pos_ned_m if it.param1 == 1.0 or not it.has_position() else \
                self._geo.to_plant(it.lat_deg, it.lon_deg, self._alt_amsl(it))
            self._geo.set_home(home)
            self._advance(it.seq)
            return None
        if cmd == mavlink.MAV_CMD_DO_JUMP:
            target, repeat = int(it.param1), int(it.param2)
            done = self._jumps.get(it.seq, 0)
            n = self.plans.count(MissionType.MISSION)
            if 0 <= target < n and (repeat < 0 or done < repeat):
                self._jumps[it.seq] = done + 1
                self.reached_seq = it.seq
                self.events.reached.append(it.seq)
                self.plans.current_seq = target
                self.events.current_changed = True
                self._run = None
            else:
                self._advance(it.seq)
            return None
        if cmd in _PASSED:
            self._advance(it.seq)
            return None
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self._advance(it.seq)
            self.return_requested = True
            return self._hold_here(st, dt)
        if cmd == mavlink.MAV_CMD_NAV_DELAY:
            if run.arrived_at_s is None:
                run.arrived_at_s = now
                run.target = self._carrot.pos if self._carrot else st.pos_ned_m
            if now - run.arrived_at_s >= max(it.param1, 0.0):
                self._advance(it.seq)
                return None
            return self._travel(st, dt, run.target, None)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            if run.target is None:
                run.target = self._item_target(it, st)
                if not math.isfinite(it.z) or self._geo.home_plant_ned_m()[2] - run.target[2] <= 0.0:
                    h = self._param("MIS_TAKEOFF_ALT")
                    run.target = (run.target[0], run.target[1], self._geo.home_plant_ned_m()[2] - h)
            height = self._geo.home_plant_ned_m()[2] - run.target[2]
            if st.landed or run.taking_off:
                run.taking_off = True
                if abs(st.pos_ned_m[2] - run.target[2]) <= self._param("NAV_MC_ALT_RAD") + 1e-6 or \
                        (st.guidance is Guidance.HOLD and not st.landed):
                    self._carrot = _Carrot(st.pos_ned_m)
                    self._advance(it.seq)
                    return None
                self._last_setpoint = Setpoint(pos_ned_m=(st.pos_ned_m[0], st.pos_ned_m[1], run.target[2]))
                return NavOutput(Guidance.TAKEOFF, takeoff_alt_m=height)
            # in the air: fly to its altitude where the vehicle is
            target = (st.pos_ned_m[0], st.pos_ned_m[1], run.target[2]) if run.arrived_at_s is None else run.target
            run.target = target
            if self._arrived(st, target, math.inf):
                self._advance(it.seq)
                return None
            return self._travel(st, dt, target, None)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            if run.landing:
                if st.landed:
                    self._advance(it.seq)
                return NavOutput(Guidance.LAND)
            if run.target is None:
                t = self._item_target(it, st) if it.has_position() else st.pos_ned_m
                run.target = (t[0], t[1], st.pos_ned_m[2])
            if st.landed:
                self._advance(it.seq)
                return None
            p = st.pos_ned_m
            # PX4 flies to the land position at its altitude, then descends there (not NAV_ACC_RAD away)
            if math.hypot(p[0] - run.target[0], p[1] - run.target[1]) <= LAND_APPROACH_M:
                run.landing = True
                return NavOutput(Guidance.LAND)
            return self._travel(st, dt, run.target, None)
        if cmd in _GOTO_COMMANDS:
            if (st.landed and run.arrived_at_s is None) or run.taking_off:
                # PX4 takes off (vertically, to the higher of MIS_TAKEOFF_ALT and the item's height) before
                # a mission that does not start with a take-off
                first = self._item_target(it, st)
                height = max(self._param("MIS_TAKEOFF_ALT"), self._geo.home_plant_ned_m()[2] - first[2])
                done = not st.landed and (st.guidance is Guidance.HOLD or abs(
                    st.pos_ned_m[2] - (self._geo.home_plant_ned_m()[2] - height)) <= self._param("NAV_MC_ALT_RAD"))
                if not done:
                    run.taking_off = True
                    return self._takeoff_first(st, height)
                run.taking_off = False
                self._carrot = _Carrot(st.pos_ned_m)
            if run.target is None:
                run.target = self._item_target(it, st)
            yaw = math.radians(it.param4) if cmd != mavlink.MAV_CMD_NAV_LOITER_TIME and math.isfinite(it.param4) \
                else None
            radius = self._acceptance(it.param2 if cmd == mavlink.MAV_CMD_NAV_WAYPOINT else 0.0)
            if run.arrived_at_s is None and self._arrived(st, run.target, radius):
                run.arrived_at_s = now
            if run.arrived_at_s is not None:
                if cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                    pass
                elif now - run.arrived_at_s >= max(it.param1, 0.0) and it.autocontinue:
                    self._advance(it.seq)
                    return None
            return self._travel(st, dt, run.target, yaw)
        # nothing else is stored (plan.parse_item refuses it): pass it
        self._advance(it.seq)
        return None

    def _acceptance(self, item_radius_m: float) -> float:
        return item_radius_m if math.isfinite(item_radius_m) and item_radius_m > 0.0 else self._param("NAV_ACC_RAD")

    # ----------------------------------------------------------------- Return
    def _return(self, st: VehicleState, dt: float) -> NavOutput | None:
        r = self._rtl
        if r is None:
            return None
        p = st.pos_ned_m
        home_down = self._geo.home_plant_ned_m()[2]
        if st.landed and r.phase is not RtlPhase.LAND:
            return None
        if r.phase is RtlPhase.CLIMB:
            target = (p[0], p[1], r.altitude_down_m)
            if abs(p[2] - r.altitude_down_m) <= max(self._param("NAV_MC_ALT_RAD"), 0.1) or p[2] <= r.altitude_down_m:
                r.phase = RtlPhase.RETURN
                self._carrot = _Carrot(p)
            else:
                return self._travel(st, dt, target, None)
        if r.phase is RtlPhase.RETURN:
            target = (r.destination[0], r.destination[1], r.altitude_down_m)
            if self._arrived(st, target, max(self._param("NAV_ACC_RAD") * 0.1, 0.5)):
                r.phase = RtlPhase.DESCEND
            else:
                return self._travel(st, dt, target, None)
        if r.phase is RtlPhase.DESCEND:
            down = max(r.altitude_down_m, home_down - self._param("RTL_DESCEND_ALT"))
            target = (r.destination[0], r.destination[1], down)
            if self._arrived(st, target, 1.0) or p[2] >= down:
                r.phase = RtlPhase.LOITER
                r.loiter_since_s = st.time_s
            else:
                return self._travel(st, dt, target, None)
        if r.phase is RtlPhase.LOITER:
            delay = self._param("RTL_LAND_DELAY")
            if delay >= 0.0 and st.time_s - (r.loiter_since_s or st.time_s) >= delay:
                r.phase = RtlPhase.LAND
                self.notices.append("RTL: land at destination")
            else:
                return self._hold_here(st, dt)
        return NavOutput(Guidance.LAND)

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
        self._carrot = _Carrot(pos, o.speed_m_s)
        yaw = math.atan2(o.center[1] - p[1], o.center[0] - p[0])
        sp = Setpoint(pos_ned_m=pos, vel_ned_m_s=vel, yaw_rad=yaw)
        self._last_setpoint = sp
        return NavOutput(Guidance.AUTO, sp)
