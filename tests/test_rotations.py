"""Quaternions, body FRD <-> NED, Euler angles, yaw wrap (etasmc_sitl.rotations), checked by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from etasmc_sitl.rotations import (body_to_ned, body_z_in_ned, euler_from_quat, heading_to_ned, ned_down_in_body,
                                   ned_to_body, ned_to_heading, quat_conj, quat_from_euler, quat_from_matrix,
                                   quat_mul, quat_normalized, quat_to_matrix, wrap_pi, yaw_from_quat)

H = math.sqrt(0.5)


def test_wrap_pi():
    assert wrap_pi(math.pi) == pytest.approx(math.pi)
    assert wrap_pi(-math.pi) == pytest.approx(math.pi)
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(0.1 - 4 * math.pi) == pytest.approx(0.1)


def test_quaternions_of_quarter_turns():
    np.testing.assert_allclose(quat_from_euler(0.0, 0.0, math.pi / 2), (H, 0.0, 0.0, H), atol=1e-15)
    np.testing.assert_allclose(quat_from_euler(math.pi / 2, 0.0, 0.0), (H, H, 0.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(quat_from_euler(0.0, math.pi / 2, 0.0), (H, 0.0, H, 0.0), atol=1e-15)


def test_body_axes_in_ned_by_hand():
    # heading east: forward is east, right is south
    q = quat_from_euler(0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(body_to_ned(q, (1.0, 0.0, 0.0)), (0.0, 1.0, 0.0), atol=1e-15)
    np.testing.assert_allclose(body_to_ned(q, (0.0, 1.0, 0.0)), (-1.0, 0.0, 0.0), atol=1e-15)
    # nose 30 deg up: forward points north and up (up is -down)
    q = quat_from_euler(0.0, math.radians(30.0), 0.0)
    np.testing.assert_allclose(body_to_ned(q, (1.0, 0.0, 0.0)), (math.cos(math.pi / 6), 0.0, -0.5), atol=1e-15)
    # right wing 90 deg down: right is down
    q = quat_from_euler(math.pi / 2, 0.0, 0.0)
    np.testing.assert_allclose(body_to_ned(q, (0.0, 1.0, 0.0)), (0.0, 0.0, 1.0), atol=1e-15)
    # and back
    np.testing.assert_allclose(ned_to_body(q, (0.0, 0.0, 1.0)), (0.0, 1.0, 0.0), atol=1e-15)


def test_ned_velocity_seen_from_the_body_as_odometry_reports_it():
    # 1 m/s north seen from a level body at heading yaw: forward cos(yaw), right -sin(yaw)
    yaw = 0.4
    np.testing.assert_allclose(ned_to_body(quat_from_euler(0.0, 0.0, yaw), (1.0, 0.0, 0.0)),
                               (math.cos(yaw), -math.sin(yaw), 0.0), atol=1e-15)
    np.testing.assert_allclose(ned_to_heading((1.0, 0.0, 0.0), yaw), (math.cos(yaw), -math.sin(yaw), 0.0),
                               atol=1e-15)
    np.testing.assert_allclose(heading_to_ned((1.0, 0.0, -0.5), math.pi / 2), (0.0, 1.0, -0.5), atol=1e-15)


def test_matrix_rows_and_columns():
    q = quat_from_euler(0.1, -0.2, 2.5)
    r = np.array(quat_to_matrix(q))
    np.testing.assert_allclose(body_z_in_ned(q), r[:, 2], atol=1e-15)       # third column
    np.testing.assert_allclose(ned_down_in_body(q), r[2, :], atol=1e-15)    # third row
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-15)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_euler_angles_round_trip_and_yaw():
    r, p, y = 0.3, -0.6, -2.9
    q = quat_from_euler(r, p, y)
    np.testing.assert_allclose(euler_from_quat(q), (r, p, y), atol=1e-12)
    assert yaw_from_quat(q) == pytest.approx(y)
    # straight up: pitch clamps at pi/2 instead of failing on rounding
    assert euler_from_quat(quat_from_euler(0.0, math.pi / 2, 0.0))[1] == pytest.approx(math.pi / 2)


def test_normalized_and_nan_for_no_attitude():
    assert quat_normalized((2.0, 0.0, 0.0, 0.0)) == (1.0, 0.0, 0.0, 0.0)
    for bad in ((0.0, 0.0, 0.0, 0.0), (math.nan, 0.0, 0.0, 1.0), (math.inf, 0.0, 0.0, 0.0)):
        q = quat_normalized(bad)
        assert all(math.isnan(c) for c in q)
        assert all(math.isnan(c) for c in body_to_ned(q, (1.0, 0.0, 0.0)))


unit = st.floats(-1.0, 1.0)


@given(unit, unit, unit, unit, st.floats(-5, 5), st.floats(-5, 5), st.floats(-5, 5))
def test_products_matrices_and_inverses_agree(w, x, y, z, a, b, c):
    if w * w + x * x + y * y + z * z < 1e-3:
        return
    q = quat_normalized((w, x, y, z))
    p = quat_normalized((x, -z, w, y))
    v = (a, b, c)
    # R(q p) = R(q) R(p); the conjugate undoes; body -> NED -> body is the identity
    np.testing.assert_allclose(quat_to_matrix(quat_mul(q, p)), np.array(quat_to_matrix(q)) @ quat_to_matrix(p),
                               atol=1e-12)
    np.testing.assert_allclose(body_to_ned(quat_conj(q), v), ned_to_body(q, v), atol=1e-12)
    np.testing.assert_allclose(ned_to_body(q, body_to_ned(q, v)), v, atol=1e-12)
    back = quat_from_matrix(quat_to_matrix(q))          # q or -q (the same rotation), w >= 0
    assert back[0] >= 0.0
    assert min(np.abs(np.subtract(back, q)).max(), np.abs(np.add(back, q)).max()) < 1e-9
