"""Wind as tables in files: steady wind, a time table of gusts, a fan's decaying jet, JSBSim turbulence.

A `WindField` is the sum of a steady air-mass velocity, a gust time table and an optional fan jet,
evaluated at a time and a local NED position (`wind_ned_m_s`, plain floats, cheap enough to call
every physics step for every vehicle). Turbulence is not evaluated here: it is JSBSim's own
(Milspec or Tustin), and the field only carries its settings (`turbulence`), which the vehicle
hands to JSBSim. All velocities are air-mass velocities (where the air goes), metres per second.

Files are TOML, read by the project's one loader (`etasmc_sitl.config`) into `WindTable` and
checked with `etasmc_sitl.validate` (`load_wind`). Their vectors are in the frame named by `frame`:
"ned" (north, east, down) or "paper" (the project's x east, y north, z up), converted with
`etasmc_sitl.frames` only. Keys, all optional except where said:

    description = "..."
    frame = "ned" | "paper"
    [steady]      vel_m_s = [a, b, c]
    [gusts]       time_s = [t0, t1, ...] (strictly increasing), vel_m_s = [[a, b, c], ...],
                  interpolation = "linear" | "step"   (held at the ends)
    [fan]         position_m = [..], direction = [..] (normalized here), outlet_height_m = h
                  (the jet axis starts h metres above position_m), distance_m = [...] (from 0,
                  increasing), centre_speed_m_s = [...], half_width_m = [...]
    [turbulence]  model = "milspec" | "tustin", windspeed_at_20ft_m_s = w, severity = 0..7

The fan is an axisymmetric jet: at axial distance s along `direction` and radial distance r from
the axis, speed = U(s) exp(-ln 2 (r / b(s))^2), with the centre speed U and the half-width b
interpolated in the tables; past the last row U falls as 1/s and b grows with the last
slope (a far free jet); behind the fan (s <= 0) there is no wind.
"""

from __future__ import annotations

import bisect
import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from etasmc_sitl import validate
from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import ned_to_paper, paper_to_ned

_LN2 = math.log(2.0)
Vec3 = tuple[float, float, float]


class TurbulenceModel(enum.Enum):
    """JSBSim's turbulence models, valued by their `atmosphere/turb-type` code."""

    MILSPEC = 3
    TUSTIN = 4


class GustInterpolation(enum.Enum):
    LINEAR = "linear"
    STEP = "step"


def _finite_vec(v: Sequence[float]) -> bool:
    return len(v) == 3 and all(isinstance(x, float) and math.isfinite(x) for x in v)


@dataclass(frozen=True, slots=True)
class Turbulence:
    """Settings of JSBSim's turbulence (FGWinds): model, wind speed at 20 ft, severity index."""

    model: TurbulenceModel
    windspeed_at_20ft_m_s: float
    severity: int

    def __post_init__(self) -> None:
        if not (math.isfinite(self.windspeed_at_20ft_m_s) and 0.0 <= self.windspeed_at_20ft_m_s <= 50.0):
            raise ConfigError(f"turbulence windspeed_at_20ft_m_s {self.windspeed_at_20ft_m_s!r}: accepted 0..50")
        if not 0 <= self.severity <= 7:
            raise ConfigError(f"turbulence severity {self.severity!r}: accepted 0..7")


