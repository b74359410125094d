"""Where the plant's setpoint comes from, mode by mode, as the commander hands it on.

* Offboard: the setpoints that arrive (`OffboardInput`: the latest, already in the plant frame, and when
  it came, vehicle and wall time), PX4's 'offboard control signal' from them (COM_OF_LOSS_T), and in
  Offboard each one to the vehicle at once.
* Mission, Return, Hold's go-to (DO_REPOSITION) and Orbit (DO_ORBIT): the navigator's `NavOutput` each
  tick (`etasmc_sitl.shim.navigator`), its notices said, a mission's return handed to Return.
* Position, Altitude, Manual, Stabilized: the sticks' setpoint (`etasmc_sitl.shim.manual_control`).

What the navigator or the sticks fly goes to the vehicle with its guidance changed only when it must;
`position_target` says what the position controller is given now (POSITION_TARGET_LOCAL_NED).

`Setpoints` is part of `etasmc_sitl.shim.commander.Commander` (a mixin: it takes the commander's
transitions and reads its state).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from etasmc_sitl.plant.interface import Guidance, Setpoint, Vehicle, VehicleState
from etasmc_sitl.shim.commander_checks import Navigation
from etasmc_sitl.shim.commander_replies import ACCEPTED, Outcome, Reply, Severity
from etasmc_sitl.shim.manual_control import ManualFlight, ManualInput
from etasmc_sitl.shim.modes import FlightMode
from etasmc_sitl.shim.navigator import NavOutput, Navigator


@dataclass(slots=True)
class OffboardInput:
    setpoint: Setpoint | None = None
    last_rx_s: float = -math.inf
    last_rx_wall_s: float = -math.inf


class Setpoints:
    """The commander's setpoint sources: offboard, the navigator, the sticks (mixed into `Commander`)."""

    state: VehicleState
    mode: FlightMode
    navigator: Navigator | None
    manual: ManualInput | None
    manual_flight: ManualFlight | None
    _vehicle: Vehicle
    _nav: Navigation
    _param: Callable[[str], float]
    _offboard: OffboardInput
    _auto_setpoint: Setpoint | None
    _guidance_target: Setpoint | None

    def offboard_available(self) -> bool:
        """PX4's 'offboard control signal': a setpoint arrived within COM_OF_LOSS_T (vehicle time), and
        the local position its position / velocity setpoints need is valid (PX4's offboardCheck; an
        attitude or rate setpoint needs none)."""
        recent = self._vehicle.time_s - self._offboard.last_rx_s <= self._param("COM_OF_LOSS_T")
        sp = self._offboard.setpoint
        return recent and ((sp is not None and sp.is_attitude) or self._nav.local_position_valid())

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
