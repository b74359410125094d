"""Pure pieces of the PX4-style inner loop, on plain floats (no numpy: they run every physics step):
PX4's attitude setpoint and attitude error, the quad-X mixer and the thrust table.

Quaternions are (w, x, y, z) tuples, rotating body FRD to local NED (`etasmc_sitl.rotations`, where
the quaternion algebra lives). The loops that use these are `etasmc_sitl.plant.inner_loop`.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from etasmc_sitl.rotations import body_z_in_ned, quat_conj, quat_from_matrix, quat_mul

Quat = tuple[float, float, float, float]


def bodyz_to_attitude(bz: tuple[float, float, float], yaw_rad: float) -> Quat:
    """Attitude whose body z axis is the unit vector `bz` (NED) and whose heading is `yaw_rad`
    (PX4's ControlMath::bodyzToAttitude)."""
    zx, zy, zz = bz
    ycx, ycy = -math.sin(yaw_rad), math.cos(yaw_rad)
    # body_x = y_C x body_z
    xx, xy, xz = ycy * zz, -ycx * zz, ycx * zy - ycy * zx
    if zz < 0.0:
        xx, xy, xz = -xx, -xy, -xz
    n = math.sqrt(xx * xx + xy * xy + xz * xz)
    if n < 1e-9:
        xx, xy, xz, n = 0.0, 0.0, 1.0, 1.0
    xx, xy, xz = xx / n, xy / n, xz / n
    # body_y = body_z x body_x
    yx, yy, yz = zy * xz - zz * xy, zz * xx - zx * xz, zx * xy - zy * xx
    return quat_from_matrix(((xx, yx, zx), (xy, yy, zy), (xz, yz, zz)))


def quat_between(src: tuple[float, float, float], dst: tuple[float, float, float]) -> Quat:
    """Shortest rotation taking unit vector src to unit vector dst."""
    cx = src[1] * dst[2] - src[2] * dst[1]
    cy = src[2] * dst[0] - src[0] * dst[2]
    cz = src[0] * dst[1] - src[1] * dst[0]
    d = src[0] * dst[0] + src[1] * dst[1] + src[2] * dst[2]
    if d < -1.0 + 1e-9 and cx * cx + cy * cy + cz * cz < 1e-12:
        # opposite: half turn about any axis orthogonal to src
        if abs(src[0]) < 0.9:
            ax, ay, az = 0.0, src[2], -src[1]
        else:
            ax, ay, az = -src[2], 0.0, src[0]
        n = math.sqrt(ax * ax + ay * ay + az * az)
        return (0.0, ax / n, ay / n, az / n)
    w = d + 1.0
    n = math.sqrt(w * w + cx * cx + cy * cy + cz * cz)
    return (w / n, cx / n, cy / n, cz / n)


def attitude_error_rates(q: Quat, qd: Quat, gains: tuple[float, float, float], yaw_weight: float
                         ) -> tuple[float, float, float]:
    """PX4's AttitudeControl::update without the feed-forward: body rate setpoint (rad/s) that turns
    attitude q toward qd, tilt first and yaw with weight `yaw_weight` (0..1)."""
    e_z = body_z_in_ned(q)
    e_z_d = body_z_in_ned(qd)
    qd_red = quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd
    else:
        qd_red = quat_mul(qd_red, q)
    q_mix = quat_mul(quat_conj(qd_red), qd)
    if q_mix[0] < 0.0:
        q_mix = (-q_mix[0], -q_mix[1], -q_mix[2], -q_mix[3])
    mw = min(1.0, max(-1.0, q_mix[0]))
    mz = min(1.0, max(-1.0, q_mix[3]))
    qd = quat_mul(qd_red, (math.cos(yaw_weight * math.acos(mw)), 0.0, 0.0, math.sin(yaw_weight * math.asin(mz))))
    qe = quat_mul(quat_conj(q), qd)
    s = 2.0 if qe[0] >= 0.0 else -2.0
    return (s * qe[1] * gains[0], s * qe[2] * gains[1], s * qe[3] * gains[2])


def mixer_matrix(motor_xy_frd_m: Sequence[tuple[float, float]], yaw_signs: Sequence[float],
                 torque_ratio_m: float) -> tuple[tuple[float, float, float, float], ...]:
    """Rows i: motor i's thrust per (collective N, roll N m, pitch N m, yaw N m).

    A rotor at (x, y) with thrust T up (-z) gives roll -y T, pitch x T, yaw s k T."""
    a = np.array([[1.0] * 4,
                  [-y for _, y in motor_xy_frd_m],
                  [x for x, _ in motor_xy_frd_m],
                  [s * torque_ratio_m for s in yaw_signs]])
    b = np.linalg.inv(a)
    return tuple(tuple(float(v) for v in row) for row in b)


def mix(b: Sequence[Sequence[float]], thrust_n: float, tau_x: float, tau_y: float, tau_z: float,
        t_max_n: float) -> list[float]:
    """Per-motor thrusts in [0, t_max_n] for a collective thrust and body torques (4 motors).

    Priorities as PX4 without airmode: roll and pitch first (scaled down if they alone do not
    fit), the collective shifted to make room for them, yaw last (scaled to what is left).
    Unrolled over the four motors: this runs every physics step."""
    b0, b1, b2, b3 = b
    r0 = b0[1] * tau_x + b0[2] * tau_y
    r1 = b1[1] * tau_x + b1[2] * tau_y
    r2 = b2[1] * tau_x + b2[2] * tau_y
    r3 = b3[1] * tau_x + b3[2] * tau_y
    lo = min(r0, r1, r2, r3)
    hi = max(r0, r1, r2, r3)
    span = hi - lo
    if span > t_max_n:
        f = t_max_n / span
        r0, r1, r2, r3 = r0 * f, r1 * f, r2 * f, r3 * f
        lo, hi = lo * f, hi * f
    c = thrust_n * 0.25
    if c + hi > t_max_n:
        c = t_max_n - hi
    if c + lo < 0.0:
        c = -lo
    bases = (c + r0, c + r1, c + r2, c + r3)
    yaws = (b0[3] * tau_z, b1[3] * tau_z, b2[3] * tau_z, b3[3] * tau_z)
    f = 1.0
    for base, y in zip(bases, yaws):
        if y > 0.0:
            if base + y > t_max_n:
                f = min(f, (t_max_n - base) / y)
        elif y < 0.0 and base + y < 0.0:
            f = min(f, -base / y)
    if f < 0.0:
        f = 0.0
    out = []
    for base, y in zip(bases, yaws):
        t = base + f * y
        out.append(0.0 if t < 0.0 else t_max_n if t > t_max_n else t)
    return out


class ThrustCurve:
    """Piecewise-linear thrust(command) table and its exact inverse."""

    __slots__ = ("u", "t", "slopes")

    def __init__(self, u: Sequence[float], t: Sequence[float]) -> None:
        self.u = tuple(u)
        self.t = tuple(t)
        self.slopes = tuple((self.u[i + 1] - self.u[i]) / (self.t[i + 1] - self.t[i]) for i in range(len(t) - 1))

    def thrust(self, cmd: float) -> float:
        u, t = self.u, self.t
        i = min(max(bisect.bisect_right(u, cmd) - 1, 0), len(u) - 2)
        return t[i] + (cmd - u[i]) * (t[i + 1] - t[i]) / (u[i + 1] - u[i])

    def command(self, thrust_n: float) -> float:
        t = self.t
        if thrust_n <= 0.0:
            return 0.0
        if thrust_n >= t[-1]:
            return 1.0
        i = bisect.bisect_right(t, thrust_n) - 1
        return self.u[i] + (thrust_n - t[i]) * self.slopes[i]
