"""PX4's flat-earth projection (etasmc_sitl.geodesy), against numbers worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from etasmc_sitl.geodesy import EARTH_RADIUS_M, geodetic_from_ned, ned_offset_m

R = 6_371_000.0
ZURICH = (47.397742, 8.545594, 488.0)     # PX4 SITL's home


def test_radius_is_px4s():
    assert EARTH_RADIUS_M == R                # CONSTANTS_RADIUS_OF_EARTH, src/lib/geo/geo.h


def test_one_km_north_and_east_on_the_equator():
    # along a meridian, and along the equator, the projection is the arc length: angle x radius
    one_km_deg = math.degrees(1000.0 / R)      # 0.0089932 deg
    np.testing.assert_allclose(ned_offset_m((one_km_deg, 0.0, 0.0), (0.0, 0.0, 0.0)), (1000.0, 0.0, 0.0),
                               atol=1e-9)
    np.testing.assert_allclose(ned_offset_m((0.0, one_km_deg, 0.0), (0.0, 0.0, 0.0)), (0.0, 1000.0, 0.0),
                               atol=1e-9)
    np.testing.assert_allclose(geodetic_from_ned((1000.0, 0.0, 0.0), (0.0, 0.0, 0.0)), (one_km_deg, 0.0, 0.0),
                               atol=1e-15)


def test_down_is_the_altitude_below_the_reference():
    assert ned_offset_m((ZURICH[0], ZURICH[1], 480.0), ZURICH) == (0.0, 0.0, 8.0)
    assert geodetic_from_ned((0.0, 0.0, -2.5), ZURICH) == (ZURICH[0], ZURICH[1], 490.5)


def test_reference_maps_to_the_origin_exactly():
    assert ned_offset_m(ZURICH, ZURICH) == (0.0, 0.0, 0.0)
    assert geodetic_from_ned((0.0, 0.0, 0.0), ZURICH) == ZURICH


def test_distance_and_bearing_from_the_reference_are_exact():
    # azimuthal equidistant: a point 10 km from Zurich at bearing 30 deg, placed with the spherical
    # direct formula, projects to 10 km along 30 deg
    lat1, lon1 = math.radians(ZURICH[0]), math.radians(ZURICH[1])
    delta, theta = 10_000.0 / R, math.radians(30.0)
    lat2 = math.asin(math.sin(lat1) * math.cos(delta) + math.cos(lat1) * math.sin(delta) * math.cos(theta))
    lon2 = lon1 + math.atan2(math.sin(theta) * math.sin(delta) * math.cos(lat1),
                             math.cos(delta) - math.sin(lat1) * math.sin(lat2))
    n, e, d = ned_offset_m((math.degrees(lat2), math.degrees(lon2), ZURICH[2]), ZURICH)
    np.testing.assert_allclose((n, e, d), (10_000.0 * math.cos(theta), 10_000.0 * math.sin(theta), 0.0), atol=1e-6)


def test_a_parallel_curves_north_of_the_east_axis():
    # 100 m east along Zurich's parallel: the great circle east from Zurich leaves the parallel, so the
    # point sits north of the east axis by 100^2 tan(lat) / (2 R) = 0.85 mm (an equirectangular
    # projection puts it on the axis; below GPS noise, but the two are not the same projection)
    lat = ZURICH[0]
    dlon = math.degrees(100.0 / (R * math.cos(math.radians(lat))))
    n, e, _ = ned_offset_m((lat, ZURICH[1] + dlon, ZURICH[2]), ZURICH)
    assert n == pytest.approx(100.0 ** 2 * math.tan(math.radians(lat)) / (2 * R), rel=1e-3)
    assert n == pytest.approx(8.53e-4, abs=1e-6)
    assert e == pytest.approx(100.0, abs=1e-6)


def test_longitude_wraps_across_the_antimeridian():
    lat, lon, _ = geodetic_from_ned((0.0, 1000.0, 0.0), (0.0, 179.999, 0.0))
    assert lat == pytest.approx(0.0, abs=1e-12)
    assert lon == pytest.approx(179.999 + math.degrees(1000.0 / R) - 360.0, abs=1e-9)     # -179.992
    np.testing.assert_allclose(ned_offset_m((lat, lon, 0.0), (0.0, 179.999, 0.0)), (0.0, 1000.0, 0.0), atol=1e-6)


@given(st.floats(-2000.0, 2000.0), st.floats(-2000.0, 2000.0), st.floats(-100.0, 100.0),
       st.floats(-80.0, 80.0), st.floats(-179.0, 179.0))
def test_reproject_inverts_project(n, e, d, ref_lat, ref_lon):
    ref = (ref_lat, ref_lon, 100.0)
    back = ned_offset_m(geodetic_from_ned((n, e, d), ref), ref)
    np.testing.assert_allclose(back, (n, e, d), atol=1e-6)
