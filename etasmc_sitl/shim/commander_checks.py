"""The commander's checks, as PX4 words them: what each mode needs before it may run and the arming checks.

Position requirements follow PX4's commander (`ModeUtil/mode_requirements.cpp`; the wording of
`HealthAndArmingChecks` modeCheck): `MODE_NEEDS` says whether a mode needs the local and the global
position, and the commander asks a `Navigation` whether they are valid (`AlwaysValid` with GNSS; see
`etasmc_sitl.shim.vision` for the external-vision case). A mode whose requirements are not met is
refused with PX4's printRejectMode line. The arming checks are the health failures (the `Sensor`s made
unhealthy, a low battery), the mode's position requirements and the geofence (GF_ACTION set and the
vehicle outside), then the refusals: not landed, and those of the selected mode (no offboard setpoints,
no manual control, no mission).

`Checks` is part of `etasmc_sitl.shim.commander.Commander` (a mixin: the state it reads is the
commander's, set in `Commander.__init__`).
"""

from __future__ import annotations

import enum
from collections.abc import Callable
from typing import TYPE_CHECKING, Protocol

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.commander_replies import Outcome, Reply
from etasmc_sitl.shim.manual_control import MANUAL_MODES
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.plan import MissionType

if TYPE_CHECKING:
    from etasmc_sitl.shim.battery import SimulatedBattery
    from etasmc_sitl.shim.navigator import Navigator

HEALTH_FAILURES_TEXT = "Arming denied: Resolve system health failures first"   # PX4 commander's wording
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


class Sensor(enum.Enum):
    """Sensors with a health flag, a preflight check and a failure-injection unit."""

    GYRO = "gyro"
    ACCEL = "accel"
    MAG = "mag"
    BARO = "baro"
    GPS = "gps"


class Navigation(Protocol):
    """What the estimator tells the commander (PX4's failsafe_flags local/global_position_invalid)."""

    def local_position_valid(self) -> bool: ...

    def global_position_valid(self) -> bool: ...


class AlwaysValid:
    """GNSS and the simulator's truth: both positions are always valid."""

    def local_position_valid(self) -> bool:
        return True

    def global_position_valid(self) -> bool:
        return True


class Checks:
    """The commander's mode requirements and arming checks (mixed into `Commander`)."""

    state: VehicleState
    mode: FlightMode
    descending: bool
    failed: set[Sensor]
    navigator: Navigator | None
    _nav: Navigation
    _battery: SimulatedBattery
    _param: Callable[[str], float]
    _geofence: Callable[[VehicleState], list[str]] | None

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
