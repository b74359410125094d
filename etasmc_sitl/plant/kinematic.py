"""A kinematic stand-in for the real plant: a point mass with a first-order velocity response.

This is *not* a multirotor model. It exists so that the MAVLink shim, the simulator process and the
ground station can be tested quickly and deterministically behind the same `Vehicle` seam as the
JSBSim quadrotor. The commanded velocity comes from a PX4-like guidance layer (takeoff, hold, land,
offboard position/velocity); the actual velocity follows it with time constant `vel_tau_s`:

    dv/dt = (v_cmd - v) / vel_tau_s

integrated exactly over each physics step. Roll and pitch are the tilt a multirotor would need for
the current horizontal acceleration (small-angle, yaw-rotated), so attitude telemetry looks sane.
The ground is the plane `down = spawn down`; the vehicle cannot go below it.
"""

from __future__ import annotations

import logging
import math

from etasmc_sitl.errors import PlantError
from etasmc_sitl.plant.control import wrap_pi as _wrap_pi
from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState

_log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665

# PX4 parameter names (multicopter position control) with PX4's defaults where they exist.
DEFAULT_PARAMS: dict[str, float] = {
    "MPC_XY_VEL_MAX": 12.0,      # m/s, horizontal speed limit
    "MPC_Z_VEL_MAX_UP": 3.0,     # m/s, climb limit
    "MPC_Z_VEL_MAX_DN": 1.5,     # m/s, descent limit
    "MPC_TKO_SPEED": 1.5,        # m/s, takeoff climb speed
    "MPC_LAND_SPEED": 0.7,       # m/s, landing descent speed
    "MPC_XY_P": 0.95,            # 1/s, horizontal position gain
    "MPC_Z_P": 1.0,              # 1/s, vertical position gain
    "MPC_YAWRAUTO_MAX": 45.0,    # deg/s, yaw rate limit in auto/offboard
}


