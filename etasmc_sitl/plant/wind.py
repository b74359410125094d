"""Wind as tables in files: steady wind, a time table of gusts, a fan's decaying jet, JSBSim turbulence.

A `WindField` is the sum of a steady air-mass velocity, a gust time table and an optional fan jet,
evaluated at a time and a local NED position (`wind_ned_m_s`, plain floats, cheap enough to call
every physics step for every vehicle). Turbulence is not evaluated here: it is JSBSim's own
(Milspec or Tustin), and the field only carries its settings (`turbulence`), which the vehicle
hands to JSBSim. All velocities are air-mass velocities (where the air goes), metres per second.

Files are TOML (`load_wind`). Their vectors are in the frame named by `frame`: "ned" (north,
east, down) or "paper" (the project's x east, y north, z up), converted with `etasmc_sitl.frames`
only. Keys, all optional except where said:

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
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.frames import paper_to_ned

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

_TOP_KEYS = {"description", "frame", "steady", "gusts", "fan", "turbulence"}
_FRAMES = ("ned", "paper")


def _err(path: Path, key: str, value: object, accepted: str) -> ConfigError:
    return ConfigError(f"wind table {path}: {key} = {value!r} is not accepted; accepted: {accepted}")


def _check_keys(path: Path, section: str, table: object, allowed: set[str], required: set[str]) -> dict:
    if not isinstance(table, dict):
        raise _err(path, section, table, "a table")
    for k in table:
        if k not in allowed:
            raise _err(path, f"{section}.{k}", table[k], f"keys {sorted(allowed)}")
    for k in required:
        if k not in table:
            raise _err(path, f"{section}.{k}", None, "a value (the key is required)")
    return table


def _number(path: Path, key: str, v: object) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise _err(path, key, v, "a finite number")
    return float(v)


def _vec(path: Path, key: str, v: object, to_ned) -> Vec3:
    if not isinstance(v, list) or len(v) != 3:
        raise _err(path, key, v, "a list of three finite numbers")
    xs = [_number(path, key, x) for x in v]
    return to_ned(xs)


def _numbers(path: Path, key: str, v: object) -> tuple[float, ...]:
    if not isinstance(v, list) or not v:
        raise _err(path, key, v, "a non-empty list of finite numbers")
    return tuple(_number(path, key, x) for x in v)


def load_wind(path: str | Path) -> WindField:
    """Read a wind table (TOML). Malformed -> ConfigError naming the file, key, value and what is accepted."""
    p = Path(path)
    try:
        raw = tomllib.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"wind table {p}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"wind table {p}: not valid TOML ({exc})") from None
    _check_keys(p, "(top level)", raw, _TOP_KEYS, set())
    frame = raw.get("frame", "ned")
    if frame not in _FRAMES:
        raise _err(p, "frame", frame, '"ned" or "paper"')

    def to_ned(xs: list[float]) -> Vec3:
        a = paper_to_ned(np.array(xs)) if frame == "paper" else np.array(xs)
        return (float(a[0]), float(a[1]), float(a[2]))

    description = raw.get("description", "")
    if not isinstance(description, str):
        raise _err(p, "description", description, "a string")

    steady: Vec3 = (0.0, 0.0, 0.0)
    if "steady" in raw:
        t = _check_keys(p, "steady", raw["steady"], {"vel_m_s"}, {"vel_m_s"})
        steady = _vec(p, "steady.vel_m_s", t["vel_m_s"], to_ned)

    gusts = None
    if "gusts" in raw:
        t = _check_keys(p, "gusts", raw["gusts"], {"time_s", "vel_m_s", "interpolation"}, {"time_s", "vel_m_s"})
        times = _numbers(p, "gusts.time_s", t["time_s"])
        if not isinstance(t["vel_m_s"], list):
            raise _err(p, "gusts.vel_m_s", t["vel_m_s"], "a list of [a, b, c] rows")
        vels = tuple(_vec(p, "gusts.vel_m_s", row, to_ned) for row in t["vel_m_s"])
        interp = t.get("interpolation", "linear")
        try:
            mode = GustInterpolation(interp)
        except ValueError:
            raise _err(p, "gusts.interpolation", interp, '"linear" or "step"') from None
        try:
            gusts = GustTable(times, vels, mode)
        except ConfigError as exc:
            raise ConfigError(f"wind table {p}: {exc}") from None

    fan = None
    if "fan" in raw:
        keys = {"position_m", "direction", "outlet_height_m", "distance_m", "centre_speed_m_s", "half_width_m"}
        t = _check_keys(p, "fan", raw["fan"], keys, keys - {"outlet_height_m"})
        pos = _vec(p, "fan.position_m", t["position_m"], to_ned)
        h = _number(p, "fan.outlet_height_m", t.get("outlet_height_m", 0.0))
        direction = _vec(p, "fan.direction", t["direction"], to_ned)
        norm = math.sqrt(sum(c * c for c in direction))
        if norm < 1e-9:
            raise _err(p, "fan.direction", t["direction"], "a non-zero vector")
        try:
            fan = FanJet(
                origin_ned_m=(pos[0], pos[1], pos[2] - h),
                direction_ned=(direction[0] / norm, direction[1] / norm, direction[2] / norm),
                distance_m=_numbers(p, "fan.distance_m", t["distance_m"]),
                centre_speed_m_s=_numbers(p, "fan.centre_speed_m_s", t["centre_speed_m_s"]),
                half_width_m=_numbers(p, "fan.half_width_m", t["half_width_m"]),
            )
        except ConfigError as exc:
            raise ConfigError(f"wind table {p}: {exc}") from None

    turbulence = None
    if "turbulence" in raw:
        keys = {"model", "windspeed_at_20ft_m_s", "severity"}
        t = _check_keys(p, "turbulence", raw["turbulence"], keys, keys)
        model_name = t["model"]
        models = {m.name.lower(): m for m in TurbulenceModel}
        if model_name not in models:
            raise _err(p, "turbulence.model", model_name, '"milspec" or "tustin"')
        sev = t["severity"]
        if isinstance(sev, bool) or not isinstance(sev, int) or not 0 <= sev <= 7:
            raise _err(p, "turbulence.severity", sev, "a whole number 0..7")
        w = _number(p, "turbulence.windspeed_at_20ft_m_s", t["windspeed_at_20ft_m_s"])
        if not 0.0 <= w <= 50.0:
            raise _err(p, "turbulence.windspeed_at_20ft_m_s", w, "0..50")
        turbulence = Turbulence(models[model_name], w, sev)

    return WindField(steady, gusts, fan, turbulence, description, str(p))
