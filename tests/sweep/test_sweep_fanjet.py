"""The fan's jet scaled by free-jet similarity (sweep.fanjet): at the base values it is aircraft/wind/fan.toml;
hand-checked numbers for a 12 m/s, 1 m outlet; the similarity (distances and widths x D / D0, speeds x U / U0)
through the wind model's own interpolation and extrapolation; bad base tables and outlets refused."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sweep_helpers import FAN

from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.wind import WindTable, load_wind
from etasmc_sitl.sweep.fanjet import check_outlet, load_base_fan, scaled_table, scaled_table_text, table_name


@pytest.fixture(scope="module")
def base():
    return load_base_fan(FAN)


def jet(table: dict):
    return build(WindTable, table, "test").to_field().fan


def test_the_base_fan_is_read_off_its_table(base):
    assert (base.outlet_speed_m_s, base.outlet_diameter_m, base.outlet_height_m) == (6.0, 0.5, 0.5)
    assert base.max_diameter_m == 1.0 and base.stem == "fan"


def test_at_the_base_values_the_scaled_table_is_fan_toml(base, tmp_path):
    raw = read_toml(FAN)
    table = scaled_table(base, 6.0, 0.5)
    assert table["fan"] == raw["fan"] and table["frame"] == raw["frame"]
    assert build(WindTable, table, "scaled").fan == build(WindTable, raw, "fan.toml").fan
    # the written file, through the simulator's loader, blows as fan.toml does everywhere
    path = tmp_path / "fan_6ms_0.5m.toml"
    path.write_text(scaled_table_text(base, 6.0, 0.5))
    a, b = load_wind(path), load_wind(FAN)
    assert a.fan == b.fan
    for x in np.linspace(-3.0, 2.0, 11):
        for y in np.linspace(-2.0, 3.5, 12):
            for down in (-0.2, -0.5, -1.0):
                assert a.wind_ned_m_s(0.0, (y, x, down)) == b.wind_ned_m_s(0.0, (y, x, down))


def test_a_12_m_s_one_metre_outlet_by_hand(base):
    fan = jet(scaled_table(base, 12.0, 1.0))
    assert fan.distance_m == (0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 16.0)
    # the core is 3 D = 3 m long; then U = 12 x 3 / s; the half-width D / 2 + 0.12 s
    for s, u, b in ((0.0, 12.0, 0.5), (2.0, 12.0, 0.74), (3.0, 12.0, 0.86), (4.0, 9.0, 0.98), (6.0, 6.0, 1.22),
                    (16.0, 2.25, 2.42), (20.0, 1.8, 2.9)):        # 20 m: past the last row (1/s, the last slope)
        np.testing.assert_allclose(fan.centre_and_width(s), (u, b), rtol=1e-12, err_msg=f"s = {s}")
    # same place, height and direction as fan.toml: the outlet centre at paper (0, 3, 0.5), blowing toward -y
    assert fan.origin_ned_m == jet(read_toml(FAN)).origin_ned_m
    assert fan.direction_ned == jet(read_toml(FAN)).direction_ned


@pytest.mark.parametrize("speed, diameter", [(3.0, 0.5), (9.0, 0.5), (12.0, 1.0), (15.0, 0.75), (4.0, 0.2)])
def test_every_row_is_the_free_jet_of_that_outlet(base, speed, diameter):
    """U over a core of 3 D, then U 3 D / s; half-width D / 2 + 0.12 s (fan.toml's jet, at any outlet)."""
    fan = jet(scaled_table(base, speed, diameter))
    for s, u, b in zip(fan.distance_m, fan.centre_speed_m_s, fan.half_width_m):
        expected = speed if s <= 3 * diameter + 1e-12 else speed * 3 * diameter / s
        np.testing.assert_allclose((u, b), (expected, diameter / 2 + 0.12 * s), rtol=1e-9, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(speed=st.floats(0.5, 20.0), diameter=st.floats(0.1, 1.0), s=st.floats(0.0, 40.0))
def test_similarity_through_the_wind_models_interpolation(speed, diameter, s):
    """At s x D / D0 the scaled jet is the base jet at s, its speed x U / U0 and its width x D / D0, between the
    rows and past the last one."""
    b = load_base_fan(FAN)
    base_jet, fan = jet(read_toml(FAN)), jet(scaled_table(b, speed, diameter))
    k = diameter / b.outlet_diameter_m
    u0, w0 = base_jet.centre_and_width(s)
    np.testing.assert_allclose(fan.centre_and_width(s * k), (u0 * speed / b.outlet_speed_m_s, w0 * k), rtol=1e-8)


def test_table_names_carry_the_outlet(base):
    assert table_name(base, 12.0, 1.0) == "fan_12ms_1m" and table_name(base, 6.0, 0.5) == "fan_6ms_0.5m"
    assert "outlet speed 9 m/s" in scaled_table_text(base, 9.0, 1.0)


@pytest.mark.parametrize("speed, diameter, match", [
    (-1.0, 0.5, r"fan_outlet_speed_m_s = -1.0: accepted: numbers >= 0 \(0 = calm air\)"),
    (math.nan, 0.5, r"fan_outlet_speed_m_s = nan: accepted: numbers >= 0"),
    (6.0, 0.0, r"fan_outlet_diameter_m = 0.0: accepted: numbers in \(0, 1\]"),
    (6.0, 1.5, (r"fan_outlet_diameter_m = 1.5: accepted: numbers in \(0, 1\] \(an outlet centred 0.5 m above the "
                r"floor, outlet_height_m of .*fan.toml, reaches below it past 1 m\)")),
])
def test_bad_outlets_are_refused_naming_what_is_accepted(base, speed, diameter, match):
    with pytest.raises(ConfigError, match=match):
        check_outlet(base, speed, diameter)
    with pytest.raises(ConfigError, match=match):
        scaled_table(base, speed, diameter)


@pytest.mark.parametrize("text, match", [
    ('frame = "ned"\n[steady]\nvel_m_s = [1.0, 0.0, 0.0]\n',
     r"a base fan table holds a \[fan\] and nothing else that blows .*it also has steady"),
    ('frame = "ned"\n', r"it has no \[fan\]"),
    (FAN.read_text().replace("centre_speed_m_s = [6.0", "centre_speed_m_s = [0.0"),
     r"centre_speed_m_s starts at 0; a base fan needs an outlet speed > 0"),
    (FAN.read_text().replace("half_width_m     = [0.25,", "half_width_m     = [-0.25,"), r"half_width_m"),
])
def test_bad_base_tables_are_refused(tmp_path, text, match):
    path = tmp_path / "base.toml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_base_fan(path)