def _clamp(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


class KinematicVehicle:
    """Simplified stand-in vehicle (first-order velocity response), implementing `Vehicle`.

    Parameters: `spawn_ned_m` is the initial position (its down component is the ground height),
    `yaw_rad` the initial heading, `physics_rate_hz` the integration rate, `vel_tau_s` the velocity
    time constant, `params` overrides of `DEFAULT_PARAMS` (PX4 names).
    """

    def __init__(
        self,
        *,
        spawn_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0),
        yaw_rad: float = 0.0,
        physics_rate_hz: float = 100.0,
        vel_tau_s: float = 0.25,
        params: dict[str, float] | None = None,
    ) -> None:
        if not (physics_rate_hz > 0.0 and math.isfinite(physics_rate_hz)):
            raise PlantError(f"physics_rate_hz must be a positive number, got {physics_rate_hz!r}")
        if not (vel_tau_s > 0.0 and math.isfinite(vel_tau_s)):
            raise PlantError(f"vel_tau_s must be a positive number, got {vel_tau_s!r}")
        if len(spawn_ned_m) != 3 or not _finite(spawn_ned_m):
            raise PlantError(f"spawn_ned_m must be three finite numbers, got {spawn_ned_m!r}")
        self._params = dict(DEFAULT_PARAMS)
        for name, value in (params or {}).items():
            self.set_param(name, value)
        self._dt_s = 1.0 / physics_rate_hz
        self._tau_s = vel_tau_s
        self._t_s = 0.0
        self._carry_s = 0.0
        self._ground_down_m = float(spawn_ned_m[2])
        self._pos = [float(v) for v in spawn_ned_m]
        self._vel = [0.0, 0.0, 0.0]
        self._acc = [0.0, 0.0, 0.0]
        self._yaw = _wrap_pi(float(yaw_rad))
        self._yaw_rate = 0.0
        self._armed = False
        self._landed = True
        self._guidance = Guidance.IDLE
        self._setpoint = Setpoint()
        self._hold_ned_m = tuple(self._pos)
        self._hold_yaw = self._yaw
        self._takeoff_down_m = self._ground_down_m

    # ------------------------------------------------------------------ parameters
    @property
    def params(self) -> dict[str, float]:
        """PX4-named parameters of this vehicle (a copy)."""
        return dict(self._params)

    def set_param(self, name: str, value: float) -> None:
        """Set one parameter; unknown names and non-finite values raise PlantError."""
        if name not in DEFAULT_PARAMS:
            raise PlantError(f"unknown kinematic vehicle parameter {name!r}; known: {sorted(DEFAULT_PARAMS)}")
        value = float(value)
        if not math.isfinite(value) or value <= 0.0:
            raise PlantError(f"parameter {name} must be a positive number, got {value!r}")
        self._params[name] = value

    # ------------------------------------------------------------------ Vehicle protocol
    @property
    def time_s(self) -> float:
        return self._t_s

    def state(self) -> VehicleState:
        yaw = self._yaw
        # tilt needed for the horizontal acceleration, in the heading frame (small angle)
        an, ae = self._acc[0], self._acc[1]
        a_fwd = math.cos(yaw) * an + math.sin(yaw) * ae
        a_right = -math.sin(yaw) * an + math.cos(yaw) * ae
        pitch = -math.atan2(a_fwd, GRAVITY_M_S2) if not self._landed else 0.0
        roll = math.atan2(a_right, GRAVITY_M_S2) if not self._landed else 0.0
        cr, sr = math.cos(roll / 2), math.sin(roll / 2)
        cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
        cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
        quat = (
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        )
        return VehicleState(
            time_s=self._t_s,
            pos_ned_m=(self._pos[0], self._pos[1], self._pos[2]),
            vel_ned_m_s=(self._vel[0], self._vel[1], self._vel[2]),
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            rates_frd_rad_s=(0.0, 0.0, self._yaw_rate),
            quat_wxyz=quat,
            armed=self._armed,
            landed=self._landed,
            guidance=self._guidance,
            wind_ned_m_s=(0.0, 0.0, 0.0),
            wind_force_ned_n=(0.0, 0.0, 0.0),
        )

    def advance(self, duration_s: float) -> None:
        if not (duration_s >= 0.0 and math.isfinite(duration_s)):
            raise PlantError(f"advance() needs a finite duration >= 0, got {duration_s!r}")
        total = duration_s + self._carry_s
        steps = int(total / self._dt_s + 1e-9)
        self._carry_s = total - steps * self._dt_s
        for _ in range(steps):
            self._step(self._dt_s)

    def arm(self) -> None:
        if not self._landed:
            raise PlantError("cannot arm: vehicle is not on the ground")
        self._armed = True
        if self._guidance is Guidance.IDLE:
            self._guidance = Guidance.GROUND

    def disarm(self) -> None:
        self._armed = False
        self._guidance = Guidance.IDLE
        self._vel = [0.0, 0.0, 0.0] if self._landed else self._vel

    def set_guidance(self, guidance: Guidance, *, takeoff_alt_m: float | None = None) -> None:
        if not isinstance(guidance, Guidance):
            raise PlantError(f"guidance must be a Guidance, got {guidance!r}")
        if guidance is Guidance.TAKEOFF:
            if takeoff_alt_m is None or not (takeoff_alt_m > 0.0 and math.isfinite(takeoff_alt_m)):
                raise PlantError(f"TAKEOFF needs a positive takeoff_alt_m, got {takeoff_alt_m!r}")
            self._takeoff_down_m = self._ground_down_m - takeoff_alt_m
            self._hold_ned_m = (self._pos[0], self._pos[1], self._takeoff_down_m)
            self._hold_yaw = self._yaw
        elif guidance is Guidance.HOLD:
            self._hold_ned_m = tuple(self._pos)
            self._hold_yaw = self._yaw
        elif guidance is Guidance.LAND:
            self._hold_ned_m = tuple(self._pos)
            self._hold_yaw = self._yaw
        if not self._armed and guidance not in (Guidance.IDLE,):
            # a disarmed vehicle keeps its motors off whatever it is told
            self._guidance = Guidance.IDLE
            return
        if guidance is Guidance.IDLE and self._armed:
            guidance = Guidance.GROUND if self._landed else Guidance.HOLD
        self._guidance = guidance

    def set_setpoint(self, setpoint: Setpoint) -> None:
        fields = []
        for vec in (setpoint.pos_ned_m, setpoint.vel_ned_m_s):
            if vec is not None:
                fields.extend(vec)
        for scalar in (setpoint.yaw_rad, setpoint.yaw_rate_rad_s):
            if scalar is not None:
                fields.append(scalar)
        if not _finite(fields):
            _log.warning("non-finite setpoint %r rejected: holding position", setpoint)
            self._setpoint = Setpoint(pos_ned_m=(self._pos[0], self._pos[1], self._pos[2]), yaw_rad=self._yaw)
            return
        self._setpoint = setpoint

    # ------------------------------------------------------------------ internals
    def _position_velocity(self, target, ff=(0.0, 0.0, 0.0)) -> list[float]:
        kxy, kz = self._params["MPC_XY_P"], self._params["MPC_Z_P"]
        return [
            kxy * (target[0] - self._pos[0]) + ff[0],
            kxy * (target[1] - self._pos[1]) + ff[1],
            kz * (target[2] - self._pos[2]) + ff[2],
        ]

    def _command(self) -> tuple[list[float], float | None, float]:
        """Commanded velocity, yaw target (or None) and yaw rate for the current guidance."""
        g = self._guidance
        if g in (Guidance.IDLE, Guidance.GROUND):
            return [0.0, 0.0, 0.0], None, 0.0
        if g is Guidance.TAKEOFF:
            v = self._position_velocity(self._hold_ned_m)
            v[2] = max(v[2], -self._params["MPC_TKO_SPEED"])
            return v, self._hold_yaw, 0.0
        if g is Guidance.HOLD:
            return self._position_velocity(self._hold_ned_m), self._hold_yaw, 0.0
        if g is Guidance.LAND:
            target = (self._hold_ned_m[0], self._hold_ned_m[1], self._pos[2])
            v = self._position_velocity(target)
            v[2] = self._params["MPC_LAND_SPEED"]
            return v, self._hold_yaw, 0.0
        sp = self._setpoint  # OFFBOARD
        if sp.pos_ned_m is not None:
            v = self._position_velocity(sp.pos_ned_m, sp.vel_ned_m_s or (0.0, 0.0, 0.0))
        elif sp.vel_ned_m_s is not None:
            v = list(sp.vel_ned_m_s)
        else:
            v = [0.0, 0.0, 0.0]
        yaw_rate = sp.yaw_rate_rad_s if sp.yaw_rate_rad_s is not None else 0.0
        return v, sp.yaw_rad, yaw_rate

    def _step(self, dt: float) -> None:
        self._t_s += dt
        if not self._armed:
            self._acc = [0.0, 0.0, 0.0]
            if self._landed:
                self._vel = [0.0, 0.0, 0.0]
                return
        v_cmd, yaw_target, yaw_rate_cmd = self._command()
        # limits
        vxy_max = self._params["MPC_XY_VEL_MAX"]
        vxy = math.hypot(v_cmd[0], v_cmd[1])
        if vxy > vxy_max:
            v_cmd[0] *= vxy_max / vxy
            v_cmd[1] *= vxy_max / vxy
        v_cmd[2] = _clamp(v_cmd[2], -self._params["MPC_Z_VEL_MAX_UP"], self._params["MPC_Z_VEL_MAX_DN"])
        if not self._armed:
            v_cmd = [0.0, 0.0, 9.0]   # motors off: fall (crudely)
        # first-order response, exact over the step
        alpha = 1.0 - math.exp(-dt / self._tau_s)
        for i in range(3):
            dv = (v_cmd[i] - self._vel[i]) * alpha
            self._acc[i] = dv / dt
            self._vel[i] += dv
            self._pos[i] += self._vel[i] * dt
        # yaw
        rate_max = math.radians(self._params["MPC_YAWRAUTO_MAX"])
        if yaw_target is not None:
            err = _wrap_pi(yaw_target - self._yaw)
            self._yaw_rate = _clamp(2.0 * err, -rate_max, rate_max)
        else:
            self._yaw_rate = _clamp(yaw_rate_cmd, -rate_max, rate_max) if self._guidance is Guidance.OFFBOARD else 0.0
        self._yaw = _wrap_pi(self._yaw + self._yaw_rate * dt)
        # ground contact and landed detection
        if self._pos[2] >= self._ground_down_m:
            self._pos[2] = self._ground_down_m
            if self._vel[2] > 0.0:
                self._vel[2] = 0.0
            if v_cmd[2] >= 0.0 and not self._landed:
                self._landed = True
                self._vel = [0.0, 0.0, 0.0]
                self._acc = [0.0, 0.0, 0.0]
                if self._armed and self._guidance is Guidance.LAND:
                    self._guidance = Guidance.GROUND
        elif self._landed and self._pos[2] < self._ground_down_m - 0.05:
            self._landed = False
        if self._landed:
            # friction: on the ground the vehicle does not slide
            self._vel[0] = self._vel[1] = 0.0
        if self._guidance is Guidance.TAKEOFF and abs(self._pos[2] - self._takeoff_down_m) < 0.03:
            self._guidance = Guidance.HOLD
