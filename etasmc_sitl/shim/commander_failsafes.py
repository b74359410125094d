"""The commander's failsafes: what it does, unasked, when something it needs is lost.

* Offboard loss (in Offboard, no 'offboard control signal': no setpoint for COM_OF_LOSS_T, or no local
  position for it): COM_OBL_RC_ACT's mode (Position, Altitude and Manual only with valid stick input), or
  PX4's fallback when that cannot run; each loss is logged in `Commander.offboard_losses`.
* Manual-control loss (COM_RC_LOSS_T, NAV_RCL_ACT, COM_RCL_EXCEPT), as PX4's failsafe framework
  (src/modules/commander/failsafe/failsafe.cpp): not while the loss was already there at arming, until
  the sticks come back.
* Geofence (GF_ACTION on the crossing into a breach; the breach itself is `etasmc_sitl.shim.geofence`'s).
* Position loss (`failsafe/failsafe.cpp` checkModeFallback): a mode that can no longer run falls back
  Hold -> Return -> Land -> Descend, the first that can run (Return needs the navigator). Descend (PX4's
  NAVIGATION_STATE_DESCEND, reported as AUTO_LAND as PX4's custom mode does) lands without position
  control; here the plant's LAND guidance flies it (holding its true horizontal position: PX4 would hold
  a level attitude and drift with the wind). PX4 does not leave the failsafe mode when the position comes
  back: neither does this.

`Failsafes` is part of `etasmc_sitl.shim.commander.Commander` (a mixin: it takes the commander's
transitions, `_enter_hold` and the others, and reads its state).
"""

from __future__ import annotations

import collections
from collections.abc import Callable

from etasmc_sitl.plant.interface import VehicleState
from etasmc_sitl.shim.commander_checks import MODE_LABEL, NO_LOCAL_POSITION, Navigation
from etasmc_sitl.shim.commander_replies import Severity
from etasmc_sitl.shim.commander_setpoints import OffboardInput
from etasmc_sitl.shim.manual_control import MANUAL_MODES, RcInMode
from etasmc_sitl.shim.modes import FailsafeAction, FlightMode, OffboardLossAction

# COM_RCL_EXCEPT bits: the modes without manual-control-loss failsafe (failsafe.cpp RCLossExceptionBits)
RCL_EXCEPT_BITS = {FlightMode.AUTO_MISSION: 1, FlightMode.AUTO_LOITER: 2, FlightMode.OFFBOARD: 4,
                   FlightMode.AUTO_TAKEOFF: 2}


class Failsafes:
    """The commander's failsafe checks and actions (mixed into `Commander`)."""

    state: VehicleState
    mode: FlightMode
    descending: bool
    offboard_losses: collections.deque[dict[str, float]]
    _nav: Navigation
    _offboard: OffboardInput
    _param: Callable[[str], float]
    _geofence: Callable[[VehicleState], list[str]] | None
    _boot_s: float
    _fence_breached: bool
    _manual_lost_at_arming: bool
    _manual_was_valid: bool

    def _offboard_lost(self, now: float, wall_s: float) -> None:
        """In Offboard without its signal: log the loss, then COM_OBL_RC_ACT (or PX4's fallback)."""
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

    @property
    def geofence_breached(self) -> bool:
        """The vehicle was outside the geofence at the last check (failsafe_flags.geofence_breached)."""
        return self._fence_breached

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
