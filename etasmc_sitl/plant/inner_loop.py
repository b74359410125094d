"""PX4's multicopter cascade as pure functions of floats: no JSBSim, no clock, no hidden state.

    position P (MPC_XY_P, MPC_Z_P) + limits                  `velocity_setpoint`
    -> velocity PID with acceleration output (MPC_*_VEL_*_ACC), thrust vector with tilt limit
       (MPC_TILTMAX_AIR) and the model's hover thrust, attitude setpoint   `velocity_control`
    -> attitude P with PX4's yaw weighting (MC_*_P), rate limits          `attitude_control`
    -> rate PID (MC_*RATE_*)                                              `rate_control`
    -> mixer and thrust table (`etasmc_sitl.plant.control.mix`, `ThrustCurve`)

Each stateful stage takes its memory (integrators, filtered derivatives, the previous sample) and
returns the new memory beside its command, in the spirit of filterpy's `predict(x, P, F, Q) -> (x, P)`;
gains come in a frozen `...Gains` built once per parameter change (`velocity_gains`, ...). The JSBSim
vehicle calls these at their PX4 loop rates; the position stage is shared with the kinematic stand-in.
Plain floats, unrolled over the axes: the rate stage runs every physics step of every vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from etasmc_sitl.plant.control import attitude_error_rates, bodyz_to_attitude
from etasmc_sitl.rotations import ned_down_in_body

GRAVITY_M_S2 = 9.80665
RATE_INT_LIM = 40.0        # rad/s^2, rate integrator clamp (PX4: MC_RR_INT_LIM, normalized)
DGYRO_CUTOFF_HZ = 30.0     # PX4 IMU_DGYRO_CUTOFF
VDOT_TAU_S = 0.02          # low-pass on the velocity derivative of the D term
_DEG = math.pi / 180.0

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]
# a loop's memory: (integrator, filtered derivative, previous sample), one value per axis
VelocityMemory = tuple[Vec3, Vec3, Vec3]
RateMemory = tuple[Vec3, Vec3, Vec3]
ZERO_MEMORY: tuple[Vec3, Vec3, Vec3] = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


# ----------------------------------------------------------------- position
def velocity_setpoint(xy_target: tuple[float, float] | None, down_target: float | None, ff: Vec3, pos: Vec3,
                      p: Mapping[str, float], climb_max_m_s: float) -> Vec3:
    """PX4's position P: velocity setpoint (NED) toward the targets (None: that axis follows the
    feed-forward alone), plus the feed-forward, the horizontal speed limited to MPC_XY_VEL_MAX and
    the vertical to [-climb_max_m_s, MPC_Z_VEL_MAX_DN]."""
    if xy_target is not None:
        tn, te = xy_target                       # a NaN axis: the feed-forward (velocity) alone
        sn = p["MPC_XY_P"] * (tn - pos[0]) + ff[0] if tn == tn else ff[0]
        se = p["MPC_XY_P"] * (te - pos[1]) + ff[1] if te == te else ff[1]
    else:
        sn, se = ff[0], ff[1]
    vmax = p["MPC_XY_VEL_MAX"]
    h = math.hypot(sn, se)
    if h > vmax:
        sn, se = sn * vmax / h, se * vmax / h
    sd = p["MPC_Z_P"] * (down_target - pos[2]) + ff[2] if down_target is not None else ff[2]
    sd = max(-climb_max_m_s, min(p["MPC_Z_VEL_MAX_DN"], sd))
    return sn, se, sd


# ----------------------------------------------------------------- velocity
@dataclass(frozen=True, slots=True)
class VelocityGains:
    kp_xy: float
    ki_xy: float
    kd_xy: float
    kp_z: float
    ki_z: float
    kd_z: float
    mass_kg: float
    tilt_tan: float           # tan(MPC_TILTMAX_AIR)
    thrust_min_n: float
    thrust_max_n: float
    vdot_alpha: float         # the D term's low-pass coefficient at the loop period
    dt_s: float


def velocity_gains(p: Mapping[str, float], *, mass_kg: float, max_thrust_per_motor_n: float,
                   dt_s: float) -> VelocityGains:
    return VelocityGains(p["MPC_XY_VEL_P_ACC"], p["MPC_XY_VEL_I_ACC"], p["MPC_XY_VEL_D_ACC"], p["MPC_Z_VEL_P_ACC"],
                         p["MPC_Z_VEL_I_ACC"], p["MPC_Z_VEL_D_ACC"], mass_kg, math.tan(p["MPC_TILTMAX_AIR"] * _DEG),
                         p["MPC_THR_MIN"] * 4.0 * max_thrust_per_motor_n,
                         p["MPC_THR_MAX"] * 4.0 * max_thrust_per_motor_n, dt_s / (dt_s + VDOT_TAU_S), dt_s)


def velocity_control(sp: Vec3, vel: Vec3, mem: VelocityMemory, g: VelocityGains, *, landed: bool,
                     yaw_sp_rad: float) -> tuple[float, Quat, VelocityMemory]:
    """PX4's velocity PID with acceleration output: (collective thrust N, attitude setpoint, new
    memory). Thrust direction from the horizontal acceleration within the tilt limit, gravity for
    the vertical; anti-windup: the vertical integrator freezes at the thrust limits, the horizontal
    tracks what is achievable; integrators off on the ground."""
    sn, se, sd = sp
    vn, ve, vd = vel
    (i0, i1, i2), (d0, d1, d2), (p0, p1, p2) = mem
    dt = g.dt_s
    # velocity derivative for D (low-passed finite difference)
    a = g.vdot_alpha
    d0 += a * ((vn - p0) / dt - d0)
    d1 += a * ((ve - p1) / dt - d1)
    d2 += a * ((vd - p2) / dt - d2)

    en, ee, ed = sn - vn, se - ve, sd - vd
    kp, ki, kd = g.kp_xy, g.ki_xy, g.kd_xy
    an = kp * en + i0 - kd * d0
    ae = kp * ee + i1 - kd * d1
    ad = g.kp_z * ed + i2 - g.kd_z * d2

    # thrust direction (body z, NED) from the horizontal acceleration, gravity for the vertical
    bx, by, bz = -an, -ae, GRAVITY_M_S2
    hor = math.hypot(bx, by)
    if hor > g.tilt_tan * bz:
        f = g.tilt_tan * bz / hor
        bx, by = bx * f, by * f
    nb = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx / nb, by / nb, bz / nb
    mass = g.mass_kg
    thrust = mass * (GRAVITY_M_S2 - ad) / bz
    thrust = min(g.thrust_max_n, max(g.thrust_min_n, thrust))
    # anti-windup: vertical freezes at the thrust limits, horizontal tracks what is achievable
    if (thrust <= g.thrust_min_n and ed > 0.0) or (thrust >= g.thrust_max_n and ed < 0.0):
        ed = 0.0
    if kp > 0.0:
        arw = 2.0 / kp
        acc_n, acc_e = -thrust * bx / mass, -thrust * by / mass
        en -= arw * (an - acc_n)
        ee -= arw * (ae - acc_e)
    if landed:
        i0 = i1 = 0.0
    else:
        i0 += ki * en * dt
        i1 += ki * ee * dt
    i2 = max(-GRAVITY_M_S2, min(GRAVITY_M_S2, i2 + g.ki_z * ed * dt))
    return thrust, bodyz_to_attitude((bx, by, bz), yaw_sp_rad), ((i0, i1, i2), (d0, d1, d2), (vn, ve, vd))


def vertical_thrust(sd: float, vel_d: float, mem: VelocityMemory, g: VelocityGains, *, landed: bool,
                    cos_tilt: float) -> tuple[float, VelocityMemory]:
    """The vertical half of `velocity_control` for an attitude given from outside (PX4's Altitude mode):
    collective thrust (N) so that the vertical velocity follows `sd` at a tilt whose cosine is `cos_tilt`,
    and the new memory (vertical integrator, D filter; the horizontal integrators are reset)."""
    (_i0, _i1, i2), (d0, d1, d2), (p0, p1, p2) = mem
    dt = g.dt_s
    d2 += g.vdot_alpha * ((vel_d - p2) / dt - d2)
    ed = sd - vel_d
    ad = g.kp_z * ed + i2 - g.kd_z * d2
    c = max(cos_tilt, 0.2)
    thrust = min(g.thrust_max_n, max(g.thrust_min_n, g.mass_kg * (GRAVITY_M_S2 - ad) / c))
    if (thrust <= g.thrust_min_n and ed > 0.0) or (thrust >= g.thrust_max_n and ed < 0.0) or landed:
        ed = 0.0
    i2 = max(-GRAVITY_M_S2, min(GRAVITY_M_S2, i2 + g.ki_z * ed * dt))
    return thrust, ((0.0, 0.0, i2), (d0, d1, d2), (p0, p1, vel_d))


# ----------------------------------------------------------------- attitude
@dataclass(frozen=True, slots=True)
class AttitudeGains:
    gains: Vec3               # roll, pitch, yaw (the yaw one divided by the yaw weight, as PX4)
    yaw_weight: float
    rate_max_rad_s: Vec3


def attitude_gains(p: Mapping[str, float]) -> AttitudeGains:
    roll_p, pitch_p, yaw_p = p["MC_ROLL_P"], p["MC_PITCH_P"], p["MC_YAW_P"]
    yaw_w = min(1.0, max(0.0, 2.0 * yaw_p / (roll_p + pitch_p))) if roll_p + pitch_p > 0 else 0.0
    return AttitudeGains((roll_p, pitch_p, yaw_p / yaw_w if yaw_w > 1e-4 else yaw_p), yaw_w,
                         (p["MC_ROLLRATE_MAX"] * _DEG, p["MC_PITCHRATE_MAX"] * _DEG, p["MC_YAWRATE_MAX"] * _DEG))


def attitude_control(q: Quat, q_sp: Quat, yaw_rate_ff_rad_s: float, g: AttitudeGains) -> Vec3:
    """PX4's AttitudeControl::update: body rate setpoint (FRD, rad/s) toward `q_sp`, plus the yaw
    rate feed-forward turned into body rates, each within its MC_*RATE_MAX."""
    rp, rq, rr = attitude_error_rates(q, q_sp, g.gains, g.yaw_weight)
    ff = yaw_rate_ff_rad_s
    if ff != 0.0:
        dx, dy, dz = ned_down_in_body(q)
        rp += dx * ff
        rq += dy * ff
        rr += dz * ff
    m0, m1, m2 = g.rate_max_rad_s
    return max(-m0, min(m0, rp)), max(-m1, min(m1, rq)), max(-m2, min(m2, rr))


# ----------------------------------------------------------------- rates
@dataclass(frozen=True, slots=True)
class RateGains:
    k: tuple[Vec3, Vec3, Vec3]       # (P, I, D) per axis, physical units (see etasmc_sitl.plant.params)
    dgyro_alpha: float               # the D term's low-pass coefficient at the loop period
    dt_s: float


def rate_gains(p: Mapping[str, float], dt_s: float) -> RateGains:
    return RateGains(((p["MC_ROLLRATE_P"], p["MC_ROLLRATE_I"], p["MC_ROLLRATE_D"]),
                      (p["MC_PITCHRATE_P"], p["MC_PITCHRATE_I"], p["MC_PITCHRATE_D"]),
                      (p["MC_YAWRATE_P"], p["MC_YAWRATE_I"], p["MC_YAWRATE_D"])),
                     1.0 - math.exp(-2.0 * math.pi * DGYRO_CUTOFF_HZ * dt_s), dt_s)


def rate_control(sp: Vec3, rates: Vec3, mem: RateMemory, g: RateGains, *, landed: bool) -> tuple[Vec3, RateMemory]:
    """PX4's rate PID, D on the measured rate's low-passed derivative: (angular acceleration wanted
    per axis, rad/s^2; new memory). The integrators clamp at RATE_INT_LIM and are off on the ground."""
    dt = g.dt_s
    a = g.dgyro_alpha
    sp0, sp1, sp2 = sp
    w0, w1, w2 = rates
    (i0, i1, i2), (r0, r1, r2), (q0, q1, q2) = mem
    (kp0, ki0, kd0), (kp1, ki1, kd1), (kp2, ki2, kd2) = g.k
    d0 = r0 + a * ((w0 - q0) / dt - r0)
    d1 = r1 + a * ((w1 - q1) / dt - r1)
    d2 = r2 + a * ((w2 - q2) / dt - r2)
    e0, e1, e2 = sp0 - w0, sp1 - w1, sp2 - w2
    acc = (kp0 * e0 + i0 - kd0 * d0, kp1 * e1 + i1 - kd1 * d1, kp2 * e2 + i2 - kd2 * d2)
    if landed:
        i0 = i1 = i2 = 0.0
    else:
        lim = RATE_INT_LIM
        i0 += ki0 * e0 * dt
        i1 += ki1 * e1 * dt
        i2 += ki2 * e2 * dt
        i0 = -lim if i0 < -lim else lim if i0 > lim else i0
        i1 = -lim if i1 < -lim else lim if i1 > lim else i1
        i2 = -lim if i2 < -lim else lim if i2 > lim else i2
    return acc, ((i0, i1, i2), (d0, d1, d2), (w0, w1, w2))
