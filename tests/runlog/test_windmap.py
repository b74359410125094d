"""runlog.windmap: the wind map's grid, its file (the dictionary's columns), reading it back and one layer of it;
the wind in it is the plant's own field (plant.wind.sample_paper_grid), checked by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from etasmc_sitl.errors import ConfigError, RecordError
from etasmc_sitl.plant.wind import load_wind, sample_paper_grid
from etasmc_sitl.runlog import dictionary as dd
from etasmc_sitl.runlog import windmap

FAN = Path(__file__).resolve().parents[2] / "aircraft" / "wind" / "fan.toml"


def test_the_grid_by_hand():
    g = windmap.WindMapGrid((0.0, 0.2), (1.0, 1.1), (0.5, 1.0), step_m=0.1)
    pts = np.array(g.points())
    assert pts.shape == (3 * 2 * 2, 3)
    np.testing.assert_allclose(pts[:4], [[0.0, 1.0, 0.5], [0.1, 1.0, 0.5], [0.2, 1.0, 0.5], [0.0, 1.1, 0.5]])
    np.testing.assert_allclose(pts[6], [0.0, 1.0, 1.0])                   # x fastest, then y, then z
    assert g.flags() == ["--wind-map-area=0.0,0.2,1.0,1.1", "--wind-map-heights-m=0.5,1.0"]
    x, y = windmap.parse_area(g.flags()[0].split("=")[1])
    assert windmap.WindMapGrid(x, y, windmap.parse_heights(g.flags()[1].split("=")[1]), 0.1) == g


def test_grid_around_covers_the_points_with_the_margin():
    g = windmap.grid_around([(-1.0, 2.0), (3.0, -1.0), (0.0, 0.0)], [0.5, 0.5, 1.0])
    m = windmap.MARGIN_M
    assert g.x_m == (-1.0 - m, 3.0 + m) and g.y_m == (-1.0 - m, 2.0 + m) and g.heights_m == (0.5, 1.0)


@pytest.mark.parametrize("make, match", [
    (lambda: windmap.WindMapGrid((1.0, 0.0), (0.0, 1.0), (0.5,)), r"area: x from 1.0 to 0.0; expected .* min < max"),
    (lambda: windmap.WindMapGrid((0.0, 1.0), (0.0, 1.0), ()), r"heights \(\): expected one or more"),
    (lambda: windmap.WindMapGrid((0.0, 1.0), (0.0, 1.0), (0.5,), step_m=0.0), r"step 0.0: expected a number > 0"),
    (lambda: windmap.WindMapGrid((-500.0, 500.0), (-500.0, 500.0), (0.5,)), r"points .*at most 250000 accepted"),
    (lambda: windmap.parse_area("0,1,2"), r"--wind-map-area = '0,1,2': expected XMIN,XMAX,YMIN,YMAX"),
    (lambda: windmap.parse_area("0,1,x,2"), r"--wind-map-area = '0,1,x,2': expected"),
    (lambda: windmap.parse_heights("0.5,nan"), r"--wind-map-heights-m = '0.5,nan': expected one or more heights"),
    (lambda: windmap.grid_around([], [0.5]), r"at least one point"),
])
def test_bad_grids_are_refused_with_the_value(make, match):
    with pytest.raises(ConfigError, match=match):
        make()


def test_the_file_round_trip_with_the_dictionarys_columns(tmp_path):
    path = windmap.wind_map_path(tmp_path, "alg37")
    assert path.name == "wind-alg37.csv"
    assert windmap.read_wind_map(path) is None                  # a run without wind
    windmap.write_wind_map(path, [(0.0, 1.0, 0.5), (0.1, 1.0, 0.5)], [(3.0, -4.0, -0.0), (0.0, 0.0, 0.0)])
    df = windmap.read_wind_map(path)
    assert list(df.columns) == list(dd.columns(dd.WIND_MAP))
    np.testing.assert_allclose(df["wind_speed_m_s"], [5.0, 0.0])
    assert "-0" not in path.read_text().split()[1]
    assert not list(tmp_path.glob(".*"))                          # the temporary name is gone
    pd.DataFrame({"x": [1]}).to_csv(tmp_path / "other.csv", index=False)
    with pytest.raises(RecordError, match=r"other.csv: not a wind map \(missing point_x_m"):
        windmap.read_wind_map(tmp_path / "other.csv")
    with pytest.raises(RecordError, match="2 points but 1 winds"):
        windmap.write_wind_map(path, [(0, 0, 0), (1, 0, 0)], [(0, 0, 0)])


def test_a_layer_is_the_grid_nearest_the_height(tmp_path):
    g = windmap.WindMapGrid((0.0, 0.2), (1.0, 1.1), (0.5, 1.0), step_m=0.1)
    winds = [(p[0], p[1], p[2]) for p in g.points()]             # wind = the point: easy to check
    path = windmap.write_wind_map(tmp_path / "w.csv", g.points(), winds)
    sl = windmap.at_height(windmap.read_wind_map(path), 0.8)
    assert sl.z_m == 1.0 and sl.speed_m_s.shape == (2, 3)
    np.testing.assert_allclose(sl.wind_x_m_s, sl.x_m, atol=1e-6)
    np.testing.assert_allclose(sl.wind_y_m_s, sl.y_m, atol=1e-6)
    np.testing.assert_allclose(sl.x_m[0], [0.0, 0.1, 0.2], atol=1e-9)
    np.testing.assert_allclose(sl.y_m[:, 0], [1.0, 1.1], atol=1e-9)


def test_the_map_holds_the_plants_fan_by_hand():
    """aircraft/wind/fan.toml: a fan at (0, 3) paper, outlet 0.5 m up, blowing along -y at 6 m/s for its first
    1.5 m, 4.5 m/s at 2 m; nothing behind it. The sampled wind is in the paper frame."""
    wind = load_wind(FAN)
    w = sample_paper_grid(wind, [(0.0, 2.0, 0.5), (0.0, 1.0, 0.5), (0.0, 3.5, 0.5), (0.0, 1.0, 0.5 + 0.37)])
    np.testing.assert_allclose(w[0], [0.0, -6.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(w[1], [0.0, -4.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(w[2], 0.0, atol=1e-12)                # behind the fan
    assert np.linalg.norm(w[3]) == pytest.approx(4.5 * np.exp(-np.log(2.0) * (0.37 / 0.49) ** 2))
    want = [wind.wind_ned_m_s(0.0, (p[1], p[0], -p[2])) for p in ((0.3, 2.4, 0.7), (-0.2, 0.0, 0.4))]
    got = sample_paper_grid(wind, [(0.3, 2.4, 0.7), (-0.2, 0.0, 0.4)])
    np.testing.assert_allclose(got, [(e, n, -d) for n, e, d in want])
