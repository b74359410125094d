"""A kinematic stand-in for the real plant: a point mass with a first-order velocity response.

This is *not* a multirotor model. It exists so that the MAVLink shim, the simulator process and the
ground station can be tested quickly and deterministically behind the same `Vehicle` seam as the
JSBSim quadrotor. Its guidance is the JSBSim vehicle's own (`etasmc_sitl.plant.guidance.FlightTask`
and PX4's position P, `inner_loop.velocity_setpoint`), so it takes off, holds, lands and follows
offboard setpoints by the same rules and refuses the same commands; the actual velocity then
follows the commanded one with time constant `vel_tau_s`:

    dv/dt = (v_cmd - v) / vel_tau_s

integrated exactly over each physics step. The heading turns toward the guidance's heading
setpoint at twice the error plus the yaw-rate feed-forward, within MPC_YAWRAUTO_MAX. Roll and pitch
are the tilt a multirotor would need for the current horizontal acceleration (small-angle,
yaw-rotated), so attitude telemetry looks sane; the collective thrust it reports is PX4's default
hover thrust (MPC_THR_HOVER 0.5) in the air, 0 on the ground. The ground is the plane
`down = spawn down`; the vehicle cannot go below it and is landed when it touches it.

An attitude or body-rate setpoint (`Setpoint.is_attitude`: PX4's offboard attitude and rate modes, its
Altitude and Stabilized modes) makes it a point mass under its thrust vector instead: roll and pitch
follow the attitude setpoint with time constant `ATTITUDE_TAU_S` (or integrate the body rates), the
specific thrust is g times the thrust fraction over the hover thrust (MPC_THR_HOVER 0.5), or, with no
thrust (Altitude mode), what holds the vertical velocity loop's setpoint at that tilt; no drag.

Its parameters are a subset of the plant's (`etasmc_sitl.plant.params.PARAMS`, same definitions);
it also refuses a zero speed limit or gain (a stand-in that cannot move would stall a logic test
without saying why).
"""

from __future__ import annotations

import logging
import math
from types import MappingProxyType

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.plant.guidance import FlightTask, checked_guidance
from etasmc_sitl.plant.inner_loop import GRAVITY_M_S2, velocity_setpoint
from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.plant.params import PARAMS, unknown_parameter
from etasmc_sitl.rotations import body_z_in_ned, euler_from_quat, ned_to_heading, quat_from_euler, wrap_pi

_log = logging.getLogger(__name__)

HOVER_THRUST_FRACTION = 0.5          # PX4's MPC_THR_HOVER default
YAW_GAIN_1_S = 2.0                   # heading error -> yaw rate
ATTITUDE_TAU_S = 0.1                 # roll and pitch follow an attitude setpoint with this time constant
MAX_TILT_RAD = math.radians(80.0)    # an attitude setpoint's tilt is held below this
# its parameters (speed limits and gains must be > 0 here), defaults and ranges from PARAMS
_POSITIVE = ("MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TKO_SPEED", "MPC_LAND_SPEED",
             "MPC_XY_P", "MPC_Z_P", "MPC_YAWRAUTO_MAX")
