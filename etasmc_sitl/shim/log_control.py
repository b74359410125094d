"""The controller side of the flight log: setpoints down PX4's cascade and the motors, as uORB topics.

What the plant reports (`VehicleState`) is logged as it is: the attitude loop's setpoint (`attitude_sp_wxyz`) and
the collective thrust asked for (`thrust_sp_fraction`). What it does not report (the plant's Vehicle interface
carries no body-rate setpoint, no torque and no per-rotor command) is derived here, at the log's instants, with
the plant's own laws and gains (`etasmc_sitl.plant.inner_loop`, the vehicle's MC_* parameters, the plant's
defaults where a vehicle has none):

* vehicle_rates_setpoint: PX4's attitude law (`attitude_control`) from the attitude and its setpoint now, or the
  offboard body-rate setpoint within MC_*RATE_MAX;
* vehicle_torque_setpoint: PX4's rate law (`rate_control`), re-run here at 50 Hz with its own integrators (the
  plant runs it at IMU_GYRO_RATEMAX), its angular-acceleration demand normalised by MC_<axis>RATE_P times
  MC_<axis>RATE_MAX (the P term's demand at a full-scale rate error) and clipped to -1..1: PX4's torque setpoint
  is normalised too, by the airframe's effectiveness, which the shim cannot see;
* actuator_motors, actuator_outputs: that torque and the plant's collective thrust through a quad-X mixer in
  PX4's motor order (0 front right, 1 rear left, 2 front left, 3 rear right; yaw +1 +1 -1 -1: the plant's
  airframes) with unit arms (`plant.control.mix`: roll and pitch first, then yaw, as PX4 without airmode).
  A derived, normalised split of the collective: the real rotors' commands stay inside the plant. Outputs are
  PWM microseconds as SERVO_OUTPUT_RAW's scale (PWM_MAIN_MIN 1000, _MAX 2000, disarmed 900), motors 0..1
  (NaN: stopped, as ActuatorMotors.msg).

Setpoints in the local NED frame (LOCAL_POSITION_NED's), NaN where not controlled.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from etasmc_sitl.plant.control import mix, mixer_matrix
from etasmc_sitl.plant.inner_loop import ZERO_MEMORY, attitude_control, attitude_gains, rate_control, rate_gains, \
    velocity_setpoint
from etasmc_sitl.plant.interface import Guidance, Setpoint, VehicleState
from etasmc_sitl.plant.params import PARAMS as PLANT_PARAMS
from etasmc_sitl.rotations import body_to_ned
from etasmc_sitl.shim.context import ShimContext
from etasmc_sitl.shim.log_topics import MAX_MOTORS, MAX_OUTPUTS
from etasmc_sitl.shim.modes import FlightMode

NAN3 = (math.nan,) * 3
PWM_DISARMED, PWM_MIN, PWM_MAX = 900, 1000, 2000     # PX4's PWM_MAIN_DISn, _MINn, _MAXn defaults
_H = math.sqrt(0.5)
QUAD_X = mixer_matrix(((_H, _H), (-_H, -_H), (_H, -_H), (-_H, _H)), (1.0, 1.0, -1.0, -1.0), 1.0)
CONTROL_RATE_HZ = 50.0          # the rate law's evaluations here: vehicle_torque_setpoint's log rate
_PERIOD_US = int(round(1e6 / CONTROL_RATE_HZ))
_GAINS = ("MC_ROLL_P", "MC_PITCH_P", "MC_YAW_P", "MC_ROLLRATE_MAX", "MC_PITCHRATE_MAX", "MC_YAWRATE_MAX",
          "MC_ROLLRATE_P", "MC_ROLLRATE_I", "MC_ROLLRATE_D", "MC_PITCHRATE_P", "MC_PITCHRATE_I", "MC_PITCHRATE_D",
          "MC_YAWRATE_P", "MC_YAWRATE_I", "MC_YAWRATE_D")
_POSITION = ("MPC_XY_P", "MPC_Z_P", "MPC_XY_VEL_MAX", "MPC_Z_VEL_MAX_DN", "MPC_Z_VEL_MAX_UP", "MPC_TKO_SPEED")


def _gain_params(params: Mapping[str, float], names: tuple[str, ...]) -> dict[str, float]:
    return {n: float(params.get(n, PLANT_PARAMS[n].default)) for n in names}


class ControlEstimate:
    """The cascade's unreported outputs, evaluated at CONTROL_RATE_HZ (the rate law's integrators carried from one
    evaluation to the next). Built per flight from the vehicle's parameters (their values at arming)."""

    def __init__(self, params: Mapping[str, float]) -> None:
        p = _gain_params(params, _GAINS)
        self.position_params = _gain_params(params, _POSITION)
        self._att = attitude_gains(p)
        self._rate = rate_gains(p, 1.0 / CONTROL_RATE_HZ)
        # a rate P gain or limit of 0 (a test's) leaves that axis unnormalised rather than dividing by 0
        self._norm = tuple(p[f"MC_{a}RATE_P"] * math.radians(p[f"MC_{a}RATE_MAX"]) or 1.0 for a in ("ROLL", "PITCH", "YAW"))
        self._mem = ZERO_MEMORY
        self._t_us: int | None = None
        self.rates_sp = (0.0, 0.0, 0.0)
        self.torque = (0.0, 0.0, 0.0)
        self.thrust = 0.0
        self.motors: tuple[float, ...] | None = None     # None: stopped

    def at(self, shim: ShimContext, st: VehicleState, t_us: int) -> "ControlEstimate":
        """The estimate now: evaluated when CONTROL_RATE_HZ's period has passed since the last evaluation (the rate
        law's integrators step by that period), else the last one (a 20 Hz topic between two 50 Hz instants)."""
        last = self._t_us
        if last is None or t_us - last >= _PERIOD_US - 1 or not st.armed:
            self._t_us = t_us
            self._evaluate(shim, st)
        return self

    def _evaluate(self, shim: ShimContext, st: VehicleState) -> None:
        if not st.armed:
            self.rates_sp, self.torque, self.thrust, self.motors = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.0, None
            self._mem = ZERO_MEMORY
            return
        collective = st.thrust_sp_fraction if math.isfinite(st.thrust_sp_fraction) else shim.throttle_fraction(st)
        self.thrust = min(max(collective, 0.0), 1.0)
        sp = shim.commander.last_setpoint
        if st.guidance in (Guidance.IDLE, Guidance.GROUND) or st.attitude_sp_wxyz is None:
            self.rates_sp, self.torque = (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
            self._mem = ZERO_MEMORY
        else:
            if (shim.mode is FlightMode.OFFBOARD and sp is not None and sp.attitude_wxyz is None
                    and sp.body_rates_frd_rad_s is not None):
                m = self._att.rate_max_rad_s
                self.rates_sp = tuple(max(-mi, min(mi, r)) for r, mi in zip(sp.body_rates_frd_rad_s, m))
            else:
                self.rates_sp = attitude_control(st.quat_wxyz, st.attitude_sp_wxyz, yaw_rate_ff(shim), self._att)
            (a0, a1, a2), self._mem = rate_control(self.rates_sp, st.rates_frd_rad_s, self._mem, self._rate,
                                                   landed=st.landed)
            n0, n1, n2 = self._norm
            self.torque = (max(-1.0, min(1.0, a0 / n0)), max(-1.0, min(1.0, a1 / n1)), max(-1.0, min(1.0, a2 / n2)))
        self.motors = tuple(mix(QUAD_X, 4.0 * self.thrust, *self.torque, 1.0))


def yaw_rate_ff(shim: ShimContext) -> float:
    """The yaw-rate feed-forward the position controller is given (a yaw-rate setpoint without a yaw)."""
    sp = shim.commander.position_target()
    if sp is None or sp.yaw_rad is not None or sp.yaw_rate_rad_s is None:
        return 0.0
    return sp.yaw_rate_rad_s


def trajectory_values(shim: ShimContext, sp: Setpoint, t_us: int) -> dict[str, Any]:
    """A position/velocity setpoint as trajectory_setpoint (TrajectorySetpoint.msg), local NED."""
    frame = shim.local_frame()
    return {"timestamp": t_us,
            "position": NAN3 if sp.pos_ned_m is None else frame.to_local(sp.pos_ned_m),
            "velocity": NAN3 if sp.vel_ned_m_s is None else frame.vec_to_local(sp.vel_ned_m_s),
            "acceleration": NAN3, "jerk": NAN3,
            "yaw": math.nan if sp.yaw_rad is None else frame.yaw_to_local(sp.yaw_rad),
            "yawspeed": math.nan if sp.yaw_rate_rad_s is None else sp.yaw_rate_rad_s}


# ------------------------------------------------------------------ samplers: (shim, state, t_us, memory) -> fields
def sample_trajectory_setpoint(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    """PX4's: the offboard setpoint, while in Offboard with a position/velocity one."""
    sp = shim.commander.last_setpoint
    if shim.mode is not FlightMode.OFFBOARD or sp is None or sp.is_attitude:
        return None
    return trajectory_values(shim, sp, t_us)


def sample_local_position_setpoint(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    """What the position controller is given (commander.position_target) and the velocity setpoint its P law
    (plant.inner_loop.velocity_setpoint) makes of it here; the thrust vector from the attitude setpoint."""
    sp = shim.commander.position_target()
    if sp is None:
        return None
    frame = shim.local_frame()
    p = mem.control.position_params
    pos = sp.pos_ned_m
    xy = None if pos is None else (pos[0], pos[1])
    down = None if pos is None or pos[2] != pos[2] else pos[2]
    ff = sp.vel_ned_m_s or (0.0, 0.0, 0.0)
    climb = p["MPC_TKO_SPEED"] if st.guidance is Guidance.TAKEOFF else p["MPC_Z_VEL_MAX_UP"]
    vel = frame.vec_to_local(velocity_setpoint(xy, down, ff, st.pos_ned_m, p, climb))
    local = NAN3 if pos is None else tuple(math.nan if c != c else v for c, v in zip(pos, frame.to_local(
        tuple(0.0 if c != c else c for c in pos))))
    q = st.attitude_sp_wxyz
    thrust = NAN3 if q is None else frame.vec_to_local(body_to_ned(q, (0.0, 0.0, -mem.control.at(shim, st, t_us).thrust)))
    return {"timestamp": t_us, "x": local[0], "y": local[1], "z": local[2],
            "yaw": math.nan if sp.yaw_rad is None else frame.yaw_to_local(sp.yaw_rad),
            "yawspeed": math.nan if sp.yaw_rate_rad_s is None else sp.yaw_rate_rad_s,
            "vx": vel[0], "vy": vel[1], "vz": vel[2],
            "acceleration": NAN3, "jerk": NAN3, "thrust": thrust}


def sample_attitude_setpoint(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    q = st.attitude_sp_wxyz
    if q is None:
        return None
    thrust = mem.control.at(shim, st, t_us).thrust
    return {"timestamp": t_us, "yaw_sp_move_rate": yaw_rate_ff(shim), "q_d": shim.local_frame().quat_to_local(q),
            "thrust_body": (0.0, 0.0, -thrust)}


def sample_rates_setpoint(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    c = mem.control.at(shim, st, t_us)
    r = c.rates_sp
    return {"timestamp": t_us, "roll": r[0], "pitch": r[1], "yaw": r[2], "thrust_body": (0.0, 0.0, -c.thrust)}


def sample_thrust_setpoint(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    return {"timestamp": t_us, "timestamp_sample": t_us, "xyz": (0.0, 0.0, -mem.control.at(shim, st, t_us).thrust)}


def sample_torque_setpoint(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    return {"timestamp": t_us, "timestamp_sample": t_us, "xyz": mem.control.at(shim, st, t_us).torque}


def sample_actuator_motors(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    m = mem.control.at(shim, st, t_us).motors
    four = (math.nan,) * 4 if m is None else m
    return {"timestamp": t_us, "timestamp_sample": t_us, "control": (*four, *(math.nan,) * (MAX_MOTORS - 4))}


def sample_actuator_outputs(shim: ShimContext, st: VehicleState, t_us: int, mem: Any) -> dict[str, Any] | None:
    m = mem.control.at(shim, st, t_us).motors
    pwm = (PWM_DISARMED,) * 4 if m is None else tuple(PWM_MIN + u * (PWM_MAX - PWM_MIN) for u in m)
    return {"timestamp": t_us, "noutputs": 4, "output": (*pwm, *(0.0,) * (MAX_OUTPUTS - 4))}
