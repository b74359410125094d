"""Guidance, the same for every vehicle: what each `Guidance` mode asks the position loop to track.

Like PX4's flight tasks (flight_mode_manager's FlightTaskAutoTakeoff, ...Offboard), a `FlightTask`
turns the mode the commander chose and the last offboard setpoint into position and velocity
targets and a heading for the position controller. Both vehicles, the JSBSim one and the kinematic
stand-in, hold one and differ only in what follows it (PX4's cascade on JSBSim, a first-order
velocity response), so they accept and refuse the same commands and follow them the same way:

* `request(guidance)`: TAKEOFF climbs to `takeoff_alt_m` above the ground it stands on, or to
  MIS_TAKEOFF_ALT when none is given (as PX4's NAV_TAKEOFF with a NaN altitude); a height that is
  not a positive finite number is a ConfigError. HOLD holds the position where it was entered, LAND
  descends at MPC_LAND_SPEED where it was entered, OFFBOARD follows the setpoint (holding where it was
  entered until one arrives), AUTO the same for the shim's navigator and manual modes (PX4's auto and
  manual flight tasks feed the same position controller). GROUND is for a vehicle on the ground only
  (PlantError in the air).
* An attitude or body-rate setpoint (`Setpoint.is_attitude`) is `attitude_target()`'s: the vehicle's
  attitude loop takes it directly (position and velocity loops bypassed), as PX4's offboard attitude
  and rate modes and its Altitude and Stabilized modes do.
* A disarmed vehicle is refused any guidance but IDLE (PlantError). PX4's controllers never fly a
  disarmed vehicle: modes chosen while disarmed are the commander's (the shim applies its mode's
  guidance when the vehicle arms), so a plant told to fly while disarmed has a caller bug to report,
  not a command to ignore. IDLE is the vehicle's disarm.
* Take-off is complete within `TAKEOFF_DONE_M` of its height: then HOLD at that height. Touching
  down in LAND gives GROUND (the vehicle's land detector says when).
* An offboard setpoint with a NaN/inf or malformed field is refused by holding the current
  position (and heading), with one warning per run of bad setpoints; the next good one resumes. A
  position component may be NaN where the velocity gives that axis (PX4: that axis is velocity-controlled).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.plant.interface import Guidance, Setpoint
from etasmc_sitl.rotations import wrap_pi

_log = logging.getLogger(__name__)

TAKEOFF_DONE_M = 0.05       # take-off complete this close to its height (then HOLD there)
_ZERO = (0.0, 0.0, 0.0)

XY = tuple[float, float]
Vec3 = tuple[float, float, float]


def checked_guidance(guidance: object) -> Guidance:
    """`guidance` if it is a Guidance, else ConfigError listing the accepted ones."""
    if not isinstance(guidance, Guidance):
        raise ConfigError(f"guidance {guidance!r}: accepted {[g.name for g in Guidance]}")
    return guidance


def _is_number(v: object) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite_setpoint(setpoint: Setpoint) -> bool:
    """Every field given is finite, but a position axis that is NaN where the velocity gives that axis; an
    attitude is a quaternion of non-zero norm, rates three numbers, a thrust in [0, 1]."""
    fields: list = []
    try:
        pos, vel = setpoint.pos_ned_m, setpoint.vel_ned_m_s
        if vel is not None:
            fields.extend(vel if len(vel) == 3 else (math.nan,))
        if pos is not None:
            if len(pos) != 3:
                return False
            for i, p in enumerate(pos):
                velocity_axis = vel is not None and len(vel) == 3 and _is_number(vel[i]) and math.isfinite(vel[i])
                if not (velocity_axis and _is_number(p) and math.isnan(p)):
                    fields.append(p)
        for v in (setpoint.yaw_rad, setpoint.yaw_rate_rad_s):
            if v is not None:
                fields.append(v)
        q, rates, thrust = setpoint.attitude_wxyz, setpoint.body_rates_frd_rad_s, setpoint.thrust_fraction
        if q is not None:
            if len(q) != 4 or not all(_is_number(c) and math.isfinite(c) for c in q) or sum(c * c for c in q) < 0.25:
                return False
        if rates is not None:
            fields.extend(rates if len(rates) == 3 else (math.nan,))
        if thrust is not None and not (_is_number(thrust) and 0.0 <= thrust <= 1.0):
            return False
    except (TypeError, AttributeError):
        return False
    return all(_is_number(v) and math.isfinite(v) for v in fields)


class FlightTask:
    """One vehicle's guidance state. `params` is the vehicle's live parameter mapping (read at use:
    MIS_TAKEOFF_ALT, MPC_LAND_SPEED); `ground_down_m` the down coordinate of the ground it stands on."""

    def __init__(self, *, ground_down_m: float, yaw_rad: float, params: Mapping[str, float]) -> None:
        self.guidance = Guidance.IDLE
        self.yaw_sp_rad = wrap_pi(float(yaw_rad))      # heading setpoint
        self.yaw_rate_ff_rad_s = 0.0                   # yaw-rate feed-forward (offboard yaw-rate setpoints)
        self._params = params
        self._ground_down_m = float(ground_down_m)
        self._xy: XY | None = None
        self._down: float | None = None
        self._takeoff_down: float | None = None
        self._setpoint: Setpoint | None = None
        self._nan_hold = False

    # ----------------------------------------------------------------- commands
    def arm(self, *, landed: bool, time_s: float) -> None:
        """Arming: refused in the air (PlantError); IDLE -> GROUND."""
        if not landed:
            raise PlantError("arm refused: the vehicle is not on the ground")
        if self.guidance is Guidance.IDLE:
            self.guidance = Guidance.GROUND
            _log.info("armed at t=%.3f s", time_s)

    def disarm(self) -> None:
        self.guidance = Guidance.IDLE

    def request(self, guidance: Guidance, *, armed: bool, landed: bool, pos_ned_m: Vec3, time_s: float,
                takeoff_alt_m: float | None = None) -> None:
        """Enter `guidance` (not IDLE: the vehicle disarms for that) from position `pos_ned_m`; see the
        module docstring for what each mode does and refuses."""
        if not armed:
            raise PlantError(f"guidance {guidance.name} refused: the vehicle is disarmed (arm first)")
        n, e, d = pos_ned_m
        if guidance is Guidance.GROUND:
            if not landed:
                raise PlantError("guidance GROUND refused: the vehicle is in the air (use LAND)")
        elif guidance is Guidance.TAKEOFF:
            alt = self._params["MIS_TAKEOFF_ALT"] if takeoff_alt_m is None else takeoff_alt_m
            if not (isinstance(alt, (int, float)) and math.isfinite(alt) and alt > 0.0):
                raise ConfigError(f"takeoff_alt_m {takeoff_alt_m!r} (MIS_TAKEOFF_ALT "
                                  f"{self._params['MIS_TAKEOFF_ALT']:g} m when None): accepted a positive "
                                  "height in metres")
            self._xy = (n, e)
            self._takeoff_down = self._ground_down_m - float(alt)
            self._down = self._takeoff_down
        elif guidance is Guidance.HOLD or guidance is Guidance.OFFBOARD or guidance is Guidance.AUTO:
            self._xy = (n, e)
            self._down = d
        elif guidance is Guidance.LAND:
            self._xy = (n, e)
            self._down = None
        if guidance is not self.guidance:
            _log.info("guidance %s -> %s at t=%.3f s", self.guidance.name, guidance.name, time_s)
        self.guidance = guidance
        self.yaw_rate_ff_rad_s = 0.0

    def set_setpoint(self, setpoint: Setpoint, pos_ned_m: Vec3) -> None:
        """Take an offboard setpoint; a non-finite or malformed one holds `pos_ned_m` instead."""
        if not _finite_setpoint(setpoint):
            if not self._nan_hold:
                _log.warning("setpoint %r has NaN/inf or malformed fields: holding position at %s", setpoint,
                             tuple(round(x, 3) for x in pos_ned_m))
            self._nan_hold = True
            self._setpoint = None
            self._xy = (pos_ned_m[0], pos_ned_m[1])
            self._down = pos_ned_m[2]
            return
        self._nan_hold = False
        self._setpoint = setpoint

    # ----------------------------------------------------------------- each position-loop step
    def targets(self, dt_s: float) -> tuple[XY | None, float | None, Vec3]:
        """(horizontal position target or None, down target or None, velocity feed-forward) for the
        position loop now; advances the heading setpoint of a yaw-rate setpoint by `dt_s`."""
        g = self.guidance
        if g is Guidance.LAND:
            return self._xy, None, (0.0, 0.0, self._params["MPC_LAND_SPEED"])
        if (g is Guidance.OFFBOARD or g is Guidance.AUTO) and self._setpoint is not None and not self._nan_hold:
            sp = self._setpoint
            ff = sp.vel_ned_m_s if sp.vel_ned_m_s is not None else _ZERO
            if sp.yaw_rad is not None:
                self.yaw_sp_rad = wrap_pi(sp.yaw_rad)
                self.yaw_rate_ff_rad_s = 0.0
            elif sp.yaw_rate_rad_s is not None:
                self.yaw_rate_ff_rad_s = sp.yaw_rate_rad_s
                self.yaw_sp_rad = wrap_pi(self.yaw_sp_rad + sp.yaw_rate_rad_s * dt_s)
            if sp.pos_ned_m is not None:
                n, e, d = sp.pos_ned_m
                return (n, e), (None if d != d else d), ff      # NaN axes: velocity-controlled
            if sp.vel_ned_m_s is not None:
                return None, None, ff
            if sp.is_attitude:
                return None, None, _ZERO
        return self._xy, self._down, _ZERO

    def attitude_target(self) -> Setpoint | None:
        """The current attitude or body-rate setpoint (OFFBOARD or AUTO), None when the position loops fly."""
        g = self.guidance
        sp = self._setpoint
        if (g is Guidance.OFFBOARD or g is Guidance.AUTO) and sp is not None and not self._nan_hold and sp.is_attitude:
            return sp
        return None

    def climb_limit_m_s(self) -> float:
        """The fastest climb allowed now: MPC_TKO_SPEED in take-off, else MPC_Z_VEL_MAX_UP."""
        p = self._params
        return p["MPC_TKO_SPEED"] if self.guidance is Guidance.TAKEOFF else p["MPC_Z_VEL_MAX_UP"]

    def check_takeoff(self, down_m: float, time_s: float) -> bool:
        """In TAKEOFF within TAKEOFF_DONE_M of the height: HOLD there (True)."""
        if (self.guidance is Guidance.TAKEOFF and self._takeoff_down is not None
                and abs(down_m - self._takeoff_down) < TAKEOFF_DONE_M):
            self.guidance = Guidance.HOLD
            self._down = self._takeoff_down
            _log.info("takeoff complete at t=%.3f s, height %.3f m: HOLD", time_s, self._ground_down_m - down_m)
            return True
        return False

    def touched_down(self) -> bool:
        """The vehicle has just landed: LAND -> GROUND (True when that happened)."""
        if self.guidance is Guidance.LAND:
            self.guidance = Guidance.GROUND
            return True
        return False
