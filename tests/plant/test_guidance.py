"""One guidance for both vehicles: the flight task by hand, then the JSBSim vehicle and the kinematic
stand-in answering every command the same way (the behaviour documented in plant/guidance.py)."""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError, PlantError
from etasmc_sitl.plant import PARAMS, Guidance, Setpoint, make_vehicle
from etasmc_sitl.plant.guidance import TAKEOFF_DONE_M, FlightTask, checked_guidance
from etasmc_sitl.plant.kinematic import KinematicVehicle

DEFAULTS = {name: spec.default for name, spec in PARAMS.items()}


def task(**params: float) -> FlightTask:
    t = FlightTask(ground_down_m=0.0, yaw_rad=0.5, params={**DEFAULTS, **params})
    t.arm(landed=True, time_s=0.0)
    return t


# ------------------------------------------------------------------ the flight task by hand
def test_targets_of_each_mode():
    t = task()
    assert t.guidance is Guidance.GROUND
    t.request(Guidance.TAKEOFF, armed=True, landed=True, pos_ned_m=(1.0, 2.0, 0.0), time_s=0.0, takeoff_alt_m=1.5)
    assert t.targets(0.01) == ((1.0, 2.0), -1.5, (0.0, 0.0, 0.0))
    assert t.climb_limit_m_s() == DEFAULTS["MPC_TKO_SPEED"]
    t.request(Guidance.HOLD, armed=True, landed=False, pos_ned_m=(3.0, 4.0, -1.0), time_s=0.0)
    assert t.targets(0.01) == ((3.0, 4.0), -1.0, (0.0, 0.0, 0.0))
    assert t.climb_limit_m_s() == DEFAULTS["MPC_Z_VEL_MAX_UP"]
    t.request(Guidance.LAND, armed=True, landed=False, pos_ned_m=(5.0, 6.0, -1.0), time_s=0.0)
    assert t.targets(0.01) == ((5.0, 6.0), None, (0.0, 0.0, DEFAULTS["MPC_LAND_SPEED"]))
    t.request(Guidance.OFFBOARD, armed=True, landed=False, pos_ned_m=(7.0, 8.0, -2.0), time_s=0.0)
    assert t.targets(0.01) == ((7.0, 8.0), -2.0, (0.0, 0.0, 0.0))          # no setpoint yet: hold
    t.set_setpoint(Setpoint(vel_ned_m_s=(1.0, 0.0, -0.5), yaw_rad=4.0), (7.0, 8.0, -2.0))
    assert t.targets(0.01) == (None, None, (1.0, 0.0, -0.5))
    assert t.yaw_sp_rad == pytest.approx(4.0 - 2 * math.pi)                  # wrapped
    t.set_setpoint(Setpoint(pos_ned_m=(1.0, 1.0, -3.0), vel_ned_m_s=(0.2, 0.0, 0.0)), (7.0, 8.0, -2.0))
    assert t.targets(0.01) == ((1.0, 1.0), -3.0, (0.2, 0.0, 0.0))


def test_yaw_rate_setpoint_advances_the_heading_setpoint():
    t = task()
    t.request(Guidance.OFFBOARD, armed=True, landed=True, pos_ned_m=(0.0, 0.0, 0.0), time_s=0.0)
    t.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 0.0, 0.0), yaw_rate_rad_s=2.0), (0.0, 0.0, 0.0))
    for _ in range(100):
        t.targets(0.01)
    assert t.yaw_sp_rad == pytest.approx(0.5 + 2.0 - 2 * math.pi + 2 * math.pi, abs=1e-9)
    assert t.yaw_rate_ff_rad_s == 2.0
    t.request(Guidance.HOLD, armed=True, landed=False, pos_ned_m=(0.0, 0.0, -1.0), time_s=0.0)
    assert t.yaw_rate_ff_rad_s == 0.0                                        # a new mode drops it


def test_takeoff_completes_within_its_tolerance_then_holds_the_height():
    t = task()
    t.request(Guidance.TAKEOFF, armed=True, landed=True, pos_ned_m=(0.0, 0.0, 0.0), time_s=0.0, takeoff_alt_m=2.0)
    assert not t.check_takeoff(-2.0 + TAKEOFF_DONE_M + 1e-6, 1.0) and t.guidance is Guidance.TAKEOFF
    assert t.check_takeoff(-2.0 + TAKEOFF_DONE_M - 1e-6, 1.0) and t.guidance is Guidance.HOLD
    assert t.targets(0.01)[1] == -2.0                                       # the height, not where it was


def test_takeoff_height_defaults_to_mis_takeoff_alt_and_must_be_positive():
    t = task(MIS_TAKEOFF_ALT=3.5)
    t.request(Guidance.TAKEOFF, armed=True, landed=True, pos_ned_m=(0.0, 0.0, 0.0), time_s=0.0)
    assert t.targets(0.01)[1] == -3.5
    for bad in (0.0, -1.0, math.nan, math.inf, "1"):
        with pytest.raises(ConfigError, match="takeoff_alt_m"):
            t.request(Guidance.TAKEOFF, armed=True, landed=True, pos_ned_m=(0.0, 0.0, 0.0), time_s=0.0,
                      takeoff_alt_m=bad)
    with pytest.raises(ConfigError, match=r"takeoff_alt_m None \(MIS_TAKEOFF_ALT 0 m when None\)"):
        task(MIS_TAKEOFF_ALT=0.0).request(Guidance.TAKEOFF, armed=True, landed=True, pos_ned_m=(0.0, 0.0, 0.0),
                                          time_s=0.0)