PARAM_NAMES = (*_POSITIVE, "MIS_TAKEOFF_ALT", "MPC_THR_HOVER")   # MPC_THR_HOVER: served, its model hovers at 0.5
DEFAULT_PARAMS = MappingProxyType({name: PARAMS[name].default for name in PARAM_NAMES})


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
        self._yaw = wrap_pi(float(yaw_rad))
        self._yaw_rate = 0.0
        self._armed = False
        self._landed = True
        self._att: tuple[float, float] | None = None      # (roll, pitch) while flying an attitude setpoint
        self._att_sp = (1.0, 0.0, 0.0, 0.0)
        self._att_thrust = 0.0
        self._task = FlightTask(ground_down_m=self._ground_down_m, yaw_rad=self._yaw, params=self._params)

    # ------------------------------------------------------------------ parameters
    @property
    def params(self) -> dict[str, float]:
        """PX4-named parameters of this vehicle (a copy)."""
        return dict(self._params)

    def set_param(self, name: str, value: float) -> None:
        """Set one parameter: checked against its PX4 definition, and > 0 for the speeds and gains;
        anything else is a ConfigError and changes nothing."""
        if name not in DEFAULT_PARAMS:
            raise unknown_parameter(name, DEFAULT_PARAMS)
        v = PARAMS[name].check(value)
        if name in _POSITIVE and v <= 0.0:
            raise ConfigError(f"parameter {name}: value {v!r} refused by the kinematic vehicle; accepted: a number > 0 "
                              f"in [{PARAMS[name].min_value:g}, {PARAMS[name].max_value:g}]")
        self._params[name] = v

    def close(self) -> None:
        """Nothing to release."""

    # ------------------------------------------------------------------ Vehicle protocol
    @property
    def time_s(self) -> float:
        return self._t_s

    def state(self) -> VehicleState:
        yaw = self._yaw
        # tilt needed for the horizontal acceleration, in the heading frame (small angle)
        if self._att is not None:
            roll, pitch = self._att
            thrust = self._att_thrust
        else:
            a_fwd, a_right, _ = ned_to_heading((self._acc[0], self._acc[1], 0.0), yaw)
            pitch = -math.atan2(a_fwd, GRAVITY_M_S2) if not self._landed else 0.0
            roll = math.atan2(a_right, GRAVITY_M_S2) if not self._landed else 0.0
            thrust = HOVER_THRUST_FRACTION if self._armed and not self._landed else 0.0
        q = quat_from_euler(roll, pitch, yaw)
        flying = self._armed and self._task.guidance is not Guidance.GROUND
        return VehicleState(
            time_s=self._t_s,
            pos_ned_m=(self._pos[0], self._pos[1], self._pos[2]),
            vel_ned_m_s=(self._vel[0], self._vel[1], self._vel[2]),
            roll_rad=roll,
            pitch_rad=pitch,
            yaw_rad=yaw,
            rates_frd_rad_s=(0.0, 0.0, self._yaw_rate),
            quat_wxyz=q,
            armed=self._armed,
            landed=self._landed,
            guidance=self._task.guidance,
            wind_ned_m_s=(0.0, 0.0, 0.0),
            wind_force_ned_n=(0.0, 0.0, 0.0),
            thrust_fraction=thrust if self._armed else 0.0,
            attitude_sp_wxyz=(self._att_sp if self._att is not None else q) if flying else None,
            thrust_sp_fraction=thrust if self._armed else math.nan,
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
        self._task.arm(landed=self._landed, time_s=self._t_s)
        self._armed = True

    def disarm(self) -> None:
        self._armed = False
        self._task.disarm()
        self._vel = [0.0, 0.0, 0.0] if self._landed else self._vel

    def set_guidance(self, guidance: Guidance, *, takeoff_alt_m: float | None = None) -> None:
        g = checked_guidance(guidance)
        if g is Guidance.IDLE:
            self.disarm()
            return
        self._task.request(g, armed=self._armed, landed=self._landed, pos_ned_m=tuple(self._pos), time_s=self._t_s,
                           takeoff_alt_m=takeoff_alt_m)

    def set_setpoint(self, setpoint: Setpoint) -> None:
        self._task.set_setpoint(setpoint, tuple(self._pos))

    # ------------------------------------------------------------------ internals
    def _step(self, dt: float) -> None:
        self._t_s += dt
        if not self._armed:
            self._acc = [0.0, 0.0, 0.0]
            if self._landed:
                self._vel = [0.0, 0.0, 0.0]
                return
        task = self._task
        g = task.guidance
        flying = g is not Guidance.IDLE and g is not Guidance.GROUND
        att = task.attitude_target() if flying and self._armed else None
        if att is not None:
            self._attitude_step(att, dt)
            return
        self._att = None
        if flying:
            xy_t, down_t, ff = task.targets(dt)
            v_cmd = list(velocity_setpoint(xy_t, down_t, ff, self._pos, self._params, task.climb_limit_m_s()))
        else:
            v_cmd = [0.0, 0.0, 0.0]
        if not self._armed:
            v_cmd = [0.0, 0.0, 9.0]   # motors off: fall (crudely)
        # first-order response, exact over the step
        alpha = 1.0 - math.exp(-dt / self._tau_s)
        for i in range(3):
            dv = (v_cmd[i] - self._vel[i]) * alpha
            self._acc[i] = dv / dt
            self._vel[i] += dv
            self._pos[i] += self._vel[i] * dt
        # heading
        if flying:
            rate_max = math.radians(self._params["MPC_YAWRAUTO_MAX"])
            err = wrap_pi(task.yaw_sp_rad - self._yaw)
            self._yaw_rate = _clamp(YAW_GAIN_1_S * err + task.yaw_rate_ff_rad_s, -rate_max, rate_max)
        else:
            self._yaw_rate = 0.0
        self._yaw = wrap_pi(self._yaw + self._yaw_rate * dt)
        # ground contact and landed detection
        if self._pos[2] >= self._ground_down_m:
            self._pos[2] = self._ground_down_m
            if self._vel[2] > 0.0:
                self._vel[2] = 0.0
            if v_cmd[2] >= 0.0 and not self._landed:
                self._landed = True
                self._vel = [0.0, 0.0, 0.0]
                self._acc = [0.0, 0.0, 0.0]
                if self._armed:
                    task.touched_down()
        elif self._landed and self._pos[2] < self._ground_down_m - 0.05:
            self._landed = False
        if self._landed:
            # friction: on the ground the vehicle does not slide
            self._vel[0] = self._vel[1] = 0.0
        task.check_takeoff(self._pos[2], self._t_s)

    # ------------------------------------------------------------------ attitude setpoints
    def _attitude_step(self, att: Setpoint, dt: float) -> None:
        """One step under an attitude or body-rate setpoint: a point mass under its thrust vector."""
        task = self._task
        roll, pitch = self._att if self._att is not None else self._derived_tilt()
        if att.attitude_wxyz is not None:
            r_sp, p_sp, y_sp = euler_from_quat(att.attitude_wxyz)
            r_sp = _clamp(r_sp, -MAX_TILT_RAD, MAX_TILT_RAD)
            p_sp = _clamp(p_sp, -MAX_TILT_RAD, MAX_TILT_RAD)
            k = 1.0 - math.exp(-dt / ATTITUDE_TAU_S)
            roll += (r_sp - roll) * k
            pitch += (p_sp - pitch) * k
            rate_max = math.radians(self._params["MPC_YAWRAUTO_MAX"])
            ff = att.yaw_rate_rad_s or 0.0
            self._yaw_rate = _clamp(YAW_GAIN_1_S * wrap_pi(y_sp - self._yaw) + ff, -rate_max, rate_max)
            self._att_sp = quat_from_euler(r_sp, p_sp, y_sp)
        else:
            p, q, r = att.body_rates_frd_rad_s
            roll = _clamp(roll + p * dt, -MAX_TILT_RAD, MAX_TILT_RAD)
            pitch = _clamp(pitch + q * dt, -MAX_TILT_RAD, MAX_TILT_RAD)
            self._yaw_rate = r
            self._att_sp = quat_from_euler(roll, pitch, self._yaw)
        self._yaw = wrap_pi(self._yaw + self._yaw_rate * dt)
        bz = body_z_in_ned(quat_from_euler(roll, pitch, self._yaw))
        if att.thrust_fraction is not None or att.attitude_wxyz is None:
            spec = GRAVITY_M_S2 * (att.thrust_fraction or 0.0) / HOVER_THRUST_FRACTION
        else:
            # Altitude mode: the thrust that makes the vertical velocity follow the vertical loop's setpoint
            _, down_t, ff = task.targets(dt)
            sd = velocity_setpoint(None, down_t, ff, tuple(self._pos), self._params, task.climb_limit_m_s())[2]
            a_d = (sd - self._vel[2]) / self._tau_s
            spec = _clamp((GRAVITY_M_S2 - a_d) / max(bz[2], 0.2), 0.0, 2.0 * GRAVITY_M_S2)
        acc = (-spec * bz[0], -spec * bz[1], -spec * bz[2] + GRAVITY_M_S2)
        self._att = (roll, pitch)
        self._att_thrust = min(max(spec / GRAVITY_M_S2 * HOVER_THRUST_FRACTION, 0.0), 1.0)
        for i in range(3):
            self._acc[i] = acc[i]
            self._vel[i] += acc[i] * dt
            self._pos[i] += self._vel[i] * dt
        if self._pos[2] >= self._ground_down_m:
            self._pos[2] = self._ground_down_m
            self._vel = [0.0, 0.0, 0.0]
            if acc[2] >= 0.0 and not self._landed:
                self._landed = True
        elif self._landed and self._pos[2] < self._ground_down_m - 0.05:
            self._landed = False
        if self._landed:
            self._vel[0] = self._vel[1] = 0.0
            self._att = (0.0, 0.0)

    def _derived_tilt(self) -> tuple[float, float]:
        a_fwd, a_right, _ = ned_to_heading((self._acc[0], self._acc[1], 0.0), self._yaw)
        if self._landed:
            return 0.0, 0.0
        return math.atan2(a_right, GRAVITY_M_S2), -math.atan2(a_fwd, GRAVITY_M_S2)
