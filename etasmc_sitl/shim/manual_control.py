"""Stick input (MANUAL_CONTROL, what a joystick in QGroundControl or MAVSDK's manual_control plugin sends)
and what PX4's manual flight modes make of the sticks, with no MAVLink in the mapping.

Reception as PX4's (src/modules/mavlink/mavlink_receiver.cpp, handle_message_manual_control): x is the
pitch stick (forward +), y roll (right +), r yaw (clockwise +), each /1000 into -1..1, z the throttle
0..1000 into 0..1 (PX4 keeps it as -1..1, centre 0; here 0..1, centre 0.5). COM_RC_IN_MODE decides
whether it counts (src/modules/manual_control/ManualControl.cpp): 0 RC only (no RC here: no stick input
at all), 1 joystick only, 2 RC and joystick with fallback, 3 RC or joystick, keep first (the joystick is the
only source here, so 2 and 3 take it), 4 stick input disabled. The input is lost COM_RC_LOSS_T after the
last message (vehicle time); the failsafe that follows is the commander's (NAV_RCL_ACT).

The modes (PX4's flight tasks and mc_att_control's manual path):

* Position (FlightTaskManualPosition): the roll and pitch sticks ask for a horizontal velocity in the
  heading frame, up to MPC_VEL_MANUAL at full deflection; the throttle stick a vertical one (above
  centre climbs at up to MPC_Z_VEL_MAX_UP, below descends at MPC_Z_VEL_MAX_DN); the yaw stick a yaw rate
  up to MPC_MAN_Y_MAX. Within MPC_HOLD_DZ of centre an axis holds: the position (horizontally, once
  braked) and the altitude where the stick was released, the heading.
* Altitude (FlightTaskManualAltitude): roll and pitch sticks are roll and pitch angles up to
  MPC_MAN_TILT_MAX (nothing holds the horizontal position); throttle and yaw as in Position.
* Manual / Stabilized: roll and pitch as Altitude, the yaw stick a yaw rate, the throttle stick the
  collective thrust: MPC_MANTHR_MIN at 0, MPC_THR_HOVER at centre, MPC_THR_MAX at full (PX4's
  MPC_THR_CURVE 0).

On the ground the sticks fly nothing until they ask to climb (Position, Altitude: throttle above the
dead zone; Manual: any throttle above MPC_MANTHR_MIN), as PX4's takeoff ramp begins.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass

from etasmc_sitl.plant.interface import Setpoint, VehicleState
from etasmc_sitl.plant.params import PARAMS as PLANT_PARAMS
from etasmc_sitl.rotations import heading_to_ned, quat_from_euler, wrap_pi
from etasmc_sitl.shim.modes import FlightMode

Vec3 = tuple[float, float, float]


class RcInMode(enum.Enum):
    """COM_RC_IN_MODE."""

    RC_ONLY = 0
    JOYSTICK_ONLY = 1
    RC_AND_JOYSTICK_FALLBACK = 2
    RC_OR_JOYSTICK_KEEP_FIRST = 3
    DISABLED = 4

    @property
    def joystick_counts(self) -> bool:
        return self in (RcInMode.JOYSTICK_ONLY, RcInMode.RC_AND_JOYSTICK_FALLBACK, RcInMode.RC_OR_JOYSTICK_KEEP_FIRST)


@dataclass(frozen=True, slots=True)
class Sticks:
    """One stick sample: roll, pitch, yaw in -1..1, throttle in 0..1 (0.5 = centre)."""

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.5

    @classmethod
    def from_manual_control(cls, x: int, y: int, z: int, r: int) -> "Sticks":
        """MANUAL_CONTROL's x, y, z, r (PX4's reading: -1000..1000, z 0..1000), clamped."""
        def c(v: float, lo: float = -1.0) -> float:
            return min(max(v, lo), 1.0)
        return cls(roll=c(y / 1000.0), pitch=c(x / 1000.0), yaw=c(r / 1000.0), throttle=c(z / 1000.0, 0.0))


MANUAL_MODES = (FlightMode.POSCTL, FlightMode.ALTCTL, FlightMode.MANUAL, FlightMode.STABILIZED)


def _dead(v: float, dz: float) -> float:
    """PX4's math::deadzone: 0 within dz, then rescaled to reach +-1."""
    if abs(v) <= dz:
        return 0.0
    return math.copysign((abs(v) - dz) / (1.0 - dz), v) if dz < 1.0 else 0.0


