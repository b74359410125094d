"""The real plant: one JSBSim FGFDMExec stepped at a fixed physics rate, with a PX4-style inner loop.

Cascade, as PX4's multicopter controllers (rates are parameters, see `params.py`):

    position P (MPC_XY_P, MPC_Z_P) -> velocity PID with acceleration output (MPC_*_VEL_*_ACC),
    every EKF2_PREDICT_US -> thrust vector (tilt limit MPC_TILTMAX_AIR, hover thrust from the
    model) -> attitude setpoint (body z + yaw) -> attitude P with yaw weighting (MC_*_P), at
    IMU_INTEG_RATE -> rate PID (MC_*RATE_*), at IMU_GYRO_RATEMAX -> quad-X mixer in newtons ->
    motor commands through the airframe's thrust table.

Frames: local NED shared by all vehicles (a common origin); `spawn_ned_m` is where this vehicle's
reference point (its CG) sits when resting on the ground, so `state().pos_ned_m == spawn_ned_m`
right after creation and the down component decreases by the height climbed. Body rates FRD.

Speed: every per-step quantity is a Python float, JSBSim is read and written through cached
property nodes (about 0.1 us per access), and the outer loops run at their own lower rates.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.plant.airframes import YAW_SIGNS, Airframe, load_fdm
from etasmc_sitl.plant.control import (ThrustCurve, attitude_error_rates, bodyz_to_attitude, mix, mixer_matrix,
                                       quat_from_euler, wrap_pi)
from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.plant.params import check_param, resolve_params
from etasmc_sitl.plant.wind import CALM, WindField

_log = logging.getLogger(__name__)

FT_M = 0.3048
LBF_N = 4.448222
SLUG_KG = 14.593903
SLUGFT2_KGM2 = 1.355818
GRAVITY_M_S2 = 9.80665
DEFAULT_PHYSICS_RATE_HZ = 500.0
_DEG = math.pi / 180.0
_RATE_INT_LIM = 40.0       # rad/s^2, rate integrator clamp (PX4: MC_RR_INT_LIM, normalized)
_DGYRO_CUTOFF_HZ = 30.0    # PX4 IMU_DGYRO_CUTOFF
_VDOT_TAU_S = 0.02         # low-pass on the velocity derivative of the D term
_LANDED_HEIGHT_M = 0.05    # below this height above the spawn point, with no vertical speed: landed
_LAND_CONFIRM_S = 0.3


def _finite(values: Sequence[float]) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


class JsbsimVehicle:
    """A multirotor flown by JSBSim with a PX4-style inner loop; implements `Vehicle`."""

    def __init__(self, frame: Airframe, *, spawn_ned_m: Sequence[float] = (0.0, 0.0, 0.0), yaw_rad: float = 0.0,
                 wind: WindField | None = None, physics_rate_hz: float | None = None,
                 params: Mapping[str, float] | None = None, seed: int = 0) -> None:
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
        self._p = resolve_params(frame.name, params)
        self._check_rates(self._p)
        self._spawn = (float(spawn_ned_m[0]), float(spawn_ned_m[1]), float(spawn_ned_m[2]))
        self._wind = wind if wind is not None else CALM
        self._seed = int(seed)

        fdm = load_fdm(frame, self._dt)
        self._fdm = fdm
        fdm.set_property_value("ic/h-agl-ft", frame.rest_height_m / FT_M)
        fdm.set_property_value("ic/psi-true-rad", wrap_pi(float(yaw_rad)) % (2.0 * math.pi))
        for k in ("ic/u-fps", "ic/v-fps", "ic/w-fps", "ic/p-rad_sec", "ic/q-rad_sec", "ic/r-rad_sec"):
            fdm.set_property_value(k, 0.0)
        if not fdm.run_ic():
            raise PlantError(f"JSBSim run_ic failed for {frame.name}")

        node = fdm.get_property_manager().get_node
        self._n_cmd = tuple(node(p) for p in frame.cmd_properties)
        self._n_pqr = (node("velocities/p-rad_sec"), node("velocities/q-rad_sec"), node("velocities/r-rad_sec"))
        self._n_euler = (node("attitude/phi-rad"), node("attitude/theta-rad"), node("attitude/psi-rad"))
        self._n_pos = (node("position/from-start-neu-n-ft"), node("position/from-start-neu-e-ft"),
                       node("position/from-start-neu-u-ft"))
        self._n_vel = (node("velocities/v-north-fps"), node("velocities/v-east-fps"), node("velocities/v-down-fps"))
        self._n_wind = (node("atmosphere/wind-north-fps"), node("atmosphere/wind-east-fps"),
                        node("atmosphere/wind-down-fps"))
        self._n_total_wind = (node("atmosphere/total-wind-north-fps"), node("atmosphere/total-wind-east-fps"),
                              node("atmosphere/total-wind-down-fps"))
        self._n_aero = (node("forces/fbx-aero-lbs"), node("forces/fby-aero-lbs"), node("forces/fbz-aero-lbs"))
        self._n_drag = (node(frame.drag_x_property), node(frame.drag_y_property))
        self._n_thrust_total = node("fcs/thrust-total-n")
        # JSBSim's from-start-neu offsets are not exactly zero at the initial condition: measure them.
        self._pos0_ft = tuple(nd.get_double_value() for nd in self._n_pos)

        self.mass_kg = fdm.get_property_value("inertia/mass-slugs") * SLUG_KG
        self.inertia_kg_m2 = tuple(fdm.get_property_value(f"inertia/i{a}-slugs_ft2") * SLUGFT2_KGM2
                                   for a in ("xx", "yy", "zz"))
        self._curve = ThrustCurve(frame.thrust_table_u, frame.thrust_table_n)
        self._mixer = mixer_matrix(frame.motor_xy_frd_m, YAW_SIGNS, frame.torque_ratio_m)
        self._t_max = frame.max_thrust_n
        self._idle_cmd = frame.idle_cmd

        self._steps = 0
        self._carry_s = 0.0
        self._guidance = Guidance.IDLE
        self._armed = False
        self._landed = True
        self._land_timer_s = 0.0
        self._setpoint: Setpoint | None = None
        self._nan_hold = False
        self._pos = self._spawn
        self._vel = (0.0, 0.0, 0.0)
        self._yaw_sp = wrap_pi(float(yaw_rad))
        self._yawrate_ff = 0.0
        self._xy_target: tuple[float, float] | None = None
        self._z_target: float | None = None
        self._takeoff_z: float | None = None
        self._reset_loops()
        self._apply_params()
        self.set_wind(self._wind)    # run_ic() resets the wind: everything atmospheric goes in after it
        self._write_cmds(0.0)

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
        self._dt_rate = self._div_rate * self._dt
        self._dt_vel = self._div_vel * self._dt
        self._k_rate = ((p["MC_ROLLRATE_P"], p["MC_ROLLRATE_I"], p["MC_ROLLRATE_D"]),
                        (p["MC_PITCHRATE_P"], p["MC_PITCHRATE_I"], p["MC_PITCHRATE_D"]),
                        (p["MC_YAWRATE_P"], p["MC_YAWRATE_I"], p["MC_YAWRATE_D"]))
        self._rate_max = (p["MC_ROLLRATE_MAX"] * _DEG, p["MC_PITCHRATE_MAX"] * _DEG, p["MC_YAWRATE_MAX"] * _DEG)
        roll_p, pitch_p, yaw_p = p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]
        yaw_w = min(1.0, max(0.0, 2.0 * yaw_p / (roll_p + pitch_p))) if roll_p + pitch_p > 0 else 0.0
        self._yaw_w = yaw_w
        self._att_gains = (roll_p, pitch_p, yaw_p / yaw_w if yaw_w > 1e-4 else yaw_p)
        self._dgyro_a = 1.0 - math.exp(-2.0 * math.pi * _DGYRO_CUTOFF_HZ * self._dt_rate)
        self._vdot_a = self._dt_vel / (self._dt_vel + _VDOT_TAU_S)
        self._tilt_tan = math.tan(p["MPC_TILTMAX_AIR"] * _DEG)
        self._thr_min = p["MPC_THR_MIN"] * 4.0 * self._t_max
        self._thr_max = p["MPC_THR_MAX"] * 4.0 * self._t_max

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
        self._p = trial
        self._apply_params()

    @property
    def physics_rate_hz(self) -> float:
        return self._physics_rate_hz

    @property
    def wind(self) -> WindField:
        return self._wind

    def set_wind(self, wind: WindField | None) -> None:
        """Replace the wind field from now on (None = calm). Turbulence settings go to JSBSim too."""
        if wind is not None and not isinstance(wind, WindField):
            raise ConfigError(f"wind {wind!r}: accepted a WindField or None")
        self._wind = wind if wind is not None else CALM
        turb = self._wind.turbulence
        fdm = self._fdm
        if turb is None:
            fdm.set_property_value("atmosphere/turb-type", 0)
        else:
            fdm.set_property_value("atmosphere/randomseed", self._seed)
            fdm.set_property_value("atmosphere/turb-type", turb.model.value)
            fdm.set_property_value("atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps",
                                   turb.windspeed_at_20ft_m_s / FT_M)
            fdm.set_property_value("atmosphere/turbulence/milspec/severity", turb.severity)
        self._apply_wind()

    def close(self) -> None:
        """Release the FDM and its property nodes; the vehicle cannot be stepped or read after."""
        self._fdm = None
        self._n_cmd = self._n_pqr = self._n_euler = self._n_pos = self._n_vel = None
        self._n_wind = self._n_total_wind = self._n_aero = self._n_drag = self._n_thrust_total = None

    def _require_open(self) -> None:
        if self._fdm is None:
            raise PlantError("vehicle is closed")

    def __enter__(self) -> JsbsimVehicle:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ----------------------------------------------------------------- Vehicle protocol
    @property
    def time_s(self) -> float:
        return self._steps * self._dt

    def arm(self) -> None:
        if not self._landed:
            raise PlantError("arm refused: the vehicle is not on the ground")
        if not self._armed:
            self._armed = True
            self._guidance = Guidance.GROUND
            _log.info("armed at t=%.3f s", self.time_s)

    def disarm(self) -> None:
        if self._armed:
            _log.info("disarmed at t=%.3f s (%s)", self.time_s, "landed" if self._landed else "IN FLIGHT")
        self._armed = False
        self._guidance = Guidance.IDLE
        self._reset_loops()
        self._write_cmds(0.0)

    def set_guidance(self, guidance: Guidance, *, takeoff_alt_m: float | None = None) -> None:
        if not isinstance(guidance, Guidance):
            raise ConfigError(f"guidance {guidance!r}: accepted {[g.name for g in Guidance]}")
        if guidance is Guidance.IDLE:
            self.disarm()
            return
        if not self._armed:
            raise PlantError(f"guidance {guidance.name} refused: the vehicle is disarmed")
        self._read_translation()
        n, e, d = self._pos
        if guidance is Guidance.GROUND:
            if not self._landed:
                raise PlantError("guidance GROUND refused: the vehicle is in the air (use LAND)")
        elif guidance is Guidance.TAKEOFF:
            alt = self._p["MIS_TAKEOFF_ALT"] if takeoff_alt_m is None else takeoff_alt_m
            if not _finite((alt,)) or alt <= 0.0:
                raise ConfigError(f"takeoff_alt_m {takeoff_alt_m!r}: accepted a positive height in metres")
            self._xy_target = (n, e)
            self._takeoff_z = self._spawn[2] - float(alt)
            self._z_target = self._takeoff_z
        elif guidance is Guidance.HOLD:
            self._xy_target = (n, e)
            self._z_target = d
        elif guidance is Guidance.LAND:
            self._xy_target = (n, e)
            self._z_target = None
            self._land_timer_s = 0.0
        elif guidance is Guidance.OFFBOARD:
            self._xy_target = (n, e)
            self._z_target = d
        if guidance is not self._guidance:
            _log.info("guidance %s -> %s at t=%.3f s", self._guidance.name, guidance.name, self.time_s)
        self._guidance = guidance
        self._yawrate_ff = 0.0

    def set_setpoint(self, setpoint: Setpoint) -> None:
        fields: list = []
        try:
            for v in (setpoint.pos_ned_m, setpoint.vel_ned_m_s):
                if v is not None:
                    fields.extend(v if len(v) == 3 else (math.nan,))
            for v in (setpoint.yaw_rad, setpoint.yaw_rate_rad_s):
                if v is not None:
                    fields.append(v)
        except (TypeError, AttributeError):
            fields = [math.nan]
        if not _finite(fields):
            self._read_translation()
            if not self._nan_hold:
                _log.warning("setpoint %r has NaN/inf or malformed fields: holding position at %s", setpoint,
                             tuple(round(x, 3) for x in self._pos))
            self._nan_hold = True
            self._setpoint = None
            self._xy_target = (self._pos[0], self._pos[1])
            self._z_target = self._pos[2]
            return
        self._nan_hold = False
        self._setpoint = setpoint

    def state(self) -> VehicleState:
        self._require_open()
        self._read_translation()
        phi, theta, psi = (n.get_double_value() for n in self._n_euler)
        yaw = wrap_pi(psi)
        cr, sr, cp, sp, cy, sy = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta), math.cos(yaw), math.sin(yaw)
        fx = self._n_aero[0].get_double_value() * LBF_N + self._n_drag[0].get_double_value()
        fy = self._n_aero[1].get_double_value() * LBF_N + self._n_drag[1].get_double_value()
        fz = self._n_aero[2].get_double_value() * LBF_N
        # body -> NED
        fn = cp * cy * fx + (sr * sp * cy - cr * sy) * fy + (cr * sp * cy + sr * sy) * fz
        fe = cp * sy * fx + (sr * sp * sy + cr * cy) * fy + (cr * sp * sy - sr * cy) * fz
        fd = -sp * fx + sr * cp * fy + cr * cp * fz
        return VehicleState(
            time_s=self.time_s,
            pos_ned_m=self._pos,
            vel_ned_m_s=self._vel,
            roll_rad=phi,
            pitch_rad=theta,
            yaw_rad=yaw,
            rates_frd_rad_s=tuple(n.get_double_value() for n in self._n_pqr),
            quat_wxyz=quat_from_euler(phi, theta, yaw),
            armed=self._armed,
            landed=self._landed,
            guidance=self._guidance,
            wind_ned_m_s=tuple(n.get_double_value() * FT_M for n in self._n_total_wind),
            wind_force_ned_n=(fn, fe, fd),
        )

    def thrust_total_n(self) -> float:
        """Sum of the four rotors' thrust now (N), as JSBSim applies it."""
        return self._n_thrust_total.get_double_value()

    def rotor_drag_coefficient_n_per_m_s(self) -> float:
        """k in F = -k v_air at the current total thrust (k = c T)."""
        return self.frame.rotor_drag_coef_s_m * self.thrust_total_n()

    def advance(self, duration_s: float) -> None:
        self._require_open()
        if not _finite((duration_s,)) or duration_s < 0.0:
            raise PlantError(f"advance: duration_s {duration_s!r} must be finite and >= 0")
        want = duration_s * self._physics_rate_hz + self._carry_s
        n = int(round(want))
        self._carry_s = want - n
        run = self._fdm.run
        wind_dynamic = not self._wind.is_uniform_steady
        div_vel, div_att, div_rate = self._div_vel, self._div_att, self._div_rate
        for _ in range(n):
            k = self._steps
            if wind_dynamic:
                self._apply_wind()
            if k % div_vel == 0:
                self._velocity_loop()
            if k % div_att == 0:
                self._attitude_loop()
            if k % div_rate == 0:
                self._rate_loop()
            run()
            self._steps = k + 1

    # ----------------------------------------------------------------- internals
    def _reset_loops(self) -> None:
        self._vel_int = [0.0, 0.0, 0.0]
        self._vdot = [0.0, 0.0, 0.0]
        self._vel_prev = (0.0, 0.0, 0.0)
        self._rate_int = [0.0, 0.0, 0.0]
        self._rate_prev = [0.0, 0.0, 0.0]
        self._rate_dot = [0.0, 0.0, 0.0]
        self._rate_sp = (0.0, 0.0, 0.0)
        self._q_sp = (1.0, 0.0, 0.0, 0.0)
        self._thrust_sp = 0.0

    def _write_cmds(self, u: float) -> None:
        for nd in self._n_cmd:
            nd.set_double_value(u)

    def _read_translation(self) -> None:
        s = self._spawn
        o = self._pos0_ft
        pn, pe, pu = self._n_pos
        self._pos = (s[0] + (pn.get_double_value() - o[0]) * FT_M, s[1] + (pe.get_double_value() - o[1]) * FT_M,
                     s[2] - (pu.get_double_value() - o[2]) * FT_M)
        vn, ve, vd = self._n_vel
        self._vel = (vn.get_double_value() * FT_M, ve.get_double_value() * FT_M, vd.get_double_value() * FT_M)

    def _apply_wind(self) -> None:
        if self._wind.is_uniform_steady:
            w = self._wind.steady_ned_m_s
        else:
            s = self._spawn
            o = self._pos0_ft
            pn, pe, pu = self._n_pos
            pos = (s[0] + (pn.get_double_value() - o[0]) * FT_M, s[1] + (pe.get_double_value() - o[1]) * FT_M,
                   s[2] - (pu.get_double_value() - o[2]) * FT_M)
            w = self._wind.wind_ned_m_s(self._steps * self._dt, pos)
        nn, ne, nd = self._n_wind
        nn.set_double_value(w[0] / FT_M)
        ne.set_double_value(w[1] / FT_M)
        nd.set_double_value(w[2] / FT_M)

    def _targets(self) -> tuple[tuple[float, float] | None, float | None, tuple[float, float, float]]:
        """(xy position target, down target, velocity feed-forward) for the current guidance."""
        g = self._guidance
        p = self._p
        if g is Guidance.LAND:
            return self._xy_target, None, (0.0, 0.0, p["MPC_LAND_SPEED"])
        if g is Guidance.OFFBOARD and self._setpoint is not None and not self._nan_hold:
            sp = self._setpoint
            ff = sp.vel_ned_m_s if sp.vel_ned_m_s is not None else (0.0, 0.0, 0.0)
            if sp.yaw_rad is not None:
                self._yaw_sp = wrap_pi(sp.yaw_rad)
                self._yawrate_ff = 0.0
            elif sp.yaw_rate_rad_s is not None:
                self._yawrate_ff = sp.yaw_rate_rad_s
                self._yaw_sp = wrap_pi(self._yaw_sp + sp.yaw_rate_rad_s * self._dt_vel)
            if sp.pos_ned_m is not None:
                return (sp.pos_ned_m[0], sp.pos_ned_m[1]), sp.pos_ned_m[2], ff
            if sp.vel_ned_m_s is not None:
                return None, None, ff
        return self._xy_target, self._z_target, (0.0, 0.0, 0.0)

    def _velocity_loop(self) -> None:
        g = self._guidance
        if g is Guidance.IDLE or g is Guidance.GROUND:
            return
        self._read_translation()
        p = self._p
        n, e, d = self._pos
        vn, ve, vd = self._vel
        dt = self._dt_vel
        xy_t, z_t, ff = self._targets()
        if xy_t is not None:
            sn = p["MPC_XY_P"] * (xy_t[0] - n) + ff[0]
            se = p["MPC_XY_P"] * (xy_t[1] - e) + ff[1]
        else:
            sn, se = ff[0], ff[1]
        vmax = p["MPC_XY_VEL_MAX"]
        h = math.hypot(sn, se)
        if h > vmax:
            sn, se = sn * vmax / h, se * vmax / h
        sd = p["MPC_Z_P"] * (z_t - d) + ff[2] if z_t is not None else ff[2]
        up = p["MPC_TKO_SPEED"] if g is Guidance.TAKEOFF else p["MPC_Z_VEL_MAX_UP"]
        sd = max(-up, min(p["MPC_Z_VEL_MAX_DN"], sd))

        # velocity derivative for D (low-passed finite difference)
        a = self._vdot_a
        vp = self._vel_prev
        vdot = self._vdot
        vdot[0] += a * ((vn - vp[0]) / dt - vdot[0])
        vdot[1] += a * ((ve - vp[1]) / dt - vdot[1])
        vdot[2] += a * ((vd - vp[2]) / dt - vdot[2])
        self._vel_prev = (vn, ve, vd)

        en, ee, ed = sn - vn, se - ve, sd - vd
        kp, ki, kd = p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"]
        zp, zi, zd = p["MPC_Z_VEL_P_ACC"], p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"]
        vi = self._vel_int
        an = kp * en + vi[0] - kd * vdot[0]
        ae = kp * ee + vi[1] - kd * vdot[1]
        ad = zp * ed + vi[2] - zd * vdot[2]

        # thrust direction (body z, NED) from the horizontal acceleration, gravity for the vertical
        bx, by, bz = -an, -ae, GRAVITY_M_S2
        hor = math.hypot(bx, by)
        if hor > self._tilt_tan * bz:
            f = self._tilt_tan * bz / hor
            bx, by = bx * f, by * f
        nb = math.sqrt(bx * bx + by * by + bz * bz)
        bx, by, bz = bx / nb, by / nb, bz / nb
        thrust = self.mass_kg * (GRAVITY_M_S2 - ad) / bz
        thrust = min(self._thr_max, max(self._thr_min, thrust))
        # anti-windup: vertical freezes at the thrust limits, horizontal tracks what is achievable
        if (thrust <= self._thr_min and ed > 0.0) or (thrust >= self._thr_max and ed < 0.0):
            ed = 0.0
        if kp > 0.0:
            arw = 2.0 / kp
            acc_n, acc_e = -thrust * bx / self.mass_kg, -thrust * by / self.mass_kg
            en -= arw * (an - acc_n)
            ee -= arw * (ae - acc_e)
        if self._landed:
            vi[0] = vi[1] = 0.0
        else:
            vi[0] += ki * en * dt
            vi[1] += ki * ee * dt
        vi[2] = max(-GRAVITY_M_S2, min(GRAVITY_M_S2, vi[2] + zi * ed * dt))
        self._thrust_sp = thrust
        self._q_sp = bodyz_to_attitude((bx, by, bz), self._yaw_sp)

        # takeoff done / landed / airborne
        height = self._spawn[2] - d
        if self._landed and height > _LANDED_HEIGHT_M:
            self._landed = False
        if g is Guidance.TAKEOFF and self._takeoff_z is not None and abs(d - self._takeoff_z) < 0.05:
            self._guidance = Guidance.HOLD
            self._z_target = self._takeoff_z
            _log.info("takeoff complete at t=%.3f s, height %.3f m: HOLD", self.time_s, height)
        elif not self._landed:
            # land detector: on the ground, not moving, and (in LAND) descending or (otherwise)
            # pushing down with minimum thrust
            pressing = g is Guidance.LAND or thrust <= 1.05 * self._thr_min
            if height < _LANDED_HEIGHT_M and abs(vd) < 0.2 and pressing:
                self._land_timer_s += dt
                if self._land_timer_s >= _LAND_CONFIRM_S:
                    self._landed = True
                    self._land_timer_s = 0.0
                    if g is Guidance.LAND:
                        self._guidance = Guidance.GROUND
                        self._reset_loops()
                    _log.info("landed at t=%.3f s (%s)", self.time_s, g.name)
            else:
                self._land_timer_s = 0.0

    def _attitude_loop(self) -> None:
        g = self._guidance
        if g is Guidance.IDLE or g is Guidance.GROUND:
            return
        phi, theta, psi = (nd.get_double_value() for nd in self._n_euler)
        q = quat_from_euler(phi, theta, psi)
        rp, rq, rr = attitude_error_rates(q, self._q_sp, self._att_gains, self._yaw_w)
        ff = self._yawrate_ff
        if ff != 0.0:
            w, x, y, z = q
            rp += 2.0 * (x * z - w * y) * ff
            rq += 2.0 * (y * z + w * x) * ff
            rr += (w * w - x * x - y * y + z * z) * ff
        m = self._rate_max
        self._rate_sp = (max(-m[0], min(m[0], rp)), max(-m[1], min(m[1], rq)), max(-m[2], min(m[2], rr)))

    def _rate_loop(self) -> None:
        g = self._guidance
        if g is Guidance.IDLE:
            return
        if g is Guidance.GROUND:
            self._write_cmds(self._idle_cmd)
            return
        # Unrolled over the three axes, locals only: this runs every physics step.
        dt = self._dt_rate
        a = self._dgyro_a
        sp0, sp1, sp2 = self._rate_sp
        ri, rprev, rdot = self._rate_int, self._rate_prev, self._rate_dot
        (kp0, ki0, kd0), (kp1, ki1, kd1), (kp2, ki2, kd2) = self._k_rate
        n0, n1, n2 = self._n_pqr
        w0, w1, w2 = n0.get_double_value(), n1.get_double_value(), n2.get_double_value()
        d0 = rdot[0] + a * ((w0 - rprev[0]) / dt - rdot[0])
        d1 = rdot[1] + a * ((w1 - rprev[1]) / dt - rdot[1])
        d2 = rdot[2] + a * ((w2 - rprev[2]) / dt - rdot[2])
        rdot[0], rdot[1], rdot[2] = d0, d1, d2
        rprev[0], rprev[1], rprev[2] = w0, w1, w2
        e0, e1, e2 = sp0 - w0, sp1 - w1, sp2 - w2
        i0, i1, i2 = ri
        acc0 = kp0 * e0 + i0 - kd0 * d0
        acc1 = kp1 * e1 + i1 - kd1 * d1
        acc2 = kp2 * e2 + i2 - kd2 * d2
        if self._landed:
            ri[0] = ri[1] = ri[2] = 0.0
        else:
            lim = _RATE_INT_LIM
            i0 += ki0 * e0 * dt
            i1 += ki1 * e1 * dt
            i2 += ki2 * e2 * dt
            ri[0] = -lim if i0 < -lim else lim if i0 > lim else i0
            ri[1] = -lim if i1 < -lim else lim if i1 > lim else i1
            ri[2] = -lim if i2 < -lim else lim if i2 > lim else i2
        jx, jy, jz = self.inertia_kg_m2
        t0, t1, t2, t3 = mix(self._mixer, self._thrust_sp, jx * acc0, jy * acc1, jz * acc2, self._t_max)
        cmd = self._curve.command
        c0, c1, c2, c3 = self._n_cmd
        c0.set_double_value(cmd(t0))
        c1.set_double_value(cmd(t1))
        c2.set_double_value(cmd(t2))
        c3.set_double_value(cmd(t3))