@dataclass(frozen=True, slots=True)
class GustTable:
    """Air-mass velocity versus time (NED), held constant before the first and after the last row."""

    time_s: tuple[float, ...]
    vel_ned_m_s: tuple[Vec3, ...]
    interpolation: GustInterpolation = GustInterpolation.LINEAR

    def __post_init__(self) -> None:
        if len(self.time_s) < 1 or len(self.time_s) != len(self.vel_ned_m_s):
            raise ConfigError(f"gusts: time_s has {len(self.time_s)} rows, vel_m_s {len(self.vel_ned_m_s)}; "
                              "accepted: the same number, at least one")
        if any(not (b > a) for a, b in zip(self.time_s, self.time_s[1:])):
            raise ConfigError(f"gusts: time_s {list(self.time_s)} must be strictly increasing")
        if not all(math.isfinite(t) for t in self.time_s) or not all(_finite_vec(v) for v in self.vel_ned_m_s):
            raise ConfigError("gusts: time_s and vel_m_s must be finite numbers")

    def at(self, t_s: float) -> Vec3:
        ts = self.time_s
        i = bisect.bisect_right(ts, t_s)
        if i == 0:
            return self.vel_ned_m_s[0]
        if i == len(ts) or self.interpolation is GustInterpolation.STEP:
            return self.vel_ned_m_s[i - 1]
        a, b = self.vel_ned_m_s[i - 1], self.vel_ned_m_s[i]
        f = (t_s - ts[i - 1]) / (ts[i] - ts[i - 1])
        return (a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2]))


@dataclass(frozen=True, slots=True)
class FanJet:
    """A fan's decaying round jet (see the module docstring), in NED."""

    origin_ned_m: Vec3
    direction_ned: Vec3
    distance_m: tuple[float, ...]
    centre_speed_m_s: tuple[float, ...]
    half_width_m: tuple[float, ...]

    def __post_init__(self) -> None:
        n = len(self.distance_m)
        if n < 2 or len(self.centre_speed_m_s) != n or len(self.half_width_m) != n:
            raise ConfigError(f"fan: distance_m, centre_speed_m_s, half_width_m need the same length >= 2; got "
                              f"{n}, {len(self.centre_speed_m_s)}, {len(self.half_width_m)}")
        if self.distance_m[0] != 0.0 or any(not (b > a) for a, b in zip(self.distance_m, self.distance_m[1:])):
            raise ConfigError(f"fan: distance_m {list(self.distance_m)} must start at 0 and increase")
        if any(not (math.isfinite(u) and u >= 0.0) for u in self.centre_speed_m_s):
            raise ConfigError(f"fan: centre_speed_m_s {list(self.centre_speed_m_s)} must be finite and >= 0")
        if any(not (math.isfinite(b) and b > 0.0) for b in self.half_width_m):
            raise ConfigError(f"fan: half_width_m {list(self.half_width_m)} must be finite and > 0")
        if not _finite_vec(self.origin_ned_m):
            raise ConfigError(f"fan: position {self.origin_ned_m!r} must be three finite numbers")
        norm = math.sqrt(sum(c * c for c in self.direction_ned))
        if not math.isfinite(norm) or abs(norm - 1.0) > 1e-9:
            raise ConfigError(f"fan: direction {self.direction_ned!r} must be a unit vector")

    def centre_and_width(self, s_m: float) -> tuple[float, float]:
        """Centre-line speed and half-width at axial distance s_m >= 0."""
        ds, us, bs = self.distance_m, self.centre_speed_m_s, self.half_width_m
        i = bisect.bisect_right(ds, s_m)
        if i >= len(ds):
            slope = (bs[-1] - bs[-2]) / (ds[-1] - ds[-2])
            return us[-1] * ds[-1] / s_m, bs[-1] + slope * (s_m - ds[-1])
        f = (s_m - ds[i - 1]) / (ds[i] - ds[i - 1])
        return us[i - 1] + f * (us[i] - us[i - 1]), bs[i - 1] + f * (bs[i] - bs[i - 1])

    def at(self, pos_ned_m: Sequence[float]) -> Vec3:
        o, d = self.origin_ned_m, self.direction_ned
        rx, ry, rz = pos_ned_m[0] - o[0], pos_ned_m[1] - o[1], pos_ned_m[2] - o[2]
        s = rx * d[0] + ry * d[1] + rz * d[2]
        if s <= 0.0:
            return (0.0, 0.0, 0.0)
        r2 = max(rx * rx + ry * ry + rz * rz - s * s, 0.0)
        u_c, b = self.centre_and_width(s)
        u = u_c * math.exp(-_LN2 * r2 / (b * b))
        return (u * d[0], u * d[1], u * d[2])


