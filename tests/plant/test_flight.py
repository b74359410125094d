"""The real JSBSim model flown by the inner loop: the issue's acceptance figures.

Each flight builds its own vehicle and takes well under a second of wall time."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.plant import AIRCRAFT, PARAMS, Guidance, Setpoint, Vehicle, make_vehicle
from etasmc_sitl.plant.checks import fly_hover, fly_velocity_step


@pytest.mark.parametrize("aircraft", AIRCRAFT)
def test_spins_up_and_hovers_at_1m_within_5cm_for_10s(aircraft):
    r = fly_hover(aircraft, alt_m=1.0, settle_s=5.0, window_s=10.0)
    assert r.guidance is Guidance.HOLD
    assert r.alt_err_max_m <= 0.05
    assert r.xy_err_max_m <= 0.05


@pytest.mark.parametrize(("aircraft", "axis"), [("qav250", 0), ("qav250", 1), ("qav250", 2), ("F450", 0)])
def test_velocity_step_2m_s(aircraft, axis):
    r = fly_velocity_step(aircraft, axis=axis, speed_m_s=2.0)
    assert r.rise_s <= 1.0
    assert r.overshoot_frac <= 0.10
    assert r.steady_err_m_s < 0.05
    assert r.off_axis_dev_m < 0.10          # altitude for north/east, horizontal drift for the climb


def test_is_a_vehicle_and_starts_on_the_ground_at_its_spawn_point():
    v = make_vehicle("qav250", spawn_ned_m=(4.0, -2.0, 0.0), yaw_rad=1.0)
    assert isinstance(v, Vehicle)
    s = v.state()
    np.testing.assert_allclose(s.pos_ned_m, (4.0, -2.0, 0.0), atol=1e-6)
    assert s.yaw_rad == pytest.approx(1.0)
    assert (s.armed, s.landed, s.guidance) == (False, True, Guidance.IDLE)
    v.advance(1.0)
    assert v.time_s == pytest.approx(1.0)
    np.testing.assert_allclose(v.state().pos_ned_m, (4.0, -2.0, 0.0), atol=2e-3)   # resting on its springs


def test_clock_counts_whole_steps_and_carries_the_rest():
    v = make_vehicle("qav250")
    for _ in range(3):
        v.advance(0.0031)          # 1.55 steps each at 500 Hz
    assert v.time_s == pytest.approx(0.010)   # 4.65 -> 5 steps, the remainder carried


def test_takeoff_to_half_a_metre_then_land():
    v = make_vehicle("qav250")
    v.arm()
    assert v.state().guidance is Guidance.GROUND
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=0.5)
    v.advance(4.0)
    s = v.state()
    assert s.guidance is Guidance.HOLD and not s.landed
    assert -s.pos_ned_m[2] == pytest.approx(0.5, abs=0.03)
    with pytest.raises(PlantError, match="not on the ground"):
        v.arm()
    v.set_guidance(Guidance.LAND)
    v.advance(0.5)
    assert v.state().vel_ned_m_s[2] == pytest.approx(PARAMS["MPC_LAND_SPEED"].default, abs=0.1)
    v.advance(3.0)
    s = v.state()
    assert s.guidance is Guidance.GROUND and s.landed and s.armed
    assert abs(s.pos_ned_m[2]) < 0.01
    v.disarm()
    assert v.state().guidance is Guidance.IDLE


def test_takeoff_uses_mis_takeoff_alt_when_none_given():
    v = make_vehicle("qav250", params={"MIS_TAKEOFF_ALT": 0.8})
    v.arm()
    v.set_guidance(Guidance.TAKEOFF)
    v.advance(5.0)
    assert -v.state().pos_ned_m[2] == pytest.approx(0.8, abs=0.03)


def test_yaw_is_wrapped_crosses_pi_the_short_way_and_holds():
    v = make_vehicle("qav250", yaw_rad=3.0)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(4.0)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(pos_ned_m=(0.0, 0.0, -1.0), yaw_rad=-3.0))
    yaws, rates = [], []
    for _ in range(300):
        v.advance(0.01)
        s = v.state()
        yaws.append(s.yaw_rad)
        rates.append(s.rates_frd_rad_s[2])
    assert all(-math.pi < y <= math.pi for y in yaws)
    assert min(rates) > -0.05                    # turned positive (through pi), never the long way
    assert v.state().yaw_rad == pytest.approx(-3.0, abs=0.01)
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0)))   # no yaw field: keep the heading
    v.advance(3.0)
    assert v.state().yaw_rad == pytest.approx(-3.0, abs=0.01)


def test_yaw_rate_setpoint_turns_at_that_rate():
    v = make_vehicle("qav250")
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(4.0)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rate_rad_s=0.5))
    v.advance(2.0)
    y0 = v.state().yaw_rad
    v.advance(1.0)
    assert v.state().rates_frd_rad_s[2] == pytest.approx(0.5, abs=0.02)
    assert v.state().yaw_rad - y0 == pytest.approx(0.5, abs=0.03)


def test_nan_setpoint_holds_position_and_warns(caplog):
    v = make_vehicle("qav250")
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(4.0)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(1.0, 0.0, 0.0)))
    v.advance(1.0)
    here = v.state().pos_ned_m
    with caplog.at_level(logging.WARNING, logger="etasmc_sitl.plant.guidance"):
        v.set_setpoint(Setpoint(vel_ned_m_s=(math.nan, 0.0, 0.0)))
    assert any("NaN" in r.getMessage() and "holding" in r.getMessage() for r in caplog.records)
    v.advance(4.0)
    s = v.state()
    assert s.guidance is Guidance.OFFBOARD
    assert math.dist(s.pos_ned_m, here) < 0.5                     # braked and came back
    v.advance(4.0)
    assert math.dist(v.state().pos_ned_m, here) < 0.05
    assert all(math.isfinite(x) for x in v.state().pos_ned_m)
    v.set_setpoint(Setpoint(pos_ned_m=(here[0], here[1], math.inf), yaw_rad=0.0))   # inf too
    v.set_setpoint(Setpoint(vel_ned_m_s=(1.0, 2.0)))                                # and malformed
    v.set_setpoint(Setpoint(vel_ned_m_s=1.0))
    v.advance(0.1)
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 1.0, 0.0)))        # a good one resumes
    v.advance(4.0)
    assert v.state().vel_ned_m_s[1] == pytest.approx(1.0, abs=0.05)


def test_bad_input_is_a_clear_error():
    with pytest.raises(ConfigError, match=r"unknown aircraft 'iris'; accepted: qav250, F450"):
        make_vehicle("iris")
    with pytest.raises(ConfigError, match=r"physics rate 200 Hz is below the rate loop \(IMU_GYRO_RATEMAX\) rate 500"):
        make_vehicle("qav250", physics_rate_hz=200)
    with pytest.raises(ConfigError, match=r"physics rate 500 Hz is below the attitude loop"):
        make_vehicle("qav250", params={"IMU_INTEG_RATE": 1000})
    with pytest.raises(ConfigError, match="physics_rate_hz"):
        make_vehicle("qav250", physics_rate_hz=float("nan"))
    with pytest.raises(ConfigError, match="unknown parameter 'MPC_FOO'"):
        make_vehicle("qav250", params={"MPC_FOO": 1.0})
    with pytest.raises(ConfigError, match="wind .*accepted a WindField"):
        make_vehicle("qav250", wind="aircraft/wind/fan.toml")
    with pytest.raises(ConfigError, match="spawn_ned_m"):
        make_vehicle("qav250", spawn_ned_m=(0.0, math.nan, 0.0))
    v = make_vehicle("qav250")
    with pytest.raises(PlantError, match="disarmed"):
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.arm()
    with pytest.raises(ConfigError, match="takeoff_alt_m"):
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=-1.0)
    with pytest.raises(PlantError, match="duration_s"):
        v.advance(-1.0)
    with pytest.raises(ConfigError, match="MC_ROLL_P"):
        v.set_param("MC_ROLL_P", 1e6)
    with pytest.raises(ConfigError, match="below the rate loop"):
        v.set_param("IMU_GYRO_RATEMAX", 1000)
    assert v.params["IMU_GYRO_RATEMAX"] == 500.0        # unchanged after the refusal


def test_set_param_takes_effect():
    v = make_vehicle("qav250")
    v.set_param("MPC_XY_VEL_MAX", 1.0)
    assert v.params["MPC_XY_VEL_MAX"] == 1.0
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(4.0)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(3.0, 0.0, 0.0)))
    v.advance(3.0)
    assert v.state().vel_ned_m_s[0] == pytest.approx(1.0, abs=0.05)


def test_physics_at_1khz_hovers_too():
    r = fly_hover("qav250", settle_s=5.0, window_s=3.0, physics_rate_hz=1000.0)
    assert r.alt_err_max_m <= 0.05


def test_closed_vehicle_refuses_politely():
    v = make_vehicle("qav250")
    v.close()
    with pytest.raises(PlantError, match="closed"):
        v.advance(0.1)
    with pytest.raises(PlantError, match="closed"):
        v.state()


def test_f450_takes_off_and_lands_through_the_same_code():
    v = make_vehicle("F450")
    np.testing.assert_allclose(v.state().pos_ned_m, (0.0, 0.0, 0.0), atol=1e-6)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=0.5)
    v.advance(4.0)
    assert v.state().guidance is Guidance.HOLD
    assert -v.state().pos_ned_m[2] == pytest.approx(0.5, abs=0.03)
    v.set_guidance(Guidance.LAND)
    v.advance(3.0)
    s = v.state()
    assert s.guidance is Guidance.GROUND and s.landed


def test_small_advance_chunks_fly_the_same_as_large_ones():
    # the shim advances a few milliseconds at a time; the loops must not care
    def fly(chunk_s):
        v = make_vehicle("qav250")
        v.arm()
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
        for _ in range(round(3.0 / chunk_s)):
            v.advance(chunk_s)
        return v.state()
    a, b = fly(0.004), fly(0.5)
    assert a.time_s == pytest.approx(b.time_s)
    np.testing.assert_allclose(a.pos_ned_m, b.pos_ned_m, atol=1e-9)


def test_descending_onto_the_ground_in_offboard_is_detected_as_landed():
    v = make_vehicle("qav250")
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=0.5)
    v.advance(4.0)
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.5)))
    v.advance(4.0)
    s = v.state()
    assert s.landed and s.guidance is Guidance.OFFBOARD
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, -0.5)))     # and takes off again
    v.advance(2.0)
    assert not v.state().landed


def test_step_response_does_not_depend_on_the_physics_rate():
    # cross-check: halving the physics step must not change the closed loop (loops keep their rates)
    a = fly_velocity_step("qav250", axis=0, physics_rate_hz=500.0)
    b = fly_velocity_step("qav250", axis=0, physics_rate_hz=1000.0)
    assert a.rise_s == pytest.approx(b.rise_s, abs=0.02)
    assert a.overshoot_frac == pytest.approx(b.overshoot_frac, abs=0.01)


@pytest.mark.parametrize(("aircraft", "mass_kg"), [("qav250", 0.843), ("F450", 1.4)])
def test_hover_thrust_equals_weight(aircraft, mass_kg):
    v = make_vehicle(aircraft)
    assert v.mass_kg == pytest.approx(mass_kg, rel=1e-6)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(8.0)
    assert v.thrust_total_n() == pytest.approx(mass_kg * 9.80665, rel=0.01)
    # the collective as a fraction of the four rotors' maximum (QAV250: thrust/weight 6.2, hover at 16 %)
    assert v.state().thrust_fraction == pytest.approx(mass_kg * 9.80665 / (4 * v.frame.max_thrust_n), rel=0.01)
