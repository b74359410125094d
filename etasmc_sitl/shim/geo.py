"""Local NED <-> WGS84 for telemetry: an equirectangular projection around a fixed reference point.

Good to millimetres over the few hundred metres a formation flight covers. PX4 uses an azimuthal
equidistant projection; the two agree to far below GPS noise at this scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from etasmc_sitl.errors import ConfigError

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True, slots=True)
class GeoReference:
    """The point where world NED (0, 0, 0) sits. Default: PX4 SITL's home (Zurich)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_amsl_m: float = 488.0

    def __post_init__(self) -> None:
        if not (-85.0 <= self.lat_deg <= 85.0):
            raise ConfigError(f"reference latitude must be in [-85, 85] deg, got {self.lat_deg!r}")
        if not (-180.0 <= self.lon_deg <= 180.0):
            raise ConfigError(f"reference longitude must be in [-180, 180] deg, got {self.lon_deg!r}")
        if not (-500.0 <= self.alt_amsl_m <= 9000.0):
            raise ConfigError(f"reference altitude must be in [-500, 9000] m, got {self.alt_amsl_m!r}")

    def to_global(self, ned_m: tuple[float, float, float]) -> tuple[float, float, float]:
        """World NED -> (lat_deg, lon_deg, alt_amsl_m)."""
        lat = self.lat_deg + math.degrees(ned_m[0] / EARTH_RADIUS_M)
        lon = self.lon_deg + math.degrees(ned_m[1] / (EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))))
        return lat, lon, self.alt_amsl_m - ned_m[2]

    def to_ned(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> tuple[float, float, float]:
        """(lat, lon, alt) -> world NED."""
        n = math.radians(lat_deg - self.lat_deg) * EARTH_RADIUS_M
        e = math.radians(lon_deg - self.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(self.lat_deg))
        return n, e, self.alt_amsl_m - alt_amsl_m
