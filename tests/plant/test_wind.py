"""Wind tables: loading, hand-checked values, malformed files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.wind import GustInterpolation, TurbulenceModel, load_wind

WIND_DIR = Path(__file__).resolve().parents[2] / "aircraft" / "wind"


@pytest.mark.parametrize("name", ["calm", "steady_3ms", "gusts", "turbulence", "fan"])
def test_every_shipped_table_loads(name):
    w = load_wind(WIND_DIR / f"{name}.toml")
    assert len(w.wind_ned_m_s(0.0, (0.0, 0.0, -1.0))) == 3


def test_steady_is_uniform_and_north():
    w = load_wind(WIND_DIR / "steady_3ms.toml")
    assert w.is_uniform_steady
    np.testing.assert_allclose(w.wind_ned_m_s(7.0, (5.0, -3.0, -2.0)), (3.0, 0.0, 0.0))


def test_gusts_interpolate_linearly_and_hold_at_the_ends():
    w = load_wind(WIND_DIR / "gusts.toml")
    assert w.gusts.interpolation is GustInterpolation.LINEAR
    np.testing.assert_allclose(w.wind_ned_m_s(-1.0, (0, 0, 0)), (0, 0, 0))
    np.testing.assert_allclose(w.wind_ned_m_s(4.25, (0, 0, 0)), (0, 1.5, 0))   # halfway up the 0.5 s ramp to 3
    np.testing.assert_allclose(w.wind_ned_m_s(5.0, (0, 0, 0)), (0, 3.0, 0))
    np.testing.assert_allclose(w.wind_ned_m_s(11.0, (0, 0, 0)), (0, 5.0, 0))
    np.testing.assert_allclose(w.wind_ned_m_s(100.0, (0, 0, 0)), (0, 0, 0))


def test_fan_in_paper_frame_converted_to_ned():
    w = load_wind(WIND_DIR / "fan.toml")
    # paper (0, 3.0, 0) with the outlet 0.5 m up -> NED (3.0, 0, -0.5); blowing toward paper -y = NED -north
    np.testing.assert_allclose(w.fan.origin_ned_m, (3.0, 0.0, -0.5))
    np.testing.assert_allclose(w.fan.direction_ned, (-1.0, 0.0, 0.0))


def test_fan_values_by_hand():
    w = load_wind(WIND_DIR / "fan.toml")
    # probe paper (0, 1, 0.5) = NED (1, 0, -0.5): 2 m downstream, on the axis: table row 4.5 m/s
    np.testing.assert_allclose(w.wind_ned_m_s(0.0, (1.0, 0.0, -0.5)), (-4.5, 0.0, 0.0), atol=1e-12)
    # one half-width (0.49 m at s = 2) off the axis: half the centre speed
    np.testing.assert_allclose(w.wind_ned_m_s(0.0, (1.0, 0.49, -0.5)), (-2.25, 0.0, 0.0), atol=1e-12)
    # inside the core, 1 m downstream: 6 m/s
    np.testing.assert_allclose(w.wind_ned_m_s(0.0, (2.0, 0.0, -0.5)), (-6.0, 0.0, 0.0), atol=1e-12)
    # past the table (s = 10 m): 1.125 x 8 / 10 = 0.9 m/s
    np.testing.assert_allclose(w.wind_ned_m_s(0.0, (-7.0, 0.0, -0.5)), (-0.9, 0.0, 0.0), atol=1e-12)
    # behind the fan: nothing
    assert w.wind_ned_m_s(0.0, (4.0, 0.0, -0.5)) == (0.0, 0.0, 0.0)
    # the far end of the flight path, paper (-2.5, 1, 0.5): weak
    far = w.wind_ned_m_s(0.0, (1.0, -2.5, -0.5))
    assert math.hypot(*far) < 0.01


def test_turbulence_settings():
    w = load_wind(WIND_DIR / "turbulence.toml")
    assert w.turbulence.model is TurbulenceModel.MILSPEC
    assert w.turbulence.severity == 3
    assert w.turbulence.windspeed_at_20ft_m_s == 3.0


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ('frame = "enu"\n', r"frame = 'enu'.*accepted.*ned"),
        ('[steady]\nvel_m_s = [1.0, 2.0]\n', r"\[steady\]: vel_m_s: shape \(2,\) given, expected \(3\)"),
        ('[steady]\nvel_m_s = [1.0, "x", 0.0]\n', r"\[steady\]: vel_m_s = \[1.0, 'x', 0.0\]: expected an array of numbers"),
        ('[steady]\nspeed = 3\n', r"\[steady\]: unknown key 'speed'; accepted: vel_m_s"),
        ('steady = 3\n', r"\[steady\]: expected a table, got int 3"),
        ('wind = 3\n', r"unknown key 'wind'; accepted: description, fan, frame, gusts, steady, turbulence"),
        ('description = 3\n', r"description = 3: expected a string"),
        ('[gusts]\ntime_s = [0.0, 0.0]\nvel_m_s = [[0,0,0],[0,0,0]]\n', r"strictly increasing"),
        ('[gusts]\ntime_s = [0.0]\nvel_m_s = [[0,0,0],[0,0,0]]\n', r"same number"),
        ('[gusts]\ntime_s = [0.0]\nvel_m_s = [[0,0,0]]\ninterpolation = "cubic"\n', r"interpolation = 'cubic'"),
        ('[turbulence]\nmodel = "dryden"\nwindspeed_at_20ft_m_s = 1.0\nseverity = 3\n', r"model = 'dryden'.*milspec"),
        ('[turbulence]\nmodel = "tustin"\nwindspeed_at_20ft_m_s = 1.0\nseverity = 9\n', r"severity = 9"),
        ('[turbulence]\nmodel = "tustin"\nseverity = 3\n', r"\[turbulence\]: missing required key 'windspeed_at_20ft_m_s'"),
        ('[gusts]\ntime_s = []\nvel_m_s = []\n', r"\[gusts\]: time_s = \[\]: expected a non-empty list"),
        ('[fan]\nposition_m = [0,0,0]\ndirection = [0,0,0]\ndistance_m = [0,1]\n'
         'centre_speed_m_s = [1,1]\nhalf_width_m = [1,1]\n', r"\[fan\]: direction = .*non-zero"),
        ('[fan]\nposition_m = [0,0,0]\ndirection = [1,0,0]\ndistance_m = [1,2]\n'
         'centre_speed_m_s = [1,1]\nhalf_width_m = [1,1]\n', r"distance_m \[1.0, 2.0\] must start at 0"),
        ('[fan]\nposition_m = [0,0,0]\ndirection = [1,0,0]\ndistance_m = [0,1]\n'
         'centre_speed_m_s = [1,1]\nhalf_width_m = [1,0]\n', r"half_width_m"),
        ('[steady\n', r"not valid TOML"),
    ],
)
def test_malformed_tables_name_file_key_value(tmp_path, text, match):
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match) as info:
        load_wind(f)
    assert "bad.toml" in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="no such file"):
        load_wind(tmp_path / "nope.toml")


from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

_FAN = load_wind(WIND_DIR / "fan.toml")


@given(st.floats(0.01, 12.0), st.floats(0.0, 2.0), st.floats(0.0, 2 * math.pi))
def test_fan_jet_is_axisymmetric_and_along_its_axis(s_m, r_m, angle_rad):
    # axis from NED (3, 0, -0.5) toward -north; points at axial distance s and radius r
    base = (3.0 - s_m, 0.0, -0.5)
    p1 = (base[0], base[1] + r_m * math.cos(angle_rad), base[2] + r_m * math.sin(angle_rad))
    p2 = (base[0], base[1] + r_m, base[2])
    w1, w2 = _FAN.wind_ned_m_s(0.0, p1), _FAN.wind_ned_m_s(0.0, p2)
    np.testing.assert_allclose(w1, w2, rtol=1e-9, atol=1e-12)
    assert w1[1] == 0.0 and w1[2] == 0.0 and w1[0] <= 0.0
    centre = _FAN.wind_ned_m_s(0.0, base)
    assert abs(w1[0]) <= abs(centre[0]) + 1e-12
