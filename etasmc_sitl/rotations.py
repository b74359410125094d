"""The one rotations module: attitude quaternions, body FRD <-> NED, Euler angles, yaw wrap.

Conventions (PX4's, MAVLink's, JSBSim's): a quaternion is a tuple (w, x, y, z), Hamilton product,
rotating body FRD (x forward, y right, z down) into NED (north, east, down): v_ned = R(q) v_frd with
R(q) the matrix of `quat_to_matrix`. Euler angles are ZYX (yaw, then pitch, then roll), radians.
The "heading frame" is the body frame without roll and pitch (x forward and level, y right and
level, z down), what MAVLink's BODY_NED setpoints use.

Plain floats and tuples, standard library only: the plant calls some of these every physics step,
where numpy's per-call overhead would cost more than the arithmetic. The quaternion helpers do not
normalise (every quaternion the plant makes is unit); `quat_normalized` is there for quaternions
read off a link.
"""

from __future__ import annotations

import math

Quat = tuple[float, float, float, float]
Vec3 = tuple[float, float, float]
Matrix3 = tuple[Vec3, Vec3, Vec3]

_NAN_QUAT: Quat = (math.nan, math.nan, math.nan, math.nan)


def wrap_pi(angle_rad: float) -> float:
    """An angle wrapped to (-pi, pi]."""
    a = math.fmod(angle_rad + math.pi, 2.0 * math.pi)
    if a <= 0.0:
        a += 2.0 * math.pi
    return a - math.pi


def quat_normalized(q: Quat) -> Quat:
    """q scaled to unit length; four NaNs when its norm is zero or not finite (a quaternion off a
    link that carries no attitude), so that every rotation by it is NaN rather than an exception."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not math.isfinite(n) or n == 0.0:
        return _NAN_QUAT
    return (w / n, x / n, y / n, z / n)


def quat_mul(a: Quat, b: Quat) -> Quat:
    """Hamilton product a b (rotate by b, then by a)."""
    aw, ax, ay, az = a
    bw, bx, by, bz = b
    return (aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw)


def quat_conj(q: Quat) -> Quat:
    """The conjugate: the inverse rotation of a unit quaternion."""
    return (q[0], -q[1], -q[2], -q[3])


def quat_from_euler(roll_rad: float, pitch_rad: float, yaw_rad: float) -> Quat:
    """ZYX Euler angles (yaw, then pitch, then roll) to a unit quaternion."""
    cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
    cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
    cy, sy = math.cos(0.5 * yaw_rad), math.sin(0.5 * yaw_rad)
    return (cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy)


def euler_from_quat(q: Quat) -> Vec3:
    """(roll, pitch, yaw) in radians, ZYX, of a unit quaternion; yaw in (-pi, pi], pitch in
    [-pi/2, pi/2] (clamped at the gimbal lock, where roll and yaw share one rotation)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def yaw_from_quat(q: Quat) -> float:
    """Heading (yaw, radians, (-pi, pi]) of a unit quaternion: the third ZYX Euler angle."""
    w, x, y, z = q
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def quat_to_matrix(q: Quat) -> Matrix3:
    """The body -> NED rotation matrix of a unit quaternion, as three rows."""
    w, x, y, z = q
    return ((1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)),
            (2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)),
            (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)))


def quat_from_matrix(r: Matrix3) -> Quat:
    """A rotation matrix (rows) to a unit quaternion with w >= 0 (the inverse of `quat_to_matrix`)."""
    tr = r[0][0] + r[1][1] + r[2][2]
    if tr > 0.0:
        s = math.sqrt(tr + 1.0) * 2.0
        q = (0.25 * s, (r[2][1] - r[1][2]) / s, (r[0][2] - r[2][0]) / s, (r[1][0] - r[0][1]) / s)
    elif r[0][0] > r[1][1] and r[0][0] > r[2][2]:
        s = math.sqrt(1.0 + r[0][0] - r[1][1] - r[2][2]) * 2.0
        q = ((r[2][1] - r[1][2]) / s, 0.25 * s, (r[0][1] + r[1][0]) / s, (r[0][2] + r[2][0]) / s)
    elif r[1][1] > r[2][2]:
        s = math.sqrt(1.0 + r[1][1] - r[0][0] - r[2][2]) * 2.0
        q = ((r[0][2] - r[2][0]) / s, (r[0][1] + r[1][0]) / s, 0.25 * s, (r[1][2] + r[2][1]) / s)
    else:
        s = math.sqrt(1.0 + r[2][2] - r[0][0] - r[1][1]) * 2.0
        q = ((r[1][0] - r[0][1]) / s, (r[0][2] + r[2][0]) / s, (r[1][2] + r[2][1]) / s, 0.25 * s)
    if q[0] < 0.0:
        q = (-q[0], -q[1], -q[2], -q[3])
    n = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


def body_to_ned(q: Quat, v_frd: Vec3) -> Vec3:
    """A body FRD vector in NED: R(q) v."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = quat_to_matrix(q)
    a, b, c = v_frd
    return (r00 * a + r01 * b + r02 * c, r10 * a + r11 * b + r12 * c, r20 * a + r21 * b + r22 * c)


def ned_to_body(q: Quat, v_ned: Vec3) -> Vec3:
    """A NED vector in body FRD: R(q)^T v."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = quat_to_matrix(q)
    a, b, c = v_ned
    return (r00 * a + r10 * b + r20 * c, r01 * a + r11 * b + r21 * c, r02 * a + r12 * b + r22 * c)


def body_z_in_ned(q: Quat) -> Vec3:
    """The body z axis (thrust points along -z) expressed in NED: the third column of R(q)."""
    w, x, y, z = q
    return (2.0 * (x * z + w * y), 2.0 * (y * z - w * x), w * w - x * x - y * y + z * z)


def ned_down_in_body(q: Quat) -> Vec3:
    """NED's down axis expressed in body FRD: the third row of R(q) (what a yaw rate about down is
    in body rates, per rad/s)."""
    w, x, y, z = q
    return (2.0 * (x * z - w * y), 2.0 * (y * z + w * x), w * w - x * x - y * y + z * z)


def heading_to_ned(v: Vec3, yaw_rad: float) -> Vec3:
    """A heading-frame vector (forward, right, down; level) in NED for heading `yaw_rad`."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (cy * v[0] - sy * v[1], sy * v[0] + cy * v[1], v[2])


def ned_to_heading(v: Vec3, yaw_rad: float) -> Vec3:
    """A NED vector in the heading frame (forward, right, down; level) of heading `yaw_rad`."""
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return (cy * v[0] + sy * v[1], -sy * v[0] + cy * v[1], v[2])