@dataclass(frozen=True, slots=True)
class WindField:
    """Steady + gusts(t) + fan(position), NED air-mass velocity; plus JSBSim turbulence settings."""

    steady_ned_m_s: Vec3 = (0.0, 0.0, 0.0)
    gusts: GustTable | None = None
    fan: FanJet | None = None
    turbulence: Turbulence | None = None
    description: str = ""
    source: str = field(default="", compare=False)

    def __post_init__(self) -> None:
        if not _finite_vec(self.steady_ned_m_s):
            raise ConfigError(f"steady wind {self.steady_ned_m_s!r} must be three finite numbers")

    @property
    def is_uniform_steady(self) -> bool:
        """True when the wind is the same everywhere and always (set once, not every step)."""
        return self.gusts is None and self.fan is None

    def wind_ned_m_s(self, t_s: float, pos_ned_m: Sequence[float]) -> Vec3:
        """Air-mass velocity (north, east, down), m/s, at time t_s and local NED position."""
        n, e, d = self.steady_ned_m_s
        if self.gusts is not None:
            g = self.gusts.at(t_s)
            n, e, d = n + g[0], e + g[1], d + g[2]
        if self.fan is not None:
            f = self.fan.at(pos_ned_m)
            n, e, d = n + f[0], e + f[1], d + f[2]
        return (n, e, d)


CALM = WindField(description="calm")


def sample_paper_grid(wind: WindField, points_m: Sequence[Sequence[float]], t_s: float = 0.0) -> np.ndarray:
    """The air-mass velocity of `wind` at time t_s at each point, both in the paper frame (x east, y north,
    z up): (N, 3) m/s for N points (N, 3) m. What a wind map holds (runlog.windmap); turbulence, JSBSim's own,
    is not in it."""
    pts = np.asarray(points_m, dtype=float).reshape(-1, 3)
    ned = paper_to_ned(pts)
    out = np.array([wind.wind_ned_m_s(t_s, p) for p in ned.tolist()], dtype=float).reshape(-1, 3)
    return ned_to_paper(out)


# ----------------------------------------------------------------- the file format
# A wind table as written in its TOML file (vectors in the file's `frame`), read by the project's one
# loader (`etasmc_sitl.config.build`: unknown keys and missing required keys are refused with the
# file, the table and the keys accepted) and checked with `etasmc_sitl.validate`; `load_wind` then
# turns it into the NED `WindField` above. Errors read "wind table <file> [<table>]: <key> = <value>:
# <what is accepted>".

def _vec3(name: str, value: object) -> Vec3:
    a = validate.array(name, value, (3,))
    return (float(a[0]), float(a[1]), float(a[2]))


def _row(name: str, value: object, *, positive: bool = False, nonnegative: bool = False) -> tuple[float, ...]:
    a = validate.array(name, value, (None,), positive_entries=positive, nonnegative=nonnegative)
    if a.size == 0:
        raise ConfigError(f"{name} = {value!r}: expected a non-empty list of finite numbers")
    return tuple(float(x) for x in a)


@dataclass(frozen=True, slots=True)
class SteadySection:
    vel_m_s: Vec3

    def __post_init__(self) -> None:
        object.__setattr__(self, "vel_m_s", _vec3("vel_m_s", self.vel_m_s))


@dataclass(frozen=True, slots=True)
class GustSection:
    time_s: tuple[float, ...]
    vel_m_s: tuple[Vec3, ...]
    interpolation: str = GustInterpolation.LINEAR.value

    def __post_init__(self) -> None:
        object.__setattr__(self, "time_s", _row("time_s", self.time_s))
        if not isinstance(self.vel_m_s, (list, tuple)) or not self.vel_m_s:
            raise ConfigError(f"vel_m_s = {self.vel_m_s!r}: expected a list of [a, b, c] rows")
        object.__setattr__(self, "vel_m_s", tuple(_vec3(f"vel_m_s[{i}]", v) for i, v in enumerate(self.vel_m_s)))
        validate.choice("interpolation", self.interpolation, [m.value for m in GustInterpolation])


