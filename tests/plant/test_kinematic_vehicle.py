"""The kinematic stand-in vehicle the shim's tests drive: it honours the Vehicle seam."""

from __future__ import annotations

import math

import numpy as np
import pytest

from etasmc_sitl.errors import PlantError
from etasmc_sitl.plant.interface import Guidance, Setpoint, Vehicle
from etasmc_sitl.plant.kinematic import KinematicVehicle


def test_is_a_vehicle_and_starts_disarmed_on_the_ground():
    v = KinematicVehicle(spawn_ned_m=(1.0, 2.0, -3.0), yaw_rad=4.0)
    assert isinstance(v, Vehicle)
    s = v.state()
    assert s.pos_ned_m == (1.0, 2.0, -3.0) and s.landed and not s.armed and s.guidance is Guidance.IDLE
    assert -math.pi < s.yaw_rad <= math.pi and s.yaw_rad == pytest.approx(4.0 - 2 * math.pi)


def test_first_order_velocity_response_has_time_constant_tau():
    tau = 0.25
    v = KinematicVehicle(vel_tau_s=tau, physics_rate_hz=1000.0)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=2.0)
    v.advance(5.0)
    v.set_setpoint(Setpoint(vel_ned_m_s=(2.0, 0.0, 0.0)))
    v.set_guidance(Guidance.OFFBOARD)
    v.advance(tau)
    assert v.state().vel_ned_m_s[0] == pytest.approx(2.0 * (1 - math.exp(-1.0)), rel=1e-3)
    v.advance(10 * tau)
    assert v.state().vel_ned_m_s[0] == pytest.approx(2.0, rel=1e-3)


def test_takeoff_hold_land_cycle_on_its_own_clock():
    v = KinematicVehicle()
    with pytest.raises(PlantError):
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=-1.0)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=0.5)
    v.advance(5.0)
    s = v.state()
    assert s.guidance is Guidance.HOLD and not s.landed and s.pos_ned_m[2] == pytest.approx(-0.5, abs=0.03)
    assert v.time_s == pytest.approx(5.0)
    with pytest.raises(PlantError, match="not on the ground"):
        v.arm()
    v.set_guidance(Guidance.LAND)
    v.advance(3.0)
    s = v.state()
    assert s.landed and s.guidance is Guidance.GROUND and s.pos_ned_m[2] == 0.0


def test_nan_setpoint_holds_position_instead_of_raising():
    v = KinematicVehicle()
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(4.0)
    v.set_guidance(Guidance.OFFBOARD)
    here = v.state().pos_ned_m
    v.set_setpoint(Setpoint(vel_ned_m_s=(math.nan, 0.0, 0.0)))
    v.advance(2.0)
    np.testing.assert_allclose(v.state().pos_ned_m, here, atol=0.05)


def test_advance_keeps_whole_physics_steps():
    v = KinematicVehicle(physics_rate_hz=100.0)
    for _ in range(7):
        v.advance(0.0015)
    assert v.time_s == pytest.approx(0.01)


def test_parameters_are_the_plants_own_definitions_plus_positive_speeds():
    from etasmc_sitl.errors import ConfigError
    from etasmc_sitl.plant import PARAMS

    v = KinematicVehicle()
    assert v.params == {name: PARAMS[name].default for name in v.params}
    assert "MIS_TAKEOFF_ALT" in v.params and v.params["MPC_XY_VEL_MAX"] == 12.0
    with pytest.raises(ConfigError, match=r"MPC_XY_VEL_MAX: value 30\.0 out of range; accepted: .*\[0, 20\] m/s"):
        KinematicVehicle(params={"MPC_XY_VEL_MAX": 30.0})           # PX4's documented range, as for JSBSim
    with pytest.raises(ConfigError, match=r"MPC_XY_VEL_MAX: value 0\.0 refused by the kinematic vehicle"):
        v.set_param("MPC_XY_VEL_MAX", 0.0)
    with pytest.raises(ConfigError, match=r"unknown parameter 'MC_ROLL_P'; accepted: MIS_TAKEOFF_ALT"):
        v.set_param("MC_ROLL_P", 1.0)
    v.set_param("MIS_TAKEOFF_ALT", 0.0)                            # PX4's range starts at 0
    assert v.params["MPC_XY_VEL_MAX"] == 12.0 and v.params["MIS_TAKEOFF_ALT"] == 0.0


def test_reports_px4s_hover_thrust_in_the_air_only():
    v = KinematicVehicle()
    assert v.state().thrust_fraction == 0.0
    v.arm()
    assert v.state().thrust_fraction == 0.0
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(3.0)
    assert v.state().thrust_fraction == 0.5
