"""Wind against the real model: steady wind, the fan, turbulence."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.plant import Guidance, make_vehicle
from etasmc_sitl.plant.checks import fly_fan_probe, fly_wind_hold
from etasmc_sitl.plant.wind import GustTable, WindField, load_wind

WIND_DIR = Path(__file__).resolve().parents[2] / "aircraft" / "wind"
STEADY = load_wind(WIND_DIR / "steady_3ms.toml")


@pytest.fixture(scope="module")
def steady_qav250():
    return fly_wind_hold("qav250", wind=STEADY, duration_s=10.0)


def test_steady_wind_drifts_downwind_then_stops(steady_qav250):
    r = steady_qav250
    # the velocity loop alone (zero velocity setpoint) lets the vehicle drift downwind (north)
    # until the integrator carries the drag: a transient, then it stands still
    assert 0.2 < r.drift_max_m < 1.5
    assert r.speed_end_m_s < 0.02


def test_steady_wind_drag_matches_the_model_coefficient(steady_qav250):
    r = steady_qav250
    # k = c m g = 0.0306 x 0.843 x 9.81 = 0.253 N/(m/s) at hover; with the thrust slightly above
    # the weight (tilted, plus the body drag's share) it reads 0.251 here
    assert r.rotor_k_n_per_m_s == pytest.approx(0.0306 * 0.843 * 9.80665, rel=0.02)
    # drag along the wind = k x 3 m/s x cos(tilt) + body drag 0.5 x 1.225 x 9 x 0.0075 = 0.0413 N
    assert r.force_along_n == pytest.approx(r.expected_force_n, rel=0.02)
    assert r.force_along_n == pytest.approx(0.253 * 3.0 + 0.0413, rel=0.03)


def test_steady_wind_holds_a_steady_tilt_into_the_wind(steady_qav250):
    r = steady_qav250
    # tan(tilt) = drag / weight = 0.79 / 8.27: 5.5 degrees, leaning south (into a wind going north)
    assert r.tilt_into_wind_rad == pytest.approx(r.expected_tilt_rad, abs=0.01)
    assert math.degrees(r.tilt_into_wind_rad) == pytest.approx(5.4, abs=0.3)


def test_f450_feels_the_wind_through_its_rotor_drag_too():
    r = fly_wind_hold("F450", wind=STEADY, duration_s=6.0)
    # k = 0.0306 x 1.4 x 9.81 = 0.42 N/(m/s): 1.26 N of rotor drag plus 0.09 N of body drag
    assert r.force_along_n == pytest.approx(r.expected_force_n, rel=0.02)
    assert r.force_along_n > 1.2
    assert r.drift_max_m > 0.2


def test_fan_at_the_probe():
    fan = load_wind(WIND_DIR / "fan.toml")
    r = fly_fan_probe("qav250", fan=fan)
    assert r.hold_pos_err_m < 0.05
    # the wind JSBSim applied is the table at the vehicle...
    np.testing.assert_allclose(r.wind_vehicle_m_s, r.wind_table_m_s, atol=1e-3)
    # ...which near the probe is the table's 4.5 m/s row (2 m downstream on the axis), toward NED -north
    assert r.wind_vehicle_m_s[0] == pytest.approx(-4.5, abs=0.1)
    # pushed measurably: about k x 4.5 = 1.13 N plus body drag, and tens of centimetres of drift
    assert r.lateral_force_n == pytest.approx(0.253 * 4.5 + 0.5 * 1.225 * 4.5**2 * 0.0075, rel=0.1)
    assert r.drift_max_m > 0.2


def test_gust_table_reaches_the_vehicle():
    gust = WindField(gusts=GustTable((0.0, 1.0, 1.5), ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 2.0, 0.0))))
    v = make_vehicle("qav250", wind=gust)
    v.advance(1.25)
    assert v.state().wind_ned_m_s[1] == pytest.approx(1.0, abs=0.01)
    v.advance(1.0)
    assert v.state().wind_ned_m_s[1] == pytest.approx(2.0, abs=1e-9)


def _turbulent_winds(seed: int) -> list[tuple[float, float, float]]:
    v = make_vehicle("qav250", wind=load_wind(WIND_DIR / "turbulence.toml"), seed=seed)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    out = []
    for _ in range(40):
        v.advance(0.05)
        out.append(v.state().wind_ned_m_s)
    return out


def test_turbulence_is_nonzero_seeded_and_reproducible():
    a, b, c = _turbulent_winds(7), _turbulent_winds(7), _turbulent_winds(8)
    gust = np.array(a) - np.array([2.0, 0.0, 0.0])          # minus the steady 2 m/s
    assert np.abs(gust).max() > 0.1
    assert np.std(gust[:, 1]) > 0.05
    assert a == b
    assert a != c


def test_turbulence_of_one_vehicle_does_not_depend_on_its_neighbours():
    # each FDM has its own random stream: stepping another turbulent vehicle in between changes nothing
    def make(seed):
        v = make_vehicle("qav250", wind=load_wind(WIND_DIR / "turbulence.toml"), seed=seed)
        v.arm()
        v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
        return v
    alone, out_alone = make(5), []
    for _ in range(20):
        alone.advance(0.05)
        out_alone.append(alone.state().wind_ned_m_s)
    a, b, out_pair = make(5), make(6), []
    for _ in range(20):
        a.advance(0.05)
        b.advance(0.05)
        out_pair.append(a.state().wind_ned_m_s)
    assert out_alone == out_pair


def test_tustin_turbulence_works_too():
    from etasmc_sitl.plant.wind import Turbulence, TurbulenceModel

    w = WindField(steady_ned_m_s=(2.0, 0.0, 0.0), turbulence=Turbulence(TurbulenceModel.TUSTIN, 3.0, 3))
    v = make_vehicle("qav250", wind=w, seed=3)
    v.arm()
    v.set_guidance(Guidance.TAKEOFF, takeoff_alt_m=1.0)
    east = []
    for _ in range(40):
        v.advance(0.05)
        east.append(v.state().wind_ned_m_s[1])
    assert np.std(east) > 0.05
