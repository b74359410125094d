"""Pure pieces of the inner loop, against hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from etasmc_sitl.plant.airframes import YAW_SIGNS, airframe
from etasmc_sitl.plant.control import ThrustCurve, attitude_error_rates, bodyz_to_attitude, mix, mixer_matrix
from etasmc_sitl.rotations import body_z_in_ned, quat_from_euler

A = 0.0884
XY = ((A, A), (-A, -A), (A, -A), (-A, A))   # FR, AL, FL, AR (body FRD)
K = 0.0101


def test_mixer_hover_splits_evenly():
    b = mixer_matrix(XY, YAW_SIGNS, K)
    np.testing.assert_allclose(mix(b, 8.0, 0.0, 0.0, 0.0, 12.75), [2.0, 2.0, 2.0, 2.0])


def test_mixer_torques_by_hand():
    b = mixer_matrix(XY, YAW_SIGNS, K)
    # roll +0.01 N m (right wing down): the left motors (FL, AL, at y = -a) push more:
    # each motor changes by 0.01 / (4 a) = 0.02828 N
    d = 0.01 / (4 * A)
    np.testing.assert_allclose(mix(b, 8.0, 0.01, 0.0, 0.0, 12.75), [2 - d, 2 + d, 2 + d, 2 - d])
    # pitch +0.01 N m (nose up): the front motors push more
    np.testing.assert_allclose(mix(b, 8.0, 0.0, 0.01, 0.0, 12.75), [2 + d, 2 - d, 2 + d, 2 - d])
    # yaw +0.004 N m: motors 0 and 1 up by 0.004 / (4 k) = 0.099 N
    y = 0.004 / (4 * K)
    np.testing.assert_allclose(mix(b, 8.0, 0.0, 0.0, 0.004, 12.75), [2 + y, 2 + y, 2 - y, 2 - y])


@given(st.floats(0, 51), st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1))
def test_mixer_stays_in_range(t, tx, ty, tz):
    b = mixer_matrix(XY, YAW_SIGNS, K)
    out = mix(b, t, tx, ty, tz, 12.75)
    assert all(0.0 <= x <= 12.75 for x in out)


def test_mixer_keeps_roll_when_saturated_and_drops_yaw_first():
    b = mixer_matrix(XY, YAW_SIGNS, K)
    out = mix(b, 50.0, 0.2, 0.0, 0.05, 12.75)
    roll = -sum(y * t for (_, y), t in zip(XY, out))
    assert roll == pytest.approx(0.2, rel=1e-9)


def test_thrust_curve_inverse_is_exact_on_the_qav250_table():
    f = airframe("qav250")
    c = ThrustCurve(f.thrust_table_u, f.thrust_table_n)
    assert c.thrust(0.35) == pytest.approx(1.549 + 0.5 * (2.499 - 1.549))
    for u in (0.0, 0.05, 0.36, 0.5, 0.93, 1.0):
        assert c.command(c.thrust(u)) == pytest.approx(u)
    assert c.command(-1.0) == 0.0 and c.command(99.0) == 1.0
    # hover: 0.843 kg x 9.80665 / 4 = 2.0668 N per motor at u = 0.3544
    assert c.command(0.843 * 9.80665 / 4) == pytest.approx(0.3 + (2.0668 - 1.549) / (2.499 - 1.549) * 0.1, abs=1e-4)


def test_bodyz_to_attitude_level_with_yaw():
    q = bodyz_to_attitude((0.0, 0.0, 1.0), 0.7)
    np.testing.assert_allclose(q, quat_from_euler(0.0, 0.0, 0.7), atol=1e-12)


def test_bodyz_to_attitude_pitch_forward():
    # accelerate north: body z leans back toward -north... thrust (-z) forward: bz = (-sin 0.2, 0, cos 0.2)
    q = bodyz_to_attitude((-math.sin(0.2), 0.0, math.cos(0.2)), 0.0)
    np.testing.assert_allclose(q, quat_from_euler(0.0, -0.2, 0.0), atol=1e-12)
    np.testing.assert_allclose(body_z_in_ned(q), (-math.sin(0.2), 0.0, math.cos(0.2)), atol=1e-12)


def test_attitude_error_small_roll_is_gain_times_angle():
    q = quat_from_euler(0.0, 0.0, 0.3)
    qd = quat_from_euler(0.05, 0.0, 0.3)
    r = attitude_error_rates(q, qd, (8.0, 8.0, 3.0), 1.0)
    np.testing.assert_allclose(r, (8.0 * 0.05, 0.0, 0.0), atol=1e-3)


def test_attitude_error_yaw_takes_the_short_way_across_pi():
    q = quat_from_euler(0.0, 0.0, 3.0)
    qd = quat_from_euler(0.0, 0.0, -3.0)   # 2 pi - 6 = 0.283 rad further on, the short way is +yaw
    r = attitude_error_rates(q, qd, (8.0, 8.0, 3.0), 1.0)
    # the quaternion error is 2 sin(angle / 2) about the axis
    assert r[2] == pytest.approx(3.0 * 2 * math.sin((2 * math.pi - 6.0) / 2), rel=1e-9)
    assert abs(r[0]) < 1e-12 and abs(r[1]) < 1e-12
