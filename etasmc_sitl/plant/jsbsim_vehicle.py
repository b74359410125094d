"""The real plant: one JSBSim FDM stepped at a fixed physics rate, flown by PX4's cascade.

This module assembles the pieces, each of which lives and is tested on its own:

    guidance (etasmc_sitl.plant.guidance.FlightTask: the mode's targets, shared with the kinematic
    stand-in) -> the pure inner loop (etasmc_sitl.plant.inner_loop) at PX4's loop rates:
    position and velocity every EKF2_PREDICT_US, attitude at IMU_INTEG_RATE, rates at
    IMU_GYRO_RATEMAX -> quad-X mixer in newtons and the airframe's thrust table (plant.control)
    -> JSBSim (plant.jsbsim_io) -> the land detector (plant.land_detector) on the way back.

Frames: local NED shared by all vehicles (a common origin); `spawn_ned_m` is where this vehicle's
reference point (its CG) sits when resting on the ground, so `state().pos_ned_m == spawn_ned_m`
right after creation and the down component decreases by the height climbed. Body rates FRD.

Speed: every per-step quantity is a Python float, JSBSim is read and written through cached
property nodes, and the outer loops run at their own lower rates.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.plant.airframes import YAW_SIGNS, Airframe
from etasmc_sitl.plant.control import ThrustCurve, mix, mixer_matrix
from etasmc_sitl.plant.guidance import FlightTask, checked_guidance
from etasmc_sitl.plant.inner_loop import (ZERO_MEMORY, attitude_control, attitude_gains, rate_control, rate_gains,
                                          velocity_control, velocity_gains, velocity_setpoint, vertical_thrust)
from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.plant.jsbsim_io import JsbsimFdm
from etasmc_sitl.plant.land_detector import MIN_THRUST_MARGIN, LandDetector
from etasmc_sitl.plant.params import DEFAULT_VELOCITY_LOOP, check_param, resolve_params
from etasmc_sitl.plant.wind import CALM, WindField
from etasmc_sitl.rotations import body_to_ned, body_z_in_ned, quat_from_euler, wrap_pi

_log = logging.getLogger(__name__)

DEFAULT_PHYSICS_RATE_HZ = 500.0


def _finite(values: Sequence[float]) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


class JsbsimVehicle:
    """A multirotor flown by JSBSim with a PX4-style inner loop; implements `Vehicle`."""

    def __init__(self, frame: Airframe, *, spawn_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 wind: WindField | None = None, physics_rate_hz: float | None = None,
                 params: Mapping[str, float] | None = None, seed: int = 0,
                 velocity_loop: str = DEFAULT_VELOCITY_LOOP) -> None:
        if len(spawn_ned_m) != 3 or not _finite(spawn_ned_m):
            raise ConfigError(f"spawn_ned_m {spawn_ned_m!r}: accepted three finite numbers (north, east, down)")
        if not _finite((yaw_rad,)):
            raise ConfigError(f"yaw_rad {yaw_rad!r}: accepted a finite number")
        if wind is not None and not isinstance(wind, WindField):
            raise ConfigError(f"wind {wind!r}: accepted a WindField (etasmc_sitl.plant.wind.load_wind) or None")
        rate = DEFAULT_PHYSICS_RATE_HZ if physics_rate_hz is None else physics_rate_hz
        if not _finite((rate,)) or rate <= 0.0:
            raise ConfigError(f"physics_rate_hz {physics_rate_hz!r}: accepted a positive number of Hz (>= 500 advised)")
        self.frame = frame
        self._physics_rate_hz = float(rate)
        self._dt = 1.0 / self._physics_rate_hz
        self._p = resolve_params(frame.name, params, velocity_loop=velocity_loop)
        self._check_rates(self._p)
        self._spawn = (float(spawn_ned_m[0]), float(spawn_ned_m[1]), float(spawn_ned_m[2]))
        self._wind = wind if wind is not None else CALM
        self._seed = int(seed)

        self._io: JsbsimFdm | None = JsbsimFdm(frame, self._dt, spawn_ned_m=self._spawn, yaw_rad=yaw_rad)
        self.mass_kg = self._io.mass_kg
        self.inertia_kg_m2 = self._io.inertia_kg_m2
        self._curve = ThrustCurve(frame.thrust_table_u, frame.thrust_table_n)
        self._mixer = mixer_matrix(frame.motor_xy_frd_m, YAW_SIGNS, frame.torque_ratio_m)
        self._t_max = frame.max_thrust_n
        self._idle_cmd = frame.idle_cmd
        if "MPC_THR_HOVER" not in (params or {}):     # the model's own hover thrust, as a tuned airframe file sets it
            hover = self.mass_kg * 9.80665 / (4.0 * self._t_max)
            self._p["MPC_THR_HOVER"] = min(max(round(hover, 3), 0.1), 0.8)

        self._steps = 0
        self._carry_s = 0.0
        self._armed = False
        self._land = LandDetector()
        self._task = FlightTask(ground_down_m=self._spawn[2], yaw_rad=yaw_rad, params=self._p)
        self._pos = self._spawn
        self._vel = (0.0, 0.0, 0.0)
        self._reset_loops()
        self._apply_params()
        self.set_wind(self._wind)    # run_ic() resets the wind: everything atmospheric goes in after it
        self._io.set_all_motors(0.0)

    # ----------------------------------------------------------------- configuration
    def _check_rates(self, p: Mapping[str, float]) -> None:
        loops = (("rate loop (IMU_GYRO_RATEMAX)", p["IMU_GYRO_RATEMAX"]),
                 ("attitude loop (IMU_INTEG_RATE)", p["IMU_INTEG_RATE"]),
                 ("velocity loop (1e6 / EKF2_PREDICT_US)", 1e6 / p["EKF2_PREDICT_US"]))
        for what, hz in loops:
            if self._physics_rate_hz < hz - 1e-9:
                raise ConfigError(f"physics rate {self._physics_rate_hz:g} Hz is below the {what} rate {hz:g} Hz; "
                                  "accepted: physics rate >= every loop rate")

    def _apply_params(self) -> None:
        p = self._p
        r = self._physics_rate_hz
        self._div_rate = max(1, round(r / p["IMU_GYRO_RATEMAX"]))
        self._div_att = max(1, round(r / p["IMU_INTEG_RATE"]))
        self._div_vel = max(1, round(r * p["EKF2_PREDICT_US"] * 1e-6))
        self._dt_vel = self._div_vel * self._dt
        self._rate_gains = rate_gains(p, self._div_rate * self._dt)
        self._att_gains = attitude_gains(p)
        self._vel_gains = velocity_gains(p, mass_kg=self.mass_kg, max_thrust_per_motor_n=self._t_max,
                                         dt_s=self._dt_vel)

    @property
    def params(self) -> dict[str, float]:
        """Current parameter values by PX4 name (a copy)."""
        return dict(self._p)

    def set_param(self, name: str, value: float) -> None:
        """Change one parameter now (validated; ConfigError on unknown names, bad values, bad rates)."""
        v = check_param(name, value)
        trial = dict(self._p)
        trial[name] = v
        self._check_rates(trial)
        self._p[name] = v           # in place: the flight task reads the same mapping
        self._apply_params()

    def set_wind(self, wind: WindField | None) -> None:
        """Replace the wind field from now on (None = calm). Turbulence settings go to JSBSim too."""
        if wind is not None and not isinstance(wind, WindField):
            raise ConfigError(f"wind {wind!r}: accepted a WindField or None")
        self._wind = wind if wind is not None else CALM
        self._require_open().set_turbulence(self._wind.turbulence, self._seed)
        self._apply_wind()

    def close(self) -> None:
        """Release the FDM and its property nodes; the vehicle cannot be stepped or read after."""
        if self._io is not None:
            self._io.close()
            self._io = None

    def _require_open(self) -> JsbsimFdm:
        if self._io is None:
            raise PlantError("vehicle is closed")
        return self._io

    def __enter__(self) -> JsbsimVehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------- Vehicle protocol
    @property
    def time_s(self) -> float:
        return self._steps * self._dt

    def arm(self) -> None:
        self._task.arm(landed=self._land.landed, time_s=self.time_s)
        self._armed = True

    def disarm(self) -> None:
        if self._armed:
            _log.info("disarmed at t=%.3f s (%s)", self.time_s, "landed" if self._land.landed else "IN FLIGHT")
        self._armed = False
        self._task.disarm()
        self._reset_loops()
        self._require_open().set_all_motors(0.0)

    def set_guidance(self, guidance: Guidance, *, takeoff_alt_m: float | None = None) -> None:
        g = checked_guidance(guidance)
        if g is Guidance.IDLE:
            self.disarm()
            return
        self._read_translation()
        self._task.request(g, armed=self._armed, landed=self._land.landed, pos_ned_m=self._pos, time_s=self.time_s,
                           takeoff_alt_m=takeoff_alt_m)
        if g is Guidance.LAND:
            self._land.restart()

    def set_setpoint(self, setpoint: Setpoint) -> None:
        self._read_translation()
        self._task.set_setpoint(setpoint, self._pos)

    def state(self) -> VehicleState:
        io = self._require_open()
        self._read_translation()
        phi, theta, psi = io.euler_rad()
        yaw = wrap_pi(psi)
        q = quat_from_euler(phi, theta, yaw)
        return VehicleState(
            time_s=self.time_s,
            pos_ned_m=self._pos,
            vel_ned_m_s=self._vel,
            roll_rad=phi,
            pitch_rad=theta,
            yaw_rad=yaw,
            rates_frd_rad_s=io.rates_frd_rad_s(),
            quat_wxyz=q,
            armed=self._armed,
            landed=self._land.landed,
            guidance=self._task.guidance,
            wind_ned_m_s=io.total_wind_ned_m_s(),
            wind_force_ned_n=body_to_ned(q, io.aero_force_frd_n()),
            thrust_fraction=io.thrust_total_n() / (4.0 * self._t_max),     # of the four rotors' maximum
            attitude_sp_wxyz=self._q_sp if self._armed and self._task.guidance is not Guidance.GROUND else None,
            thrust_sp_fraction=self._thrust_sp / (4.0 * self._t_max) if self._armed else math.nan,
        )

    def thrust_total_n(self) -> float:
        """Sum of the four rotors' thrust now (N), as JSBSim applies it."""
        return self._require_open().thrust_total_n()

    def rotor_drag_coefficient_n_per_m_s(self) -> float:
        """k in F = -k v_air at the current total thrust (k = c T)."""
        return self.frame.rotor_drag_coef_s_m * self.thrust_total_n()

    def advance(self, duration_s: float) -> None:
        io = self._require_open()
        if not _finite((duration_s,)) or duration_s < 0.0:
            raise PlantError(f"advance: duration_s {duration_s!r} must be finite and >= 0")
        want = duration_s * self._physics_rate_hz + self._carry_s
        n = int(round(want))
        self._carry_s = want - n
        run = io.run
        wind_dynamic = not self._wind.is_uniform_steady
        div_vel, div_att, div_rate = self._div_vel, self._div_att, self._div_rate
        for _ in range(n):
            k = self._steps
            if wind_dynamic:
                self._apply_wind()
            if k % div_vel == 0:
                self._velocity_step()
            if k % div_att == 0:
                self._attitude_step()
            if k % div_rate == 0:
                self._rate_step()
            run()
            self._steps = k + 1

    # ----------------------------------------------------------------- internals
    def _reset_loops(self) -> None:
        self._vel_mem = ZERO_MEMORY
        self._rate_mem = ZERO_MEMORY
        self._rate_sp = (0.0, 0.0, 0.0)
        self._q_sp = (1.0, 0.0, 0.0, 0.0)
        self._thrust_sp = 0.0
        self._rates_in: tuple[float, float, float] | None = None

    def _read_translation(self) -> None:
        io = self._require_open()
        self._pos = io.position_ned_m()
        self._vel = io.velocity_ned_m_s()

    def _apply_wind(self) -> None:
        io = self._io
        if self._wind.is_uniform_steady:
            w = self._wind.steady_ned_m_s
        else:
            w = self._wind.wind_ned_m_s(self._steps * self._dt, io.position_ned_m())
        io.set_wind_ned_m_s(w)

    def _velocity_step(self) -> None:
        task = self._task
        g = task.guidance
        if g is Guidance.IDLE or g is Guidance.GROUND:
            return
        self._read_translation()
        pos, vel = self._pos, self._vel
        land = self._land
        xy_t, down_t, ff = task.targets(self._dt_vel)
        att = task.attitude_target()
        if att is not None:
            # PX4's offboard attitude / rate modes and its Altitude mode: the attitude loop's setpoint from outside
            thrust = self._attitude_entry(att, down_t, ff, pos, vel, land.landed)
        else:
            sp = velocity_setpoint(xy_t, down_t, ff, pos, self._p, task.climb_limit_m_s())
            thrust, self._q_sp, self._vel_mem = velocity_control(sp, vel, self._vel_mem, self._vel_gains,
                                                                 landed=land.landed, yaw_sp_rad=task.yaw_sp_rad)
            self._rates_in = None
        self._thrust_sp = thrust

        # takeoff done / landed / airborne
        d = pos[2]
        height = self._spawn[2] - d
        land.check_airborne(height)
        if task.check_takeoff(d, self.time_s):
            return
        if not land.landed:
            # on the ground, not moving, and (in LAND) descending or (otherwise) pushing down with minimum thrust
            pressing = g is Guidance.LAND or thrust <= MIN_THRUST_MARGIN * self._vel_gains.thrust_min_n
            if land.update(height, vel[2], pressing, self._dt_vel):
                if task.touched_down():
                    self._reset_loops()
                _log.info("landed at t=%.3f s (%s)", self.time_s, g.name)

    def _attitude_entry(self, att: Setpoint, down_t: float | None, ff: tuple[float, float, float],
                        pos: tuple[float, float, float], vel: tuple[float, float, float], landed: bool) -> float:
        """An attitude or rate setpoint: the attitude loop's target (or the rate loop's), and the collective
        thrust (N): the setpoint's, or (an attitude without thrust) the vertical velocity loop's."""
        t_all = 4.0 * self._t_max
        q = att.attitude_wxyz
        if q is not None:
            n = math.sqrt(sum(c * c for c in q))
            self._q_sp = (q[0] / n, q[1] / n, q[2] / n, q[3] / n)
            self._rates_in = None
        else:
            self._rates_in = att.body_rates_frd_rad_s
            self._q_sp = quat_from_euler(*self._io.euler_rad())
        if att.thrust_fraction is not None or q is None:
            return (att.thrust_fraction or 0.0) * t_all
        sp = velocity_setpoint(None, down_t, ff, pos, self._p, self._task.climb_limit_m_s())
        cos_tilt = body_z_in_ned(self._q_sp)[2]
        thrust, self._vel_mem = vertical_thrust(sp[2], vel[2], self._vel_mem, self._vel_gains, landed=landed,
                                                cos_tilt=cos_tilt)
        return thrust

    def _attitude_step(self) -> None:
        g = self._task.guidance
        if g is Guidance.IDLE or g is Guidance.GROUND:
            return
        rates = self._rates_in
        if rates is not None:           # PX4's offboard rate mode: the rate loop's setpoint, within MC_*RATE_MAX
            m0, m1, m2 = self._att_gains.rate_max_rad_s
            self._rate_sp = (max(-m0, min(m0, rates[0])), max(-m1, min(m1, rates[1])), max(-m2, min(m2, rates[2])))
            return
        q = quat_from_euler(*self._io.euler_rad())
        self._rate_sp = attitude_control(q, self._q_sp, self._task.yaw_rate_ff_rad_s, self._att_gains)

    def _rate_step(self) -> None:
        g = self._task.guidance
        if g is Guidance.IDLE:
            return
        io = self._io
        if g is Guidance.GROUND:
            io.set_all_motors(self._idle_cmd)
            return
        acc, self._rate_mem = rate_control(self._rate_sp, io.rates_frd_rad_s(), self._rate_mem, self._rate_gains,
                                           landed=self._land.landed)
        jx, jy, jz = self.inertia_kg_m2
        t0, t1, t2, t3 = mix(self._mixer, self._thrust_sp, jx * acc[0], jy * acc[1], jz * acc[2], self._t_max)
        cmd = self._curve.command
        io.set_motors(cmd(t0), cmd(t1), cmd(t2), cmd(t3))