def test_land_touchdown_gives_ground_and_only_in_land():
    t = task()
    assert not t.touched_down() and t.guidance is Guidance.GROUND
    t.request(Guidance.LAND, armed=True, landed=False, pos_ned_m=(0.0, 0.0, -1.0), time_s=0.0)
    assert t.touched_down() and t.guidance is Guidance.GROUND


def test_a_bad_setpoint_holds_where_the_vehicle_is_and_warns_once_per_run(caplog):
    t = task()
    t.request(Guidance.OFFBOARD, armed=True, landed=False, pos_ned_m=(0.0, 0.0, -1.0), time_s=0.0)
    t.set_setpoint(Setpoint(vel_ned_m_s=(1.0, 0.0, 0.0)), (0.0, 0.0, -1.0))
    with caplog.at_level(logging.WARNING, logger="etasmc_sitl.plant.guidance"):
        for bad in (Setpoint(vel_ned_m_s=(math.nan, 0.0, 0.0)), Setpoint(pos_ned_m=(0.0, 0.0)),
                    Setpoint(yaw_rad=math.inf), Setpoint(vel_ned_m_s=1.0)):
            t.set_setpoint(bad, (2.0, 3.0, -1.5))
    assert len([r for r in caplog.records if "holding position" in r.getMessage()]) == 1
    assert t.targets(0.01) == ((2.0, 3.0), -1.5, (0.0, 0.0, 0.0))
    t.set_setpoint(Setpoint(vel_ned_m_s=(0.0, 1.0, 0.0)), (2.0, 3.0, -1.5))      # a good one resumes
    assert t.targets(0.01) == (None, None, (0.0, 1.0, 0.0))


def test_checked_guidance():
    assert checked_guidance(Guidance.HOLD) is Guidance.HOLD
    with pytest.raises(ConfigError, match=r"guidance 'hold': accepted \['IDLE'"):
        checked_guidance("hold")


# ------------------------------------------------------------------ both vehicles, the same answers
VEHICLES = {
    "jsbsim": lambda **kw: make_vehicle("qav250", **kw),
    "kinematic": lambda **kw: KinematicVehicle(**kw),
}


@pytest.fixture(params=sorted(VEHICLES))
def make(request):
    return VEHICLES[request.param]


@pytest.mark.parametrize("guidance", [g for g in Guidance if g is not Guidance.IDLE])
def test_disarmed_vehicle_refuses_every_guidance_but_idle(make, guidance):
    v = make()
    with pytest.raises(PlantError, match=f"guidance {guidance.name} refused: the vehicle is disarmed"):
        v.set_guidance(guidance, takeoff_alt_m=1.0)
    s = v.state()
    assert (s.armed, s.guidance) == (False, Guidance.IDLE)
    v.set_guidance(Guidance.IDLE)                           # IDLE is a disarm: nothing to refuse
    assert v.state().guidance is Guidance.IDLE


def test_idle_disarms_and_takeoff_without_height_uses_mis_takeoff_alt(make):
    v = make(params={"MIS_TAKEOFF_ALT": 0.8})
    v.arm()
    assert v.state().guidance is Guidance.GROUND
    v.set_guidance(Guidance.TAKEOFF)
    v.advance(5.0)
    s = v.state()
    assert s.guidance is Guidance.HOLD and -s.pos_ned_m[2] == pytest.approx(0.8, abs=0.03)
    with pytest.raises(PlantError, match="not on the ground"):
        v.arm()
    with pytest.raises(PlantError, match="guidance GROUND refused: the vehicle is in the air"):
        v.set_guidance(Guidance.GROUND)
    v.set_guidance(Guidance.IDLE)
    s = v.state()
    assert (s.armed, s.guidance) == (False, Guidance.IDLE)


def test_bad_takeoff_heights_and_guidance_values_are_config_errors(make):
    v = make()
    v.arm()
    for bad in (-1.0, 0.0, math.nan):
        with pytest.raises(ConfigError, match="takeoff_alt_m"):
            v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=bad)
    with pytest.raises(ConfigError, match="guidance 'takeoff'"):
        v.set_guidance("takeoff")
    assert v.state().guidance is Guidance.GROUND


def test_takeoff_hold_land_and_a_bad_setpoint_the_same_way(make):
    v = make(spawn_ned_m=(1.0, -2.0, 0.0))
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    v.advance(5.0)
    assert v.state().guidance is Guidance.HOLD
    v.set_guidance(Guidance.OFFBOARD)
    v.set_setpoint(Setpoint(vel_ned_m_s=(0.5, 0.0, 0.0)))
    v.advance(2.0)
    assert v.state().vel_ned_m_s[0] == pytest.approx(0.5, abs=0.05)
    v.set_setpoint(Setpoint(vel_ned_m_s=(math.nan, 0.0, 0.0)))
    here = v.state().pos_ned_m
    v.advance(4.0)
    np.testing.assert_allclose(v.state().pos_ned_m, here, atol=0.2)        # braked and held
    v.set_guidance(Guidance.LAND)
    v.advance(4.0)
    s = v.state()
    assert s.landed and s.armed and s.guidance is Guidance.GROUND
