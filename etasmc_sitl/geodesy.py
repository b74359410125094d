"""The one geodesy module: PX4's flat-earth projection between a local NED frame and WGS84 positions.

PX4 turns global positions into its local frame and back with `MapProjection` (PX4-Autopilot
`src/lib/geo/geo.cpp`, `MapProjection::project` / `MapProjection::reproject`): an azimuthal
equidistant projection on a sphere of radius CONSTANTS_RADIUS_OF_EARTH = 6 371 000 m
(`src/lib/geo/geo.h`), centred on a reference point (the EKF origin or home). Distances and
bearings from the reference are exact on that sphere. Both ends of a MAVLink link (the vehicle's
shim and the ground station) must use the same projection and radius, or their frames differ by the
ratio of the radii (6 378 137 / 6 371 000: 0.11 %, 11 cm over 100 m).

Altitudes are metres above mean sea level; down = reference altitude - altitude. Points are
(lat_deg, lon_deg, alt_amsl_m) tuples, offsets (north_m, east_m, down_m) tuples. Standard library
only. One difference from PX4: the longitude a reprojection returns is wrapped to [-180, 180).
"""

from __future__ import annotations

import math

EARTH_RADIUS_M = 6_371_000.0          # PX4's CONSTANTS_RADIUS_OF_EARTH (src/lib/geo/geo.h)

Geodetic = tuple[float, float, float]   # (lat_deg, lon_deg, alt_amsl_m)
Ned = tuple[float, float, float]        # (north_m, east_m, down_m)


def ned_offset_m(point: Geodetic, reference: Geodetic) -> Ned:
    """Where `point` (lat, lon, alt) lies in the NED frame whose origin is `reference` (lat, lon, alt):
    PX4's MapProjection::project for north and east, the altitude difference for down."""
    lat, lon, alt = point
    ref_lat, ref_lon, ref_alt = reference
    ref_lat_rad = math.radians(ref_lat)
    sin_ref, cos_ref = math.sin(ref_lat_rad), math.cos(ref_lat_rad)
    lat_rad = math.radians(lat)
    sin_lat, cos_lat = math.sin(lat_rad), math.cos(lat_rad)
    d_lon = math.radians(lon) - math.radians(ref_lon)
    cos_d_lon = math.cos(d_lon)
    c = math.acos(max(-1.0, min(1.0, sin_ref * sin_lat + cos_ref * cos_lat * cos_d_lon)))
    k = c / math.sin(c) if c != 0.0 else 1.0
    north = k * (cos_ref * sin_lat - sin_ref * cos_lat * cos_d_lon) * EARTH_RADIUS_M
    east = k * cos_lat * math.sin(d_lon) * EARTH_RADIUS_M
    return north, east, ref_alt - alt


def geodetic_from_ned(offset_m: Ned, reference: Geodetic) -> Geodetic:
    """The (lat, lon, alt) of a NED offset from `reference`: PX4's MapProjection::reproject, the
    inverse of `ned_offset_m`."""
    north, east, down = offset_m
    ref_lat, ref_lon, ref_alt = reference
    ref_lat_rad = math.radians(ref_lat)
    sin_ref, cos_ref = math.sin(ref_lat_rad), math.cos(ref_lat_rad)
    x_rad = north / EARTH_RADIUS_M
    y_rad = east / EARTH_RADIUS_M
    c = math.sqrt(x_rad * x_rad + y_rad * y_rad)
    if c != 0.0:
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat_rad = math.asin(max(-1.0, min(1.0, cos_c * sin_ref + x_rad * sin_c * cos_ref / c)))
        lon_rad = math.radians(ref_lon) + math.atan2(y_rad * sin_c, c * cos_ref * cos_c - x_rad * sin_ref * sin_c)
        lat, lon = math.degrees(lat_rad), math.degrees(lon_rad)
    else:
        lat, lon = ref_lat, ref_lon
    if not -180.0 <= lon < 180.0:
        lon = (lon + 180.0) % 360.0 - 180.0
    return lat, lon, ref_alt - down
