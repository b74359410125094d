"""PX4's commander for one vehicle, as a state machine with no MAVLink in it.

What PX4's `commander` and `navigator` decide, and nothing of how it travels: the flight mode,
arming and its checks, entry into Takeoff / Land / Hold / Offboard, the offboard-loss failsafe
(COM_OF_LOSS_T, COM_OBL_RC_ACT), auto-disarm (COM_DISARM_LAND, COM_DISARM_PRFLT), the landed state.
With a `Navigator` (etasmc_sitl.shim.navigator) it also flies Mission, Return, Hold's go-to and orbit;
with a `ManualInput` (etasmc_sitl.shim.manual_control) the manual modes (Position, Altitude, Manual,
Stabilized) from the sticks, and the manual-control-loss failsafe (COM_RC_LOSS_T, NAV_RCL_ACT,
COM_RCL_EXCEPT, as PX4's failsafe framework, src/modules/commander/failsafe/failsafe.cpp: not while
the loss was already there at arming, until the sticks come back); with a geofence check the geofence
failsafe (GF_ACTION on the crossing into a breach) and PX4's arming check "Vehicle outside geofence".
Position requirements of each mode and the position-loss failsafe follow PX4's commander
(`ModeUtil/mode_requirements.cpp`, `failsafe/failsafe.cpp` checkModeFallback): the commander asks a
`Navigation` whether the local and the global position are valid (always, with GNSS; see
`etasmc_sitl.shim.vision` for the external-vision case). A mode whose requirements are not met is
refused; a mode that can no longer run falls back Hold -> Return -> Land -> Descend, the first that
can run (Return needs the navigator). Descend (PX4's NAVIGATION_STATE_DESCEND, reported as
AUTO_LAND as PX4's custom mode does) lands without position control; here the plant's LAND guidance
flies it (holding its true horizontal position: PX4 would hold a level attitude and drift with the
wind). PX4 does not leave the failsafe mode when the position comes back: neither does this.
It drives a `Vehicle` (guidance, arming, setpoints) and reads the parameters by name; what it wants
said goes into `events`, in order: a `Notice` (a line for the operator, as PX4's mavlink_log) or a
`StateReport` (the mode or arming changed: PX4 sends a heartbeat at once). The MAVLink side
(`etasmc_sitl.shim.px4`) turns those into STATUSTEXT and HEARTBEAT and command results into
COMMAND_ACK; a test drives this class directly.

Vehicle state: `state` is the latest snapshot; it is replaced by `observe` (once per update, after
the vehicle advanced) and after every action the commander takes on the vehicle, so it always says
what `vehicle.state()` would, without asking the plant again for every message.
"""

from __future__ import annotations

import collections
import enum
import logging
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.plant.interface import Guidance, Setpoint, Vehicle, VehicleState
from etasmc_sitl.shim.manual_control import MANUAL_MODES, ManualFlight, ManualInput, RcInMode
from etasmc_sitl.shim.modes import FailsafeAction, FlightMode, LandedState, OffboardLossAction
from etasmc_sitl.shim.navigator import NavOutput, Navigator
from etasmc_sitl.shim.plan import MissionType

if TYPE_CHECKING:
    from etasmc_sitl.shim.battery import SimulatedBattery

_log = logging.getLogger(__name__)

HEALTH_FAILURES_TEXT = "Arming denied: Resolve system health failures first"   # PX4 commander's wording
TAKEOFF_STILL_M_S = 0.3          # take-off complete: within NAV_MC_ALT_RAD of the height and slower than this
OFFBOARD_LOSS_LOG_LEN = 16
_MANUAL_MODES = (FlightMode.MANUAL, FlightMode.ALTCTL, FlightMode.POSCTL, FlightMode.STABILIZED, FlightMode.ACRO)
NO_LOCAL_POSITION = "No valid local position estimate"      # PX4's modeCheck wording
NO_GLOBAL_POSITION = "No valid global position estimate"
# (needs local position, needs global position) of a multicopter's modes: mode_requirements.cpp
# (Land needs it 'relaxed', Return also a home; Offboard needs its setpoints' estimate, see offboard_available)
MODE_NEEDS: dict[FlightMode, tuple[bool, bool]] = {
    FlightMode.POSCTL: (True, False),
    FlightMode.ORBIT: (True, True),
    FlightMode.AUTO_MISSION: (True, True),
    FlightMode.AUTO_LOITER: (True, True),
    FlightMode.AUTO_RTL: (True, True),
    FlightMode.AUTO_TAKEOFF: (True, False),
    FlightMode.AUTO_LAND: (True, False),
    FlightMode.AUTO_FOLLOW_TARGET: (True, False),
    FlightMode.AUTO_PRECLAND: (True, False),
}
MODE_LABEL = {FlightMode.AUTO_LOITER: "Hold", FlightMode.AUTO_RTL: "Return", FlightMode.AUTO_LAND: "Land",
              FlightMode.AUTO_TAKEOFF: "Takeoff", FlightMode.OFFBOARD: "Offboard", FlightMode.AUTO_MISSION: "Mission",
              FlightMode.POSCTL: "Position", FlightMode.ALTCTL: "Altitude", FlightMode.MANUAL: "Manual",
              FlightMode.STABILIZED: "Stabilized", FlightMode.ORBIT: "Orbit"}
