"""The shim's reference point: validated, and projecting with PX4's MapProjection (etasmc_sitl.geodesy)."""

from __future__ import annotations

import pytest

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.geodesy import geodetic_from_ned, ned_offset_m
from etasmc_sitl.shim.geo import GeoReference


def test_projects_with_the_one_geodesy_module_and_back():
    ref = GeoReference(47.0, 8.0, 500.0)
    assert ref.to_global((30.0, -40.0, -2.0)) == geodetic_from_ned((30.0, -40.0, -2.0), (47.0, 8.0, 500.0))
    lat, lon, alt = ref.to_global((30.0, -40.0, -2.0))
    assert ref.to_ned(lat, lon, alt) == pytest.approx((30.0, -40.0, -2.0), abs=1e-9)
    assert ref.to_ned(47.0, 8.0, 500.0) == ned_offset_m((47.0, 8.0, 500.0), ref.geodetic) == (0.0, 0.0, 0.0)
    assert GeoReference().geodetic == (47.397742, 8.545594, 488.0)        # PX4 SITL's home


@pytest.mark.parametrize("kw, match", [({"lat_deg": 85.5}, r"lat_deg = 85.5: expected a number in \[-85.0, 85.0\]"),
                                       ({"lon_deg": -181.0}, r"lon_deg = -181.0: expected a number in \[-180.0"),
                                       ({"alt_amsl_m": float("nan")}, r"alt_amsl_m = nan"),
                                       ({"lat_deg": "north"}, r"lat_deg = 'north': expected a number")])
def test_out_of_range_is_a_clear_error(kw, match):
    with pytest.raises(ConfigError, match=match):
        GeoReference(**kw)
