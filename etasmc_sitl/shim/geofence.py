"""PX4's geofence for one vehicle: the uploaded polygons and circles, GF_MAX_HOR_DIST and GF_MAX_VER_DIST.

As PX4's navigator (src/modules/navigator/geofence.cpp, `checkPointAgainstPolygonCircle` and
`isInsidePolygonOrCircle`): a position breaches the fence when it is inside any exclusion polygon or
circle, or outside every inclusion one while there is at least one (inclusion areas are a union);
polygons and circles are horizontal only. GF_MAX_HOR_DIST (horizontal distance from home) and
GF_MAX_VER_DIST (height above home), 0 = off, breach it too. What happens on a breach is GF_ACTION,
PX4's commander's business (`etasmc_sitl.shim.commander_failsafes`, `GeofenceAction`); this module
only says whether a point is inside. GF_PREDICT (PX4 breaches early by the braking distance) is not
modelled: the breach is when the vehicle's position crosses the fence.

Positions are metres north and east of a common point (the projection is the caller's: PX4's
azimuthal equidistant one, `etasmc_sitl.geodesy`).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from etasmc_sitl.shim.plan import FENCE_CIRCLES, FENCE_POLYGONS, PlanItem

from pymavlink.dialects.v20 import common as mavlink

XY = tuple[float, float]


class GeofenceAction(enum.Enum):
    """GF_ACTION (geofence_params.c): 0 none, 1 warning, 2 Hold, 3 Return, 4 terminate, 5 Land."""

    NONE = 0
    WARNING = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


@dataclass(frozen=True, slots=True)
class Polygon:
    vertices_ne_m: tuple[XY, ...]
    inclusion: bool

    def contains(self, p: XY) -> bool:
        """Even-odd rule (PX4's insidePolygon)."""
        inside = False
        v = self.vertices_ne_m
        j = len(v) - 1
        for i in range(len(v)):
            (ni, ei), (nj, ej) = v[i], v[j]
            if (ei > p[1]) != (ej > p[1]) and p[0] < (nj - ni) * (p[1] - ei) / (ej - ei) + ni:
                inside = not inside
            j = i
        return inside


@dataclass(frozen=True, slots=True)
class Circle:
    center_ne_m: XY
    radius_m: float
    inclusion: bool

    def contains(self, p: XY) -> bool:
        return math.hypot(p[0] - self.center_ne_m[0], p[1] - self.center_ne_m[1]) <= self.radius_m


class Geofence:
    """Polygons and circles from a fence plan; `project(lat_deg, lon_deg) -> (north_m, east_m)`."""

    def __init__(self, items: Sequence[PlanItem], project: Callable[[float, float], XY]) -> None:
        self.areas: list[Polygon | Circle] = []
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in FENCE_POLYGONS:
                n = int(it.param1 + 0.5)
                verts = items[i:i + n]
                # a polygon is `n` consecutive vertices of one command (PX4 trusts the count; a short or
                # mixed one is dropped, never read past the plan)
                if len(verts) == n and all(v.command == it.command for v in verts):
                    self.areas.append(Polygon(tuple(project(v.lat_deg, v.lon_deg) for v in verts),
                                              it.command == mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION))
                i += max(n, 1)
            elif it.command in FENCE_CIRCLES:
                self.areas.append(Circle(project(it.lat_deg, it.lon_deg), it.param1,
                                         it.command == mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION))
                i += 1
            else:                     # a return point: not used by a multicopter
                i += 1

    def breach_reasons(self, p_ne_m: XY, home_ne_m: XY, height_m: float, max_hor_m: float,
                       max_ver_m: float) -> list[str]:
        """Why position `p_ne_m` at `height_m` above home breaches the fence (empty: inside)."""
        out = []
        inclusions = [a for a in self.areas if a.inclusion]
        if inclusions and not any(a.contains(p_ne_m) for a in inclusions):
            out.append("outside the geofence")
        if any(a.contains(p_ne_m) for a in self.areas if not a.inclusion):
            out.append("inside an exclusion zone")
        if max_hor_m > 0.0 and math.hypot(p_ne_m[0] - home_ne_m[0], p_ne_m[1] - home_ne_m[1]) > max_hor_m:
            out.append(f"more than {max_hor_m:g} m from home (GF_MAX_HOR_DIST)")
        if max_ver_m > 0.0 and height_m > max_ver_m:
            out.append(f"higher than {max_ver_m:g} m above home (GF_MAX_VER_DIST)")
        return out