@dataclass(frozen=True, slots=True)
class FanSection:
    position_m: Vec3
    direction: Vec3
    distance_m: tuple[float, ...]
    centre_speed_m_s: tuple[float, ...]
    half_width_m: tuple[float, ...]
    outlet_height_m: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position_m", _vec3("position_m", self.position_m))
        object.__setattr__(self, "direction", _vec3("direction", self.direction))
        if math.sqrt(sum(c * c for c in self.direction)) < 1e-9:
            raise ConfigError(f"direction = {list(self.direction)!r}: expected a non-zero vector")
        object.__setattr__(self, "distance_m", _row("distance_m", self.distance_m, nonnegative=True))
        object.__setattr__(self, "centre_speed_m_s", _row("centre_speed_m_s", self.centre_speed_m_s, nonnegative=True))
        object.__setattr__(self, "half_width_m", _row("half_width_m", self.half_width_m, positive=True))
        v = validate.number("outlet_height_m", self.outlet_height_m)
        if not math.isfinite(v):
            raise ConfigError(f"outlet_height_m = {self.outlet_height_m!r}: expected a finite number")
        object.__setattr__(self, "outlet_height_m", v)


@dataclass(frozen=True, slots=True)
class TurbulenceSection:
    model: str
    windspeed_at_20ft_m_s: float
    severity: int

    def __post_init__(self) -> None:
        validate.choice("model", self.model, [m.name.lower() for m in TurbulenceModel])
        w = validate.in_range("windspeed_at_20ft_m_s", self.windspeed_at_20ft_m_s, 0.0, 50.0,
                              lo_open=False, hi_open=False)
        object.__setattr__(self, "windspeed_at_20ft_m_s", w)
        validate.integer("severity", self.severity, 0, 7)


@dataclass(frozen=True, slots=True)
class WindTable:
    """A wind table file's content, as written."""

    description: str = ""
    frame: str = "ned"
    steady: SteadySection | None = None
    gusts: GustSection | None = None
    fan: FanSection | None = None
    turbulence: TurbulenceSection | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.description, str):
            raise ConfigError(f"description = {self.description!r}: expected a string")
        validate.choice("frame", self.frame, _FRAMES)

    def to_field(self, source: str = "") -> WindField:
        """The NED wind field this table describes."""
        def to_ned(xs: Vec3) -> Vec3:
            a = paper_to_ned(np.array(xs)) if self.frame == "paper" else np.array(xs)
            return (float(a[0]), float(a[1]), float(a[2]))

        steady = to_ned(self.steady.vel_m_s) if self.steady is not None else (0.0, 0.0, 0.0)
        gusts = fan = turbulence = None
        if self.gusts is not None:
            g = self.gusts
            gusts = GustTable(g.time_s, tuple(to_ned(v) for v in g.vel_m_s), GustInterpolation(g.interpolation))
        if self.fan is not None:
            f = self.fan
            pos = to_ned(f.position_m)
            direction = to_ned(f.direction)
            norm = math.sqrt(sum(c * c for c in direction))
            fan = FanJet(origin_ned_m=(pos[0], pos[1], pos[2] - f.outlet_height_m),
                         direction_ned=(direction[0] / norm, direction[1] / norm, direction[2] / norm),
                         distance_m=f.distance_m, centre_speed_m_s=f.centre_speed_m_s, half_width_m=f.half_width_m)
        if self.turbulence is not None:
            t = self.turbulence
            turbulence = Turbulence(TurbulenceModel[t.model.upper()], t.windspeed_at_20ft_m_s, t.severity)
        return WindField(steady, gusts, fan, turbulence, self.description, source)


_FRAMES = ("ned", "paper")


def load_wind(path: str | Path) -> WindField:
    """Read a wind table (TOML). Malformed -> ConfigError naming the file, table, key, value and what is
    accepted."""
    p = Path(path)
    where = f"wind table {p}"
    raw = read_toml(p)
    table = build(WindTable, raw, where)
    try:
        return table.to_field(str(p))
    except ConfigError as exc:          # the tables' own checks (increasing rows, lengths): name the file
        raise ConfigError(f"{where}: {exc}") from None
