"""PX4's commander for one vehicle, as a state machine with no MAVLink in it.

What PX4's `commander` and `navigator` decide, and nothing of how it travels: the flight mode,
arming and its checks, entry into Takeoff / Land / Hold / Offboard, the failsafes, auto-disarm
(COM_DISARM_LAND, COM_DISARM_PRFLT), the landed state. With a `Navigator` (etasmc_sitl.shim.navigator)
it also flies Mission, Return, Hold's go-to and orbit; with a `ManualInput` (etasmc_sitl.shim.manual_control)
the manual modes (Position, Altitude, Manual, Stabilized) from the sticks, and the manual-control-loss
failsafe; with a geofence check the geofence failsafe and PX4's arming check "Vehicle outside geofence".
It drives a `Vehicle` (guidance, arming, setpoints) and reads the parameters by name; what it wants
said goes into `events`, in order: a `Notice` (a line for the operator, as PX4's mavlink_log) or a
`StateReport` (the mode or arming changed: PX4 sends a heartbeat at once). The MAVLink side
(`etasmc_sitl.shim.px4`) turns those into STATUSTEXT and HEARTBEAT and command results into
COMMAND_ACK; a test drives this class directly.

`Commander` holds the state and the mode logic (requests, the tick, the transitions between modes);
its other parts, one job each, are mixed into it:

    commander_checks      each mode's position requirements (a `Navigation` says whether the local and
                          the global position are valid) and the arming checks, in PX4's words
    commander_failsafes   offboard loss, manual-control loss, geofence breach, position loss (PX4's
                          fallback Hold -> Return -> Land -> Descend)
    commander_setpoints   where the plant's setpoint comes from: offboard, the navigator, the sticks
    commander_replies     what it answers and says: `Reply`, `Notice`, `StateReport`

Vehicle state: `state` is the latest snapshot; it is replaced by `observe` (once per update, after
the vehicle advanced) and after every action the commander takes on the vehicle, so it always says
what `vehicle.state()` would, without asking the plant again for every message.
"""

from __future__ import annotations

import collections
import logging
from collections.abc import Callable
from typing import TYPE_CHECKING

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.plant.interface import Guidance, Setpoint, Vehicle, VehicleState
from etasmc_sitl.shim.commander_checks import (HEALTH_FAILURES_TEXT, MODE_LABEL, MODE_NEEDS, NO_MANUAL_CONTROL,
                                               NO_MISSION, AlwaysValid, Checks, Navigation, Sensor)
from etasmc_sitl.shim.commander_failsafes import Failsafes
from etasmc_sitl.shim.commander_replies import ACCEPTED, Event, Notice, Outcome, Reply, Severity, StateReport
from etasmc_sitl.shim.commander_setpoints import OffboardInput, Setpoints
from etasmc_sitl.shim.manual_control import MANUAL_MODES, ManualFlight, ManualInput, RcInMode
from etasmc_sitl.shim.modes import FlightMode, LandedState
from etasmc_sitl.shim.navigator import Navigator

if TYPE_CHECKING:
    from etasmc_sitl.shim.battery import SimulatedBattery

# the names other modules take from here (defined in the commander's parts)
__all__ = ["ACCEPTED", "HEALTH_FAILURES_TEXT", "Commander", "Event", "Navigation", "Notice", "Outcome", "Reply",
           "Sensor", "Severity", "StateReport"]

_log = logging.getLogger(__name__)

TAKEOFF_STILL_M_S = 0.3          # take-off complete: within NAV_MC_ALT_RAD of the height and slower than this
OFFBOARD_LOSS_LOG_LEN = 16
NAV_MODES = (FlightMode.AUTO_MISSION, FlightMode.AUTO_RTL, FlightMode.AUTO_LOITER, FlightMode.ORBIT)


class Commander(Checks, Failsafes, Setpoints):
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
        self._nav: Navigation = nav or AlwaysValid()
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
        self._offboard = OffboardInput()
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

    def manual_control_valid(self) -> bool:
        """Stick input that counts (COM_RC_IN_MODE) arrived within COM_RC_LOSS_T (vehicle time)."""
        m = self.manual
        if m is None or not m.found:
            return False
        return m.valid(self._vehicle.time_s, self._param("COM_RC_LOSS_T"),
                       RcInMode(int(self._param("COM_RC_IN_MODE"))))

    @property
    def nav_state(self) -> str:
        """PX4's navigation state name: the mode's, or DESCEND in the position-loss failsafe."""
        return "DESCEND" if self.descending else self.mode.name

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
            self._offboard_lost(now, wall_s)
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

    def set_home(self, down_m: float) -> None:
        """Home moved (DO_SET_HOME): heights are measured from its ground."""
        self._home_down_m = float(down_m)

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
