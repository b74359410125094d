"""PX4's cascade as pure functions (etasmc_sitl.plant.inner_loop), against hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from etasmc_sitl.plant import PARAMS
from etasmc_sitl.plant.inner_loop import (GRAVITY_M_S2, RATE_INT_LIM, ZERO_MEMORY, attitude_control, attitude_gains,
                                          rate_control, rate_gains, velocity_control, velocity_gains, velocity_setpoint)
from etasmc_sitl.rotations import body_z_in_ned, quat_from_euler

P = {name: spec.default for name, spec in PARAMS.items()}
MASS_KG, T_MAX_N = 0.843, 12.75


def test_position_p_with_feed_forward_and_limits():
    # 1 m north and 0.5 m below the target: 0.95 x 1 north, climb 1.0 x 0.5 (up is -down)
    np.testing.assert_allclose(velocity_setpoint((1.0, 0.0), -1.5, (0.0, 0.0, 0.0), (0.0, 0.0, -1.0), P, 3.0),
                               (0.95, 0.0, -0.5))
    # feed-forward adds; no target on an axis: the feed-forward alone
    assert velocity_setpoint(None, None, (1.0, 2.0, 0.3), (5.0, 5.0, -1.0), P, 3.0) == (1.0, 2.0, 0.3)
    # 100 m off diagonally: the horizontal speed is MPC_XY_VEL_MAX (12) along the same direction
    sn, se, _ = velocity_setpoint((100.0, 100.0), 0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), P, 3.0)
    assert (sn, se) == pytest.approx((12.0 / math.sqrt(2), 12.0 / math.sqrt(2)))
    # vertical limits: the climb limit given, MPC_Z_VEL_MAX_DN (1.5) down
    assert velocity_setpoint(None, -50.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), P, 1.5)[2] == -1.5
    assert velocity_setpoint(None, 50.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), P, 1.5)[2] == P["MPC_Z_VEL_MAX_DN"]


def test_velocity_loop_at_rest_holds_the_weight_level_at_the_heading():
    g = velocity_gains(P, mass_kg=MASS_KG, max_thrust_per_motor_n=T_MAX_N, dt_s=0.01)
    thrust, q_sp, mem = velocity_control((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), ZERO_MEMORY, g, landed=False,
                                         yaw_sp_rad=0.7)
    assert thrust == pytest.approx(MASS_KG * GRAVITY_M_S2)
    np.testing.assert_allclose(q_sp, quat_from_euler(0.0, 0.0, 0.7), atol=1e-12)
    assert mem == ZERO_MEMORY


def test_velocity_loop_tilts_at_most_mpc_tiltmax_air_and_integrates():
    g = velocity_gains(P, mass_kg=MASS_KG, max_thrust_per_motor_n=T_MAX_N, dt_s=0.01)
    # 100 m/s wanted north: thrust leans forward (body z back toward -north) by exactly 45 deg
    thrust, q_sp, (integral, vdot, prev) = velocity_control((100.0, 0.0, 0.0), (0.0, 0.0, 0.0), ZERO_MEMORY, g,
                                                            landed=False, yaw_sp_rad=0.0)
    bz = body_z_in_ned(q_sp)
    assert math.degrees(math.atan2(-bz[0], bz[2])) == pytest.approx(P["MPC_TILTMAX_AIR"])
    # vertical acceleration zero: thrust carries the weight through the tilt
    assert thrust == pytest.approx(MASS_KG * GRAVITY_M_S2 / math.cos(math.radians(45.0)))
    # tracking anti-windup: the integrator sees the error less 2/P x (asked - achievable acceleration):
    # asked 3.0 x 100, achievable g (45 deg): 100 - (300 - 9.80665) x 2 / 3, times I x dt
    kp, ki = P["MPC_XY_VEL_P_ACC"], P["MPC_XY_VEL_I_ACC"]
    assert integral[0] == pytest.approx(ki * (100.0 - 2.0 / kp * (kp * 100.0 - GRAVITY_M_S2)) * 0.01)
    assert prev == (0.0, 0.0, 0.0)
    # on the ground the horizontal integrators are held at zero
    _, _, (integral, _, _) = velocity_control((100.0, 0.0, 0.0), (0.0, 0.0, 0.0), ZERO_MEMORY, g, landed=True,
                                              yaw_sp_rad=0.0)
    assert integral[:2] == (0.0, 0.0)


def test_velocity_loop_thrust_stays_between_its_limits():
    g = velocity_gains(P, mass_kg=MASS_KG, max_thrust_per_motor_n=T_MAX_N, dt_s=0.01)
    up, _, _ = velocity_control((0.0, 0.0, -100.0), (0.0, 0.0, 0.0), ZERO_MEMORY, g, landed=False, yaw_sp_rad=0.0)
    down, _, _ = velocity_control((0.0, 0.0, 100.0), (0.0, 0.0, 0.0), ZERO_MEMORY, g, landed=False, yaw_sp_rad=0.0)
    assert up == pytest.approx(P["MPC_THR_MAX"] * 4 * T_MAX_N)
    assert down == pytest.approx(P["MPC_THR_MIN"] * 4 * T_MAX_N)


def test_attitude_loop_zero_error_and_yaw_rate_feed_forward():
    g = attitude_gains(P)
    q = quat_from_euler(0.0, 0.0, 1.0)
    assert attitude_control(q, q, 0.0, g) == (0.0, 0.0, 0.0)
    # level: a yaw rate about down is a body z rate
    np.testing.assert_allclose(attitude_control(q, q, 0.5, g), (0.0, 0.0, 0.5), atol=1e-12)
    # a roll error of 0.05 rad: MC_ROLL_P x 0.05; huge errors stop at MC_ROLLRATE_MAX
    np.testing.assert_allclose(attitude_control(q, quat_from_euler(0.05, 0.0, 1.0), 0.0, g),
                               (P["MC_ROLL_P"] * 0.05, 0.0, 0.0), atol=1e-3)
    assert attitude_control(q, quat_from_euler(3.0, 0.0, 1.0), 0.0, g)[0] == pytest.approx(
        math.radians(P["MC_ROLLRATE_MAX"]))


def test_rate_loop_p_i_d_by_hand():
    g = rate_gains(P, 0.002)
    # from rest, 1 rad/s wanted in roll: P x 1; the integrator gains I x 1 x dt
    acc, (integral, dot, prev) = rate_control((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), ZERO_MEMORY, g, landed=False)
    assert acc == (P["MC_ROLLRATE_P"], 0.0, 0.0)
    assert integral == pytest.approx((P["MC_ROLLRATE_I"] * 0.002, 0.0, 0.0))
    # the measured rate jumps by 0.1: D acts on its low-passed derivative
    acc2, (_, dot2, prev2) = rate_control((1.0, 0.0, 0.0), (0.1, 0.0, 0.0), (integral, dot, prev), g, landed=False)
    d = g.dgyro_alpha * 0.1 / 0.002
    assert dot2[0] == pytest.approx(d) and prev2 == (0.1, 0.0, 0.0)
    assert acc2[0] == pytest.approx(P["MC_ROLLRATE_P"] * 0.9 + integral[0] - P["MC_ROLLRATE_D"] * d)
    # integrators clamp, and are off on the ground
    mem = ((100.0, -100.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    _, (integral, _, _) = rate_control((1.0, -1.0, 0.0), (0.0, 0.0, 0.0), mem, g, landed=False)
    assert integral[:2] == (RATE_INT_LIM, -RATE_INT_LIM)
    _, (integral, _, _) = rate_control((1.0, -1.0, 0.0), (0.0, 0.0, 0.0), mem, g, landed=True)
    assert integral == (0.0, 0.0, 0.0)
