"""Where the world frame sits on the globe: world NED <-> WGS84 with PX4's own projection.

`GeoReference` is a validated reference point (the spawn file's `[reference]`, `--home`); the
projection itself is `etasmc_sitl.geodesy` (PX4's MapProjection: azimuthal equidistant on a sphere of
PX4's radius), so the vehicle's GLOBAL_POSITION_INT, HOME_POSITION and GPS_RAW_INT place it where
PX4 would, and a ground station using the same module reads back the same metres.
"""

from __future__ import annotations

from dataclasses import dataclass

from etasmc_sitl import validate
from etasmc_sitl.geodesy import geodetic_from_ned, ned_offset_m


@dataclass(frozen=True, slots=True)
class GeoReference:
    """The point where world NED (0, 0, 0) sits. Default: PX4 SITL's home (Zurich)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0

    def __post_init__(self) -> None:
        validate.in_range("lat_deg", self.lat_deg, -85.0, 85.0, lo_open=False, hi_open=False)
        validate.in_range("lon_deg", self.lon_deg, -180.0, 180.0, lo_open=False, hi_open=False)
        validate.in_range("alt_amsl_m", self.alt_amsl_m, -500.0, 9000.0, lo_open=False, hi_open=False)

    @property
    def geodetic(self) -> tuple[float, float, float]:
        return self.lat_deg, self.lon_deg, self.alt_amsl_m

    def to_global(self, ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
        """World NED -> (lat_deg, lon_deg, alt_amsl_m)."""
        return geodetic_from_ned(ned_m, self.geodetic)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """(lat, lon, alt) -> world NED."""
        return ned_offset_m((lat_deg, lon_deg, alt_amsl_m), self.geodetic)