class ManualFlight:
    """The setpoints a manual mode flies for the sticks, with the locks it holds (position, altitude, heading).
    `param(name)` reads MPC_* parameters; one the vehicle does not have (the kinematic stand-in has no thrust
    limits) is PX4's default (`etasmc_sitl.plant.params.PARAMS`)."""

    def __init__(self, param: Callable[[str], float]) -> None:
        def read(name: str) -> float:
            try:
                return param(name)
            except KeyError:
                return PLANT_PARAMS[name].default
        self._param = read
        self._hold_xy: tuple[float, float] | None = None
        self._hold_down: float | None = None
        self._yaw: float | None = None
        self._last_s: float | None = None

    def reset(self) -> None:
        self._hold_xy = self._hold_down = self._yaw = self._last_s = None

    def wants_to_fly(self, mode: FlightMode, sticks: Sticks) -> bool:
        """On the ground: whether the sticks ask to leave it."""
        if mode in (FlightMode.POSCTL, FlightMode.ALTCTL):
            return _dead(2.0 * sticks.throttle - 1.0, self._param("MPC_HOLD_DZ")) > 0.0
        return sticks.throttle > 0.05

    def setpoint(self, mode: FlightMode, sticks: Sticks, st: VehicleState) -> Setpoint:
        """The setpoint for the plant (guidance AUTO) in `mode` now."""
        p = self._param
        dt = 0.0 if self._last_s is None else max(0.0, st.time_s - self._last_s)
        self._last_s = st.time_s
        dz = p("MPC_HOLD_DZ")
        if self._yaw is None:
            self._yaw = st.yaw_rad
        yaw_rate = _dead(sticks.yaw, dz) * math.radians(p("MPC_MAN_Y_MAX"))
        if yaw_rate != 0.0:
            self._yaw = wrap_pi(self._yaw + yaw_rate * dt)
        # throttle stick: a vertical velocity, or the altitude held
        thr = _dead(2.0 * sticks.throttle - 1.0, dz)
        vd = -thr * p("MPC_Z_VEL_MAX_UP") if thr > 0.0 else -thr * p("MPC_Z_VEL_MAX_DN")
        if thr == 0.0:
            if self._hold_down is None:
                self._hold_down = st.pos_ned_m[2] + st.vel_ned_m_s[2] * 0.5    # where a 0.5 s brake ends
            down = self._hold_down
        else:
            self._hold_down = None
            down = math.nan
        if mode is FlightMode.POSCTL:
            vmax = p("MPC_VEL_MANUAL")
            fwd, right = _dead(sticks.pitch, dz) * vmax, _dead(sticks.roll, dz) * vmax
            vn, ve, _ = heading_to_ned((fwd, right, 0.0), self._yaw)
            if fwd == 0.0 and right == 0.0:
                speed = math.hypot(st.vel_ned_m_s[0], st.vel_ned_m_s[1])
                if self._hold_xy is None and speed < 0.5:
                    self._hold_xy = (st.pos_ned_m[0], st.pos_ned_m[1])      # braked: lock the position
                n, e = self._hold_xy if self._hold_xy is not None else (math.nan, math.nan)
            else:
                self._hold_xy = None
                n = e = math.nan
            return Setpoint(pos_ned_m=(n, e, down), vel_ned_m_s=(vn, ve, vd), yaw_rad=self._yaw)
        self._hold_xy = None
        tilt = math.radians(p("MPC_MAN_TILT_MAX"))
        roll, pitch = sticks.roll * tilt, -sticks.pitch * tilt          # forward stick: nose down
        q = quat_from_euler(roll, pitch, self._yaw)
        if mode is FlightMode.ALTCTL:
            return Setpoint(pos_ned_m=(math.nan, math.nan, down), vel_ned_m_s=(0.0, 0.0, vd), attitude_wxyz=q,
                            yaw_rate_rad_s=yaw_rate)
        return Setpoint(attitude_wxyz=q, thrust_fraction=self.throttle_curve(sticks.throttle),
                        yaw_rate_rad_s=yaw_rate)

    def throttle_curve(self, stick: float) -> float:
        """PX4's MPC_THR_CURVE 0: MPC_MANTHR_MIN at 0, MPC_THR_HOVER at centre, MPC_THR_MAX at full."""
        lo, hover, hi = self._param("MPC_MANTHR_MIN"), self._param("MPC_THR_HOVER"), self._param("MPC_THR_MAX")
        if stick <= 0.5:
            return lo + (hover - lo) * (stick / 0.5)
        return min(1.0, hover + (hi - hover) * ((stick - 0.5) / 0.5))


@dataclass(slots=True)
class ManualInput:
    """The latest stick sample and when it came (vehicle time); `found` once any came since boot."""

    sticks: Sticks = Sticks()
    last_rx_s: float = -math.inf
    found: bool = False
    source: tuple[int, int] | None = None

    def receive(self, sticks: Sticks, now_s: float, source: tuple[int, int]) -> None:
        self.sticks = sticks
        self.last_rx_s = now_s
        self.found = True
        self.source = source

    def valid(self, now_s: float, timeout_s: float, rc_in_mode: RcInMode) -> bool:
        return rc_in_mode.joystick_counts and self.found and now_s - self.last_rx_s <= timeout_s


def on_manual_control(shim, msg) -> None:
    """MANUAL_CONTROL for this vehicle (target = its system id): the new stick sample. PX4 takes it from
    any ground station; whether it counts is COM_RC_IN_MODE's (`ManualInput.valid`)."""
    if msg.target != shim.sysid:
        shim.counters.rx_foreign += 1
        return
    shim.commander.manual.receive(Sticks.from_manual_control(msg.x, msg.y, msg.z, msg.r), shim.time_s,
                                  (msg.get_srcSystem(), msg.get_srcComponent()))
