"""The JSBSim vehicle's land detector, as PX4's multicopter one reasons: on the ground, not moving
vertically, and either descending on purpose (LAND) or pushing down with minimum thrust, for a
confirmation time; airborne as soon as it is clearly above the ground.

Pure: heights, speeds and flags in, the landed flag out; the vehicle feeds it every velocity-loop step.
(The kinematic stand-in has a hard ground plane and knows when it touches it: it needs no detector.)
"""

from __future__ import annotations

LANDED_HEIGHT_M = 0.05    # below this height above the spawn point, with no vertical speed: landed
LAND_CONFIRM_S = 0.3      # ... for this long
STILL_M_S = 0.2           # "no vertical speed"
MIN_THRUST_MARGIN = 1.05  # "pushing down with minimum thrust": thrust <= this x MPC_THR_MIN's thrust


class LandDetector:
    """`landed` starts True (a vehicle is created resting on its gear)."""

    __slots__ = ("landed", "_timer_s")

    def __init__(self) -> None:
        self.landed = True
        self._timer_s = 0.0

    def restart(self) -> None:
        """Forget a touchdown being confirmed (a new LAND starts its own confirmation)."""
        self._timer_s = 0.0

    def check_airborne(self, height_m: float) -> None:
        """Airborne once clearly above the ground."""
        if self.landed and height_m > LANDED_HEIGHT_M:
            self.landed = False

    def update(self, height_m: float, down_speed_m_s: float, pressing: bool, dt_s: float) -> bool:
        """One step in the air: True when this step confirms the touchdown (then `landed`).
        `pressing`: descending on purpose, or at minimum thrust."""
        if height_m < LANDED_HEIGHT_M and abs(down_speed_m_s) < STILL_M_S and pressing:
            self._timer_s += dt_s
            if self._timer_s >= LAND_CONFIRM_S:
                self.landed = True
                self._timer_s = 0.0
                return True
        else:
            self._timer_s = 0.0
        return False