NO_MANUAL_CONTROL = "No manual control input"
NO_MISSION = "No valid mission available"
OUTSIDE_GEOFENCE = "Preflight Fail: Vehicle outside geofence"
NAV_MODES = (FlightMode.AUTO_MISSION, FlightMode.AUTO_RTL, FlightMode.AUTO_LOITER, FlightMode.ORBIT)
# COM_RCL_EXCEPT bits: the modes without manual-control-loss failsafe (failsafe.cpp RCLossExceptionBits)
RCL_EXCEPT_BITS = {FlightMode.AUTO_MISSION: 1, FlightMode.AUTO_LOITER: 2, FlightMode.OFFBOARD: 4,
                   FlightMode.AUTO_TAKEOFF: 2}


class Sensor(enum.Enum):
    """Sensors with a health flag, a preflight check and a failure-injection unit."""

    GYRO = "gyro"
    ACCEL = "accel"
    MAG = "mag"
    BARO = "baro"
    GPS = "gps"


class Severity(enum.Enum):
    """How loud a notice is (PX4's mavlink_log_critical / _warning / _info)."""

    CRITICAL = "critical"
    WARNING = "warning"
    INFO = "info"


class Outcome(enum.Enum):
    """What became of a request (the MAVLink side says MAV_RESULT)."""

    ACCEPTED = "accepted"
    TEMPORARILY_REJECTED = "temporarily rejected"
    DENIED = "denied"
    FAILED = "failed"


@dataclass(frozen=True, slots=True)
class Reply:
    outcome: Outcome
    text: str | None = None        # said with the answer (a refusal's reason)


@dataclass(frozen=True, slots=True)
class Notice:
    severity: Severity
    text: str


@dataclass(frozen=True, slots=True)
class StateReport:
    """The mode or the arming state changed: report them now (the state as it was at that moment)."""

    mode: FlightMode
    state: VehicleState


Event = Notice | StateReport
ACCEPTED = Reply(Outcome.ACCEPTED)


class Navigation(Protocol):
    """What the estimator tells the commander (PX4's failsafe_flags local/global_position_invalid)."""

    def local_position_valid(self) -> bool: ...

    def global_position_valid(self) -> bool: ...


class _AlwaysValid:
    """GNSS and the simulator's truth: both positions are always valid."""

    def local_position_valid(self) -> bool:
        return True

    def global_position_valid(self) -> bool:
        return True


@dataclass(slots=True)
class _OffboardInput:
    setpoint: Setpoint | None = None
    last_rx_s: float = -math.inf
    last_rx_wall_s: float = -math.inf


