"""The navigator's mission: AUTO.MISSION item by item, and what the mission protocol hears of its progress.

As PX4's navigator (src/modules/navigator/mission.cpp, mission_block.cpp): items in order from the current
one; NAV_TAKEOFF climbs vertically to its altitude (on the ground; in the air it is flown to as a waypoint),
NAV_WAYPOINT is reached within its acceptance radius (param2, or NAV_ACC_RAD when not positive) and
NAV_MC_ALT_RAD vertically, then held for param1 seconds; NAV_LOITER_TIME holds param1 seconds,
NAV_LOITER_UNLIM forever, NAV_DELAY param1 seconds where the vehicle is; NAV_LAND flies to its position
(or lands where it is) and lands; NAV_RETURN_TO_LAUNCH hands over to Return; DO_CHANGE_SPEED (param2 > 0,
-2 back to the default) sets the travel speed, DO_SET_HOME sets home (param1 1: here, else the item's
position), DO_JUMP jumps to param1 param2 times (-1 forever); other DO items (camera, gimbal...) have
nothing to act on here and are passed. A mission started on the ground takes off first, to the higher of
MIS_TAKEOFF_ALT and the first item's height (PX4's `do_need_vertical_takeoff`). Each item done is
'reached' (MISSION_ITEM_REACHED); after the last one the vehicle holds there, mission complete; a
mission ending in NAV_LAND lands and the commander disarms it (COM_DISARM_LAND). A new mission (the
plans' version changed) starts again from its current item.

`MissionItems` is part of `etasmc_sitl.shim.navigator.Navigator` (a mixin over `Travel`: the state is
the navigator's, set in `Navigator.__init__`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.shim.navigator_travel import Carrot, NavOutput, Task, Travel, Vec3
from etasmc_sitl.shim.plan import MissionType, PlanItem, Plans

LAND_APPROACH_M = 0.3           # a land item descends once this close to its position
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


class MissionState(enum.IntEnum):
    """MISSION_CURRENT.mission_state (MAVLink MISSION_STATE)."""

    UNKNOWN = mavlink.MISSION_STATE_UNKNOWN
    NO_MISSION = mavlink.MISSION_STATE_NO_MISSION
    NOT_STARTED = mavlink.MISSION_STATE_NOT_STARTED
    ACTIVE = mavlink.MISSION_STATE_ACTIVE
    PAUSED = mavlink.MISSION_STATE_PAUSED
    COMPLETE = mavlink.MISSION_STATE_COMPLETE


@dataclass(slots=True)
class ItemRun:
    """Progress through the current mission item."""

    seq: int
    target: Vec3 | None = None
    arrived_at_s: float | None = None
    started_at_s: float | None = None
    landing: bool = False
    taking_off: bool = False


@dataclass(slots=True)
class NavEvents:
    """For the mission protocol, since its last drain: items reached, the current item changed."""

    reached: list[int] = field(default_factory=list)
    current_changed: bool = False


class MissionItems(Travel):
    """The mission's progress and its items flown (mixed into `Navigator`)."""

    plans: Plans
    events: NavEvents
    notices: list[str]
    return_requested: bool
    reached_seq: int
    mission_complete: bool
    _run: ItemRun | None
    _jumps: dict[int, int]
    _plan_version: int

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

    def drain_events(self) -> NavEvents:
        out = self.events
        if out.reached or out.current_changed:      # a fresh holder only when something happened
            self.events = NavEvents()
        return out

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
            run = self._run = ItemRun(it.seq, started_at_s=st.time_s)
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
                    self._carrot = Carrot(st.pos_ned_m)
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
                self._carrot = Carrot(st.pos_ned_m)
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
