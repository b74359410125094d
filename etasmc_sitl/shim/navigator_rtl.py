"""The navigator's Return (AUTO.RTL): to home or the closest rally point, then land.

As PX4's navigator (src/modules/navigator/rtl*.cpp, RTL_TYPE 0): to the closest of home and the rally
points; climb to RTL_RETURN_ALT above home if lower, travel, descend to RTL_DESCEND_ALT, hover
RTL_LAND_DELAY (-1: forever), land. PX4's return cone (RTL_CONE_ANG) and mission landings (RTL_TYPE 1-3)
are not modelled.

`ReturnToLaunch` is part of `etasmc_sitl.shim.navigator.Navigator` (a mixin over `Travel`: the state is
the navigator's, set in `Navigator.__init__`).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from etasmc_sitl.plant.interface import Guidance, VehicleState
from etasmc_sitl.shim.navigator_travel import Carrot, NavOutput, Task, Travel, Vec3
from etasmc_sitl.shim.plan import MissionType, Plans


class RtlPhase(enum.Enum):
    CLIMB = "climb"
    RETURN = "return"
    DESCEND = "descend"
    LOITER = "loiter"
    LAND = "land"


@dataclass(slots=True)
class Rtl:
    destination: Vec3                 # plant NED of the destination at ground level
    phase: RtlPhase = RtlPhase.CLIMB
    altitude_down_m: float = 0.0      # the return altitude (plant down)
    loiter_since_s: float | None = None


class ReturnToLaunch(Travel):
    """Return, phase by phase (mixed into `Navigator`)."""

    plans: Plans
    notices: list[str]
    _rtl: Rtl | None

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
        self._rtl = Rtl(dest, RtlPhase.CLIMB, return_down)
        self._begin(Task.RTL, st)
        self.notices.append("RTL: start return at {:.0f} m ({:.0f} m above destination)".format(
            -return_down, home[2] - return_down))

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
                self._carrot = Carrot(p)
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