class Commander:
    """One vehicle's commander. `param(name)` reads a parameter's current value (COM_OF_LOSS_T,
    COM_OBL_RC_ACT, COM_DISARM_LAND, COM_DISARM_PRFLT, MIS_TAKEOFF_ALT, NAV_MC_ALT_RAD);
    `home_down_m` is the down coordinate (plant frame) heights are measured from; `boot_s` the
    vehicle time of boot. Boots in Hold (AUTO_LOITER), disarmed."""

    def __init__(self, vehicle: Vehicle, state: VehicleState, *, param: Callable[[str], float],
                 battery: SimulatedBattery, home_down_m: float, boot_s: float,
                 nav: Navigation | None = None, navigator: Navigator | None = None,
                 manual: ManualInput | None = None,
                 geofence: Callable[[VehicleState], list[str]] | None = None) -> None:
        self._vehicle = vehicle
        self.navigator = navigator
        self.manual = manual
        self.manual_flight = ManualFlight(param) if manual is not None else None
        self._geofence = geofence
        self._fence_breached = False
        self._manual_lost_at_arming = True
        self._manual_was_valid = False
        self._nav: Navigation = nav or _AlwaysValid()
        # in PX4's Descend failsafe (position lost): mode AUTO_LAND, no position control, until disarmed
        # or another mode is chosen
        self.descending = False
        self.state = state
        self._param = param
        self._battery = battery
        self._home_down_m = home_down_m
        self._boot_s = boot_s
        self.mode = FlightMode.AUTO_LOITER
        self.events: list[Event] = []
        self.failed: set[Sensor] = set()
        # every offboard-loss failsafe: when (vehicle time since boot), and how long since the last setpoint
        # in vehicle and wall time (a wall gap much shorter than the vehicle gap points at the simulator)
        self.offboard_losses: collections.deque[dict[str, float]] = collections.deque(maxlen=OFFBOARD_LOSS_LOG_LEN)
        self._offboard = _OffboardInput()
        self._auto_setpoint: Setpoint | None = None      # what the navigator or the sticks last gave the plant
        self._guidance_target: Setpoint | None = None    # Hold's, Takeoff's, Land's target (for the telemetry)
        self._armed_at_s: float | None = None
        self._landed_since_s: float | None = None
        self._has_flown = False
        self._takeoff_alt_m = param("MIS_TAKEOFF_ALT")
        self.armed_at_s: float | None = None          # vehicle time of the last arming (FLIGHT_INFORMATION)
        self.takeoff_at_s: float | None = None        # vehicle time the vehicle last left the ground
        self.flight_count = 0

    # ================================================================== what it knows
    def observe(self, state: VehicleState) -> None:
        """The vehicle's state after it advanced (once per update)."""
        self.state = state

    def height_m(self, st: VehicleState | None = None) -> float:
        """Height above home (the ground the vehicle booted on)."""
        return -((st or self.state).pos_ned_m[2] - self._home_down_m)

    def landed_state(self, st: VehicleState | None = None) -> LandedState:
        st = st or self.state
        if st.landed:
            return LandedState.ON_GROUND
        if self.mode is FlightMode.AUTO_TAKEOFF:
            return LandedState.TAKEOFF
        if self.mode is FlightMode.AUTO_LAND:
            return LandedState.LANDING
        return LandedState.IN_AIR

    def offboard_available(self) -> bool:
        """PX4's 'offboard control signal': a setpoint arrived within COM_OF_LOSS_T (vehicle time), and
        the local position its position / velocity setpoints need is valid (PX4's offboardCheck; an
        attitude or rate setpoint needs none)."""
        recent = self._vehicle.time_s - self._offboard.last_rx_s <= self._param("COM_OF_LOSS_T")
        sp = self._offboard.setpoint
        return recent and ((sp is not None and sp.is_attitude) or self._nav.local_position_valid())

    def manual_control_valid(self) -> bool:
        """Stick input that counts (COM_RC_IN_MODE) arrived within COM_RC_LOSS_T (vehicle time)."""
        m = self.manual
        if m is None or not m.found:
            return False
        return m.valid(self._vehicle.time_s, self._param("COM_RC_LOSS_T"),
                       RcInMode(int(self._param("COM_RC_IN_MODE"))))

    def position_target(self) -> Setpoint | None:
        """What the position controller is given now (POSITION_TARGET_LOCAL_NED), plant frame; None when
        nothing flies or an attitude setpoint bypasses it."""
        st = self.state
        if not st.armed or st.guidance in (Guidance.IDLE, Guidance.GROUND):
            return None
        if st.guidance is Guidance.OFFBOARD:
            sp = self._offboard.setpoint
        elif st.guidance is Guidance.AUTO:
            sp = self._auto_setpoint
        else:
            sp = self._guidance_target
        return None if sp is None or sp.is_attitude else sp

    @property
    def last_setpoint(self) -> Setpoint | None:
        """The last offboard setpoint accepted (plant frame), None before the first."""
        return self._offboard.setpoint

    @property
    def nav_state(self) -> str:
        """PX4's navigation state name: the mode's, or DESCEND in the position-loss failsafe."""
        return "DESCEND" if self.descending else self.mode.name

    def mode_failures(self, mode: FlightMode) -> list[str]:
        """Why `mode` cannot run now (its position requirements, as PX4's modeCheck words them)."""
        local, global_ = MODE_NEEDS.get(mode, (False, False))
        out = []
        if local and not self._nav.local_position_valid():
            out.append(NO_LOCAL_POSITION)
        if global_ and not self._nav.global_position_valid():
            out.append(NO_GLOBAL_POSITION)
        return out

    def can_run(self, mode: FlightMode) -> bool:
        """Whether `mode`'s requirements are met (Return needs the navigator)."""
        if mode is FlightMode.AUTO_RTL and self.navigator is None:
            return False
        return not self.mode_failures(mode)

    def position_failures(self) -> list[str]:
        """Arming-check failures of the current mode's position requirements ("Preflight Fail: ...")."""
        return [f"Preflight Fail: {r}" for r in self.mode_failures(self.mode)]

    def preflight_failures(self) -> list[str]:
        """Reasons arming would be denied now (empty when armable), as PX4 words them: health failures
        (sensors, battery) first, then PX4's closing line for them, then the mode's own refusals."""
        reasons = [f"Preflight Fail: {s.value} sensor unhealthy" for s in Sensor if s in self.failed]
        if self._battery.warning:
            reasons.append("Low battery level")       # PX4's batteryCheck wording
        reasons += self.position_failures()
        if self._geofence is not None and int(self._param("GF_ACTION")) != 0 and self._geofence(self.state):
            reasons.append(OUTSIDE_GEOFENCE)
        if reasons:
            reasons.append(HEALTH_FAILURES_TEXT)
        if not self.state.landed:
            reasons.append("Arming denied: vehicle not landed")
        if self.mode is FlightMode.OFFBOARD and not self.offboard_available():
            reasons.append("Arming denied: no offboard setpoints")
        if self.mode in _MANUAL_MODES and not (self.mode in MANUAL_MODES and self.manual_control_valid()):
            reasons.append("Arming denied: manual control lost")
        if self.mode is FlightMode.AUTO_MISSION and not self._has_mission():
            reasons.append(f"Arming denied: {NO_MISSION}")
        return reasons

    def _has_mission(self) -> bool:
        return self.navigator is not None and self.navigator.plans.count(MissionType.MISSION) > 0

    def healthy(self) -> bool:
        """No failed sensor and no battery warning (PX4's pre-arm health)."""
        return not self.failed and not self._battery.warning

    # ================================================================== requests
    def inject_failure(self, sensor: Sensor, *, failed: bool = True) -> None:
        """Make a sensor unhealthy (or healthy again): its health flag and the arming checks follow."""
        if failed:
            self.failed.add(sensor)
        else:
            self.failed.discard(sensor)

    def arm(self, *, force: bool = False) -> Reply:
        """Arm (`force`: skip the checks, PX4's 21196); the selected mode takes over at once."""
        st = self.state
        if st.armed:
            return ACCEPTED
        failures = [] if force else self.preflight_failures()
        if failures:       # PX4 reports every failed check, then denies
            for text in failures:
                self._say(Severity.CRITICAL, text)
            return Reply(Outcome.DENIED)
        try:
            self._act(self._vehicle.arm)
        except EtasmcError as exc:
            return Reply(Outcome.DENIED, f"Arming denied: {exc}")
        self._armed_at_s = self.armed_at_s = st.time_s
        self.flight_count += 1
        self._has_flown = False
        self._landed_since_s = None
        self._manual_lost_at_arming = not self.manual_control_valid()
        self._fence_breached = False
        if self.mode is FlightMode.AUTO_TAKEOFF:
            self._act(self._vehicle.set_guidance, Guidance.TAKEOFF, takeoff_alt_m=self._takeoff_alt_m)
        elif self.mode is FlightMode.OFFBOARD:
            self._enter_offboard()
        elif self.mode is FlightMode.AUTO_LAND:
            self._act(self._vehicle.set_guidance, Guidance.LAND)
        else:
            self._act(self._vehicle.set_guidance, Guidance.GROUND)
            if self.mode is FlightMode.AUTO_MISSION and self.navigator is not None:
                self.navigator.start_mission(self.state)          # it takes off at the next tick
        self._say(Severity.INFO, "Armed by external command")
        self._report()
        return ACCEPTED

    def disarm(self, *, force: bool = False) -> Reply:
        """Disarm; in the air only when forced (PX4's 21196)."""
        st = self.state
        if not st.armed:
            return ACCEPTED
        if not st.landed and not force:
            return Reply(Outcome.DENIED, "Disarming denied: not landed")
        self._disarm("external command")
        return ACCEPTED

    def takeoff(self, alt_m: float) -> Reply:
        """Take off to `alt_m` above home (then Hold); a height that is not positive is refused, and so is
        Takeoff when its local position is not valid."""
        if alt_m <= 0.0:
            return Reply(Outcome.DENIED, "Takeoff denied: MIS_TAKEOFF_ALT is 0")
        refused = self._refuse_mode(FlightMode.AUTO_TAKEOFF)
        if refused:
            return refused
        self._enter_takeoff(alt_m)
        return ACCEPTED

    def land(self) -> Reply:
        """Land where the vehicle is (refused without a local position, as PX4's Land mode)."""
        refused = self._refuse_mode(FlightMode.AUTO_LAND)
        if refused:
            return refused
        self._enter_land()
        return ACCEPTED

    def _refuse_mode(self, mode: FlightMode) -> Reply | None:
        """PX4's printRejectMode: the refusal of a mode whose requirements are not met, else None."""
        if mode is self.mode and not self.descending:
            return None
        failures = self.mode_failures(mode)
        if not failures:
            return None
        label = MODE_LABEL.get(mode, mode.name)
        return Reply(Outcome.TEMPORARILY_REJECTED,
                     f"Switching to mode '{label}' is currently not possible: {'; '.join(failures)}")

    def request_mode(self, mode: FlightMode) -> Reply:
        """A mode change asked for (DO_SET_MODE): Hold, Land, Takeoff (to MIS_TAKEOFF_ALT), Offboard while
        setpoints arrive; with the navigator Mission (a mission stored) and Return; with stick input
        Position, Altitude, Manual and Stabilized. Acro and Orbit (a command's) are not available so."""
        if mode is self.mode and not self.descending:
            return ACCEPTED
        refused = self._refuse_mode(mode)
        if refused:
            return refused
        label = MODE_LABEL.get(mode, mode.name)
        if mode in MANUAL_MODES and self.manual is not None:
            if not self.manual_control_valid():
                return Reply(Outcome.TEMPORARILY_REJECTED,
                             f"Switching to mode '{label}' is currently not possible: {NO_MANUAL_CONTROL}")
            self._enter_manual(mode)
        elif mode is FlightMode.AUTO_MISSION and self.navigator is not None:
            if not self._has_mission():
                return Reply(Outcome.TEMPORARILY_REJECTED,
                             f"Switching to mode '{label}' is currently not possible: {NO_MISSION}")
            self._enter_mission()
        elif mode is FlightMode.AUTO_RTL and self.navigator is not None:
            self._enter_rtl()
        elif mode is FlightMode.AUTO_LOITER:
            self._enter_hold()
        elif mode is FlightMode.AUTO_LAND:
            self._enter_land()
        elif mode is FlightMode.AUTO_TAKEOFF:
            self._enter_takeoff(self._param("MIS_TAKEOFF_ALT"))
        elif mode is FlightMode.OFFBOARD:
            if not self.offboard_available():
                return Reply(Outcome.TEMPORARILY_REJECTED, "Switching to Offboard is currently not available")
            self._enter_offboard()
        else:
            return Reply(Outcome.TEMPORARILY_REJECTED, f"Switching to {mode.name} is currently not available")
        return ACCEPTED

    def offboard_setpoint(self, setpoint: Setpoint, *, wall_s: float) -> None:
        """An offboard setpoint arrived (already decoded to the plant frame and checked finite): it
        refreshes COM_OF_LOSS_T and, in Offboard, goes to the vehicle."""
        ob = self._offboard
        ob.setpoint = setpoint
        ob.last_rx_s = self._vehicle.time_s
        ob.last_rx_wall_s = wall_s
        if self.mode is FlightMode.OFFBOARD:
            self._act(self._vehicle.set_setpoint, setpoint)
            st = self.state
            if st.armed and st.guidance is not Guidance.OFFBOARD:
                self._act(self._vehicle.set_guidance, Guidance.OFFBOARD)

    # ================================================================== the tick
    def update(self, wall_s: float) -> None:
        """One commander tick on `state` (observed after the vehicle advanced): take-off complete,
        the offboard-loss failsafe, the landed bookkeeping and auto-disarm."""
        st = self.state
        now = st.time_s
        # takeoff finished -> Hold (PX4 switches to AUTO_LOITER at the takeoff altitude)
        if self.mode is FlightMode.AUTO_TAKEOFF and st.armed and not st.landed:
            reached = (self.height_m(st) >= self._takeoff_alt_m - self._param("NAV_MC_ALT_RAD")
                       and abs(st.vel_ned_m_s[2]) < TAKEOFF_STILL_M_S)
            if (st.guidance is Guidance.HOLD or reached) and self.can_run(FlightMode.AUTO_LOITER):
                # the plant keeps climbing to the target and holds there itself; without a global
                # position PX4 cannot switch to Hold and stays in Takeoff, loitering at its height
                self._set_mode(FlightMode.AUTO_LOITER, "Takeoff complete, holding")
        # offboard loss failsafe
        if self.mode is FlightMode.OFFBOARD and not self.offboard_available():
            ob = self._offboard
            self.offboard_losses.append({"time_s": round(now - self._boot_s, 4),
                                         "since_setpoint_s": round(now - ob.last_rx_s, 4),
                                         "since_setpoint_wall_s": round(wall_s - ob.last_rx_wall_s, 4)})
            action = OffboardLossAction.from_param(int(self._param("COM_OBL_RC_ACT")))
            manual = {OffboardLossAction.POSITION: FlightMode.POSCTL, OffboardLossAction.ALTITUDE: FlightMode.ALTCTL,
                      OffboardLossAction.MANUAL: FlightMode.MANUAL}.get(action)
            if action is OffboardLossAction.DISARM:
                self._set_mode(FlightMode.AUTO_LOITER, "Failsafe: offboard signal lost, disarming")
                self._disarm("offboard loss")
            elif manual is not None and self.manual_control_valid() and self.can_run(manual):
                self._enter_manual(manual, f"Failsafe: offboard signal lost, {MODE_LABEL[manual]} mode")
            elif action is OffboardLossAction.RETURN and self.can_run(FlightMode.AUTO_RTL):
                self._enter_rtl("Failsafe: offboard signal lost, returning")
            elif action is OffboardLossAction.LAND and self.can_run(FlightMode.AUTO_LAND):
                self._enter_land("Failsafe: offboard signal lost, landing")
            elif action is OffboardLossAction.HOLD and self.can_run(FlightMode.AUTO_LOITER):
                self._enter_hold("Failsafe: offboard signal lost, holding")
            else:
                wanted = FlightMode.AUTO_LAND if action is OffboardLossAction.LAND else FlightMode.AUTO_LOITER
                self._fall_back(wanted, "No offboard signal")
        # a mode that can no longer run (its position lost): PX4's mode fallback
        elif st.armed and not self.descending and not self.can_run(self.mode) and self.mode in MODE_NEEDS:
            self._fall_back(self.mode)
        if st.armed and self.manual is not None:
            self._check_manual_control()
        if st.armed and not st.landed and self._geofence is not None:
            self._check_geofence()
        # what the navigator and the sticks fly now
        st = self.state
        if st.armed and self.navigator is not None and self.mode in NAV_MODES:
            self._fly_navigator()
        elif st.armed and self.manual_flight is not None and self.mode in MANUAL_MODES:
            self._fly_manual()
        st = self.state
        if st.armed and not st.landed and self.takeoff_at_s is None:
            self.takeoff_at_s = now
        elif not st.armed:
            self.takeoff_at_s = None
        # landed detector bookkeeping and auto-disarm (on the tick's snapshot)
        if st.armed:
            if not st.landed:
                self._has_flown = True
                self._landed_since_s = None
            elif self._landed_since_s is None:
                self._landed_since_s = now
            t_land = self._param("COM_DISARM_LAND")
            t_prflt = self._param("COM_DISARM_PRFLT")
            if st.landed and self._has_flown and t_land > 0 and now - self._landed_since_s >= t_land:
                self._disarm("auto-disarm after landing")
            elif (st.landed and not self._has_flown and t_prflt > 0 and self._armed_at_s is not None
                  and now - self._armed_at_s >= t_prflt and self.mode is not FlightMode.AUTO_TAKEOFF):
                self._disarm("auto-disarm: no takeoff")

    def drain_events(self) -> list[Event]:
        out, self.events = self.events, []
        return out

    # ================================================================== navigator, sticks, failsafes
    def reposition(self, target_plant_ned_m: tuple[float, float, float], speed_m_s: float | None,
                   yaw_rad: float | None) -> Reply:
        """DO_REPOSITION with its change-mode flag: Hold, then (armed) go there (navigator)."""
        refused = self._refuse_mode(FlightMode.AUTO_LOITER)
        if refused:
            return refused
        if self.navigator is None:
            return Reply(Outcome.TEMPORARILY_REJECTED, "Reposition command rejected")
        self._enter_hold()
        if self.state.armed:
            self.navigator.reposition(self.state, target_plant_ned_m, speed_m_s, yaw_rad)
            self._fly_navigator()
        return ACCEPTED

    def orbit(self, center_plant_ned_m: tuple[float, float, float], radius_m: float, speed_m_s: float) -> Reply:
        """DO_ORBIT: PX4's Orbit mode (in the air only)."""
        refused = self._refuse_mode(FlightMode.ORBIT)
        if refused:
            return refused
        st = self.state
        if self.navigator is None or not st.armed or st.landed:
            return Reply(Outcome.TEMPORARILY_REJECTED, "Orbit rejected: not flying")
        self.navigator.stop()
        self._set_mode(FlightMode.ORBIT)
        self.navigator.orbit(st, center_plant_ned_m, radius_m, speed_m_s)
        self._fly_navigator()
        return ACCEPTED

    def set_home(self, down_m: float) -> None:
        """Home moved (DO_SET_HOME): heights are measured from its ground."""
        self._home_down_m = float(down_m)

    def _fly_navigator(self) -> None:
        nav = self.navigator
        out = nav.update(self.state)
        for text in nav.notices:
            self._say(Severity.INFO, text)
        nav.notices.clear()
        if nav.return_requested:
            nav.return_requested = False
            if self.can_run(FlightMode.AUTO_RTL):
                self._enter_rtl()
                return
        if out is not None:
            self._apply(out)

    def _apply(self, out: NavOutput) -> None:
        """Give the plant what the navigator or the sticks fly, changing its guidance only when it must."""
        g, cur = out.guidance, self.state.guidance
        if g is Guidance.AUTO:
            self._auto_setpoint = out.setpoint
            self._act(self._vehicle.set_setpoint, out.setpoint)
            if cur is not Guidance.AUTO:
                self._act(self._vehicle.set_guidance, Guidance.AUTO)
        elif g is Guidance.TAKEOFF:
            if cur not in (Guidance.TAKEOFF, Guidance.HOLD):
                self._act(self._vehicle.set_guidance, Guidance.TAKEOFF, takeoff_alt_m=out.takeoff_alt_m)
                self._guidance_target = None
        elif g is Guidance.LAND:
            if cur not in (Guidance.LAND, Guidance.GROUND):
                self._act(self._vehicle.set_guidance, Guidance.LAND)
        elif g is Guidance.HOLD and cur is not Guidance.HOLD:
            self._act(self._vehicle.set_guidance, Guidance.HOLD)

    def _fly_manual(self) -> None:
        st, mf = self.state, self.manual_flight
        sticks = self.manual.sticks
        if st.landed and not mf.wants_to_fly(self.mode, sticks):
            mf.reset()
            if st.guidance is not Guidance.GROUND:
                self._act(self._vehicle.set_guidance, Guidance.GROUND)
            return
        self._apply(NavOutput(Guidance.AUTO, mf.setpoint(self.mode, sticks, st)))

    def _check_manual_control(self) -> None:
        """PX4's manual control loss failsafe: on the loss, NAV_RCL_ACT, unless the mode is excepted
        (COM_RCL_EXCEPT), the input disabled (COM_RC_IN_MODE 4) or already lost at arming."""
        valid = self.manual_control_valid()
        was, self._manual_was_valid = self._manual_was_valid, valid
        if valid:
            self._manual_lost_at_arming = False
            return
        if not was or self._manual_lost_at_arming or int(self._param("COM_RC_IN_MODE")) == RcInMode.DISABLED.value:
            return
        if int(self._param("COM_RCL_EXCEPT")) & RCL_EXCEPT_BITS.get(self.mode, 0):
            return
        action = FailsafeAction.from_nav_rcl_act(int(self._param("NAV_RCL_ACT")))
        if action is FailsafeAction.NONE and self.mode not in MANUAL_MODES:
            return
        self._failsafe(action if action is not FailsafeAction.NONE else FailsafeAction.HOLD, "Manual control lost")

    def _check_geofence(self) -> None:
        reasons = self._geofence(self.state)
        was, self._fence_breached = self._fence_breached, bool(reasons)
        if not reasons or was:
            return
        action = FailsafeAction.from_gf_action(int(self._param("GF_ACTION")))
        cause = f"Geofence breached ({'; '.join(reasons)})"
        if action is FailsafeAction.NONE:
            return
        if action is FailsafeAction.WARN:
            self._say(Severity.CRITICAL, cause)
            return
        self._failsafe(action, cause)

    def _failsafe(self, action: FailsafeAction, cause: str) -> None:
        """Take a failsafe action now (the mode it asks for, or PX4's fallback when that cannot run)."""
        if action is FailsafeAction.DISARM:
            self._say(Severity.CRITICAL, f"Failsafe activated, disarming: {cause}")
            self._disarm(cause.lower())
            return
        mode = {FailsafeAction.HOLD: FlightMode.AUTO_LOITER, FailsafeAction.RETURN: FlightMode.AUTO_RTL,
                FailsafeAction.LAND: FlightMode.AUTO_LAND}[action]
        if self.mode is FlightMode.AUTO_LAND or (mode is self.mode and mode is not FlightMode.AUTO_LOITER):
            return                        # already as safe as that (PX4 keeps the more severe action)
        if not self.can_run(mode):
            self._fall_back(mode, cause)
            return
        self._say(Severity.CRITICAL, f"Failsafe activated, triggering {MODE_LABEL[mode]}: {cause}")
        if mode is FlightMode.AUTO_LOITER:
            self._enter_hold()
        elif mode is FlightMode.AUTO_RTL:
            self._enter_rtl()
        else:
            self._enter_land()

    # ================================================================== transitions
    def _act(self, action: Callable[..., None], *args: object, **kwargs: object) -> None:
        """Do something to the vehicle, then take its state again (even when the plant refused)."""
        try:
            action(*args, **kwargs)
        finally:
            self.state = self._vehicle.state()

    def _say(self, severity: Severity, text: str) -> None:
        self.events.append(Notice(severity, text))

    def _report(self) -> None:
        self.events.append(StateReport(self.mode, self.state))

    def _set_mode(self, mode: FlightMode, text: str | None = None) -> None:
        self.descending = False          # any mode chosen leaves the Descend failsafe (it re-enters itself)
        if mode is not self.mode:
            self.mode = mode
            if text:
                self._say(Severity.INFO, text)
            self._report()       # report the change at once

    def _fall_back(self, wanted: FlightMode, cause: str | None = None) -> None:
        """PX4's failsafe fallback for `wanted`, which cannot run: Hold -> Return -> Land -> Descend,
        the first that can (Return never can here), with PX4's notice and the reason (the local
        position's loss first, else `cause` and what `wanted` lacks)."""
        if not self._nav.local_position_valid():
            reasons = [NO_LOCAL_POSITION]
        else:
            reasons = ([cause] if cause else []) + self.mode_failures(wanted)
        chain = [m for m in (FlightMode.AUTO_LOITER, FlightMode.AUTO_RTL, FlightMode.AUTO_LAND)
                 if wanted is FlightMode.AUTO_LOITER or m is not FlightMode.AUTO_LOITER]
        target = next((m for m in chain if self.can_run(m)), None)
        if target is None:
            # Descend needs only the attitude: land without position control
            self._say(Severity.CRITICAL, f"Failsafe activated, triggering Descend: {'; '.join(reasons)}")
            self._enter_land()
            self.descending = True
            return
        self._say(Severity.CRITICAL, f"Failsafe activated, triggering {MODE_LABEL[target]}: {'; '.join(reasons)}")
        if target is FlightMode.AUTO_LOITER:
            self._enter_hold()
        else:
            self._enter_land()

    def _enter_hold(self, text: str | None = None) -> None:
        self._stop_navigator()
        st = self.state
        if st.armed and not st.landed:
            self._act(self._vehicle.set_guidance, Guidance.HOLD)
            self._guidance_target = Setpoint(pos_ned_m=self.state.pos_ned_m)
        elif st.armed:
            self._act(self._vehicle.set_guidance, Guidance.GROUND)
        self._set_mode(FlightMode.AUTO_LOITER, text)

    def _enter_land(self, text: str | None = None) -> None:
        self._stop_navigator()
        if self.state.armed:
            self._act(self._vehicle.set_guidance, Guidance.LAND)
            self._guidance_target = Setpoint(vel_ned_m_s=(0.0, 0.0, self._vehicle.params.get("MPC_LAND_SPEED", 0.7)))
        self._set_mode(FlightMode.AUTO_LAND, text)

    def _enter_takeoff(self, alt_m: float) -> None:
        self._stop_navigator()
        self._takeoff_alt_m = alt_m
        if self.state.armed:
            self._act(self._vehicle.set_guidance, Guidance.TAKEOFF, takeoff_alt_m=alt_m)
            p = self.state.pos_ned_m
            self._guidance_target = Setpoint(pos_ned_m=(p[0], p[1], self._home_down_m - alt_m))
        self._set_mode(FlightMode.AUTO_TAKEOFF)

    def _enter_mission(self, text: str | None = None) -> None:
        self._stop_navigator()
        self._set_mode(FlightMode.AUTO_MISSION, text)
        if self.state.armed:
            self.navigator.start_mission(self.state)
            self._fly_navigator()

    def _enter_rtl(self, text: str | None = None) -> None:
        self._stop_navigator()
        self._set_mode(FlightMode.AUTO_RTL, text)
        st = self.state
        if st.armed and not st.landed:
            self.navigator.start_rtl(st)
            self._fly_navigator()

    def _enter_manual(self, mode: FlightMode, text: str | None = None) -> None:
        self._stop_navigator()
        self.manual_flight.reset()
        self._set_mode(mode, text)
        if self.state.armed:
            self._fly_manual()

    def _stop_navigator(self) -> None:
        if self.navigator is not None:
            self.navigator.stop()

    def _enter_offboard(self) -> None:
        self._stop_navigator()
        if self._offboard.setpoint is not None:
            self._act(self._vehicle.set_setpoint, self._offboard.setpoint)
        if self.state.armed:
            self._act(self._vehicle.set_guidance, Guidance.OFFBOARD)
        self._set_mode(FlightMode.OFFBOARD)

    def _disarm(self, why: str) -> None:
        self._stop_navigator()
        if self.manual_flight is not None:
            self.manual_flight.reset()
        self._act(self._vehicle.disarm)
        self.descending = False
        self._armed_at_s = None
        self._landed_since_s = None
        self._say(Severity.INFO, f"Disarmed ({why})")
        self._report()
