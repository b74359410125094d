"""A fan's jet at another outlet speed and size: the wind tables of a SITL study's `[vary]` dimensions
`fan_outlet_speed_m_s` and `fan_outlet_diameter_m`, scaled from a base fan table by free-jet similarity.

A round free jet is self-similar: its centre speed is the outlet speed times a function of s / D and its
half-width is D times a function of s / D (s: axial distance from the outlet, D: the outlet diameter; the
Reynolds number of a fan's jet is far above where it matters). So the table of a fan with outlet speed U0 and
diameter D0 becomes the table of (U, D) by

    distance_m       x D / D0        (the same rows, at the same s / D)
    centre_speed_m_s x U / U0
    half_width_m     x D / D0

and nothing else changes: the fan's position, the outlet's height and the jet's direction stay the base's.
U0 is the base table's centre speed at distance 0 and D0 twice its half-width there (the outlet radius). For
the project's fan (aircraft/wind/fan.toml: 6 m/s from a 0.5 m outlet, a potential core of 3 D, then 1/s
decay, a half-width growing 0.12 m per m from D/2) this gives at every (U, D): U over the core s <= 3 D, then
U 3 D / s; half-width D / 2 + 0.12 s. The wind model's own extrapolation past the last row (1/s, the last
slope of the width) scales the same way. Outlet speed 0 is calm air: no table at all.

The base table may hold a [fan] only (a steady wind, gusts or turbulence would not vanish at outlet speed 0),
and the outlet must stay above the floor: D <= 2 x outlet_height_m (the base fan's 0.5 m: up to a 1 m outlet).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from etasmc_sitl.config import build, dump_toml, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.plant.wind import WindTable

SCALED_KEYS = ("distance_m", "half_width_m")     # scaled by D / D0; centre_speed_m_s by U / U0
BASE_KEYS = ("description", "frame", "fan")       # what a base fan table may hold


@dataclass(frozen=True)
class BaseFan:
    """A fan table that scaled tables are made from: its file, its mapping as written, its outlet."""

    path: str
    raw: dict[str, Any]
    outlet_speed_m_s: float          # U0: centre speed at distance 0
    outlet_diameter_m: float         # D0: twice the half-width at distance 0
    outlet_height_m: float           # the outlet centre's height above the fan's position (the floor)

    @property
    def stem(self) -> str:
        return Path(self.path).stem

    @property
    def max_diameter_m(self) -> float:
        """The largest outlet whose lower edge stays on or above the floor."""
        return 2.0 * self.outlet_height_m


def load_base_fan(path: str | Path) -> BaseFan:
    """Read and check a base fan table (a wind table with a [fan] and nothing that would blow at outlet speed 0)."""
    p = Path(path)
    where = f"fan table {p}"
    raw = read_toml(p)
    extra = sorted(set(raw) - set(BASE_KEYS))
    if "fan" not in raw or extra:
        raise ConfigError(f"{where}: a base fan table holds a [fan] and nothing else that blows "
                          f"(keys accepted: {', '.join(BASE_KEYS)}); "
                          + (f"it also has {', '.join(extra)}" if extra else "it has no [fan]"))
    table = build(WindTable, raw, where)
    try:
        table.to_field(str(p))
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    fan = table.fan
    u0, d0 = fan.centre_speed_m_s[0], 2.0 * fan.half_width_m[0]
    if not u0 > 0:
        raise ConfigError(f"{where}: centre_speed_m_s starts at {u0:g}; a base fan needs an outlet speed > 0 "
                          "(its first row, at distance 0)")
    return BaseFan(str(p), raw, float(u0), float(d0), float(fan.outlet_height_m))


def check_outlet(base: BaseFan, outlet_speed_m_s: float, outlet_diameter_m: float) -> None:
    """ConfigError unless the speed is >= 0 and the diameter in (0, 2 x outlet height]."""
    if not outlet_speed_m_s >= 0:
        raise ConfigError(f"fan_outlet_speed_m_s = {outlet_speed_m_s!r}: accepted: numbers >= 0 (0 = calm air)")
    if not 0 < outlet_diameter_m <= base.max_diameter_m:
        raise ConfigError(f"fan_outlet_diameter_m = {outlet_diameter_m!r}: accepted: numbers in "
                          f"(0, {base.max_diameter_m:g}] (an outlet centred {base.outlet_height_m:g} m above the "
                          f"floor, outlet_height_m of {base.path}, reaches below it past "
                          f"{base.max_diameter_m:g} m)")


def table_name(base: BaseFan, outlet_speed_m_s: float, outlet_diameter_m: float) -> str:
    """The scaled table's file stem, the sweep row's `wind`: `fan_12ms_1m` (base stem, speed, diameter; %g).
    analysis.sweep_report reads the two numbers back from it."""
    return f"{base.stem}_{outlet_speed_m_s:g}ms_{outlet_diameter_m:g}m"


def scaled_table(base: BaseFan, outlet_speed_m_s: float, outlet_diameter_m: float) -> dict[str, Any]:
    """The wind table (a mapping, as in its file) of the base fan at another outlet speed and diameter."""
    check_outlet(base, outlet_speed_m_s, outlet_diameter_m)
    k_u = outlet_speed_m_s / base.outlet_speed_m_s
    k_d = outlet_diameter_m / base.outlet_diameter_m
    fan = dict(base.raw["fan"])
    for key in SCALED_KEYS:
        fan[key] = [_tidy(k_d * float(v)) for v in fan[key]]
    fan["centre_speed_m_s"] = [_tidy(k_u * float(v)) for v in fan["centre_speed_m_s"]]
    out = {k: v for k, v in base.raw.items() if k != "fan"}
    out["description"] = (f"{base.raw.get('description', base.stem)}\nScaled by free-jet similarity "
                          f"(etasmc_sitl.sweep.fanjet) to an outlet speed of {outlet_speed_m_s:g} m/s and an outlet "
                          f"diameter of {outlet_diameter_m:g} m.")
    out["fan"] = fan
    return out


def scaled_table_text(base: BaseFan, outlet_speed_m_s: float, outlet_diameter_m: float) -> str:
    """The scaled table as TOML text, checked by the wind tables' own loader."""
    data = scaled_table(base, outlet_speed_m_s, outlet_diameter_m)
    where = f"fan table {table_name(base, outlet_speed_m_s, outlet_diameter_m)} (scaled from {base.path})"
    build(WindTable, data, where).to_field(where)
    return dump_toml(data, header=(
        f"wind table generated by etasmc-sitl sweep from {base.path}: outlet speed {outlet_speed_m_s:g} m/s "
        f"(base {base.outlet_speed_m_s:g}), outlet diameter {outlet_diameter_m:g} m (base "
        f"{base.outlet_diameter_m:g}); distances and half-widths x {outlet_diameter_m / base.outlet_diameter_m:g}, "
        f"centre speeds x {outlet_speed_m_s / base.outlet_speed_m_s:g} (docs/sweep.md, 'Fan studies')"))


def _tidy(x: float) -> float:
    """Rounded to 1e-10 (no 0.30000000000000004 in the file); exact for the base values (factors of 1)."""
    return round(x, 10) + 0.0
