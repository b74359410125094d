"""The wind map of a SITL flight, `wind-ALG.csv`: the wind of the simulator's wind field at the points of a
regular grid at the flight's height, in the paper frame.

The simulator writes it once, when it opens (`etasmc-sitl sim --wind-map FILE`, with `--wind-map-area` and
`--wind-map-heights-m`; `fly` asks for it over the flight's area whenever the mission has a wind table), from the
plant's own wind field (`etasmc_sitl.plant.wind.sample_paper_grid`); the reports read it (the flight report's
top-down view draws it), so that no report reads a wind table or copies the plant's wind model.

Columns (runlog.dictionary, docs/records.md): `point_x_m`, `point_y_m`, `point_z_m`, the point in the paper frame
(x east, y north, z up; the origin is the simulator's reference, as in the spawn file), then the air-mass velocity
there, `wind_x_m_s`, `wind_y_m_s`, `wind_z_m_s` (paper frame) and its norm `wind_speed_m_s`. Rows run through x
fastest, then y, then z. The wind is sampled at vehicle time 0: the steady wind, the fan's jet and the gusts'
first value; JSBSim's turbulence is not in it.

Standard library only, but for the reader (pandas, imported when called): the simulator writes the file.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from etasmc_sitl.errors import ConfigError, RecordError
from etasmc_sitl.runlog import dictionary

if TYPE_CHECKING:
    import numpy as np
    import pandas as pd

COLUMNS = dictionary.columns(dictionary.WIND_MAP)
STEP_M = 0.1              # the grid's spacing
MARGIN_M = 1.5            # how far beyond the flight's points `grid_around` reaches
MAX_POINTS = 250_000      # a larger grid is refused (a typo in an area, not a wish for a 25 MB file)
DEFAULT_HEIGHTS_M = (0.5, 1.0, 1.5, 2.0, 2.5)   # the simulator's, when it is not told the flight's height


@dataclass(frozen=True)
class WindMapGrid:
    """The points of a wind map: x from x_m[0] to x_m[1] and y from y_m[0] to y_m[1] every `step_m` (both ends
    included), at each of `heights_m` (paper frame, metres)."""

    x_m: tuple[float, float]
    y_m: tuple[float, float]
    heights_m: tuple[float, ...]
    step_m: float = STEP_M

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("x", self.x_m), ("y", self.y_m)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ConfigError(f"wind map area: {name} from {lo!r} to {hi!r}; expected finite numbers, min < max")
        if not self.heights_m or not all(math.isfinite(z) for z in self.heights_m):
            raise ConfigError(f"wind map heights {self.heights_m!r}: expected one or more finite numbers (m, z up)")
        if not (math.isfinite(self.step_m) and self.step_m > 0):
            raise ConfigError(f"wind map step {self.step_m!r}: expected a number > 0 (m)")
        n = len(self._axis(self.x_m)) * len(self._axis(self.y_m)) * len(self.heights_m)
        if n > MAX_POINTS:
            raise ConfigError(f"wind map of {n} points (area {self.x_m} x {self.y_m} m, {len(self.heights_m)} "
                              f"heights, every {self.step_m:g} m): at most {MAX_POINTS} accepted")

    def _axis(self, span: tuple[float, float]) -> list[float]:
        count = int(math.floor((span[1] - span[0]) / self.step_m + 1e-9)) + 1
        return [span[0] + k * self.step_m for k in range(count)]

    def points(self) -> list[tuple[float, float, float]]:
        """Every point, x fastest, then y, then z."""
        xs, ys = self._axis(self.x_m), self._axis(self.y_m)
        return [(x, y, z) for z in self.heights_m for y in ys for x in xs]

    def flags(self) -> list[str]:
        """The simulator's command-line flags that ask for this grid (`parse_area`, `parse_heights` read them),
        as FLAG=VALUE: a value may start with a minus sign."""
        area = (*self.x_m, *self.y_m)
        return ["--wind-map-area=" + ",".join(repr(float(v)) for v in area),
                "--wind-map-heights-m=" + ",".join(repr(float(z)) for z in self.heights_m)]


def _numbers(flag: str, text: str, what: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"{flag} = {text!r}: expected {what}") from None
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{flag} = {text!r}: expected {what}")
    return values


def parse_area(text: str) -> tuple[tuple[float, float], tuple[float, float]]:
    """--wind-map-area XMIN,XMAX,YMIN,YMAX (paper frame, m) -> ((xmin, xmax), (ymin, ymax))."""
    what = "XMIN,XMAX,YMIN,YMAX (four numbers, metres, paper frame, min < max)"
    v = _numbers("--wind-map-area", text, what)
    if len(v) != 4 or not (v[0] < v[1] and v[2] < v[3]):
        raise ConfigError(f"--wind-map-area = {text!r}: expected {what}")
    return (v[0], v[1]), (v[2], v[3])


def parse_heights(text: str) -> tuple[float, ...]:
    """--wind-map-heights-m Z[,Z...] (m, z up) -> the heights, sorted, each once."""
    return tuple(sorted(set(_numbers("--wind-map-heights-m", text, "one or more heights Z,Z,... (metres, z up)"))))


def grid_around(points_xy: Iterable[Sequence[float]], heights_m: Iterable[float], *,
                margin_m: float = MARGIN_M, step_m: float = STEP_M) -> WindMapGrid:
    """The grid over the box of `points_xy` (paper frame) widened by `margin_m`, at `heights_m`."""
    pts = [(float(p[0]), float(p[1])) for p in points_xy]
    if not pts:
        raise ConfigError("a wind map needs at least one point to cover")
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    return WindMapGrid((min(xs) - margin_m, max(xs) + margin_m), (min(ys) - margin_m, max(ys) + margin_m),
                       tuple(sorted({float(z) for z in heights_m})), step_m)


def wind_map_path(run_dir: Path, algorithm: str) -> Path:
    """Where a flight's wind map is in its run folder."""
    return Path(run_dir) / f"wind-{algorithm}.csv"


def write_wind_map(path: Path, points: Sequence[Sequence[float]], winds: Sequence[Sequence[float]]) -> Path:
    """The file: one row per point (paper frame, m) with the wind there (paper frame, m/s). Written whole to a
    temporary name, then renamed: a reader never sees half a map."""
    if len(points) != len(winds):
        raise RecordError(f"wind map: {len(points)} points but {len(winds)} winds")
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with tmp.open("w", newline="") as fh:
            out = csv.writer(fh)
            out.writerow(COLUMNS)
            for p, w in zip(points, winds):
                speed = math.sqrt(w[0] * w[0] + w[1] * w[1] + w[2] * w[2])
                out.writerow([f"{v + 0.0:.6g}" for v in (*p[:3], *w[:3], speed)])     # + 0.0: no "-0"
        tmp.replace(path)
    except OSError as exc:
        raise ConfigError(f"wind map {path}: cannot be written ({exc.strerror}); expected a file in an existing, "
                          "writable directory") from None
    return path


def read_wind_map(path: Path) -> pd.DataFrame | None:
    """The map as a frame (COLUMNS), or None when the file is absent (a run without wind, an older run, a real
    flight); RecordError for a file whose columns are not a wind map's."""
    import pandas as pd

    path = Path(path)
    if not path.is_file():
        return None
    df = pd.read_csv(path)
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise RecordError(f"{path}: not a wind map (missing {', '.join(missing)}; expected {', '.join(COLUMNS)})")
    return df


@dataclass(frozen=True)
class WindSlice:
    """The map at one height as 2-D arrays on its (y, x) grid, for a contour plot."""

    z_m: float
    x_m: np.ndarray           # (ny, nx)
    y_m: np.ndarray
    wind_x_m_s: np.ndarray
    wind_y_m_s: np.ndarray
    speed_m_s: np.ndarray


def at_height(wind_map: pd.DataFrame, z_m: float) -> WindSlice:
    """The map's layer nearest to height z_m."""
    import numpy as np

    heights = np.unique(wind_map["point_z_m"].to_numpy(float))
    z = float(heights[np.argmin(np.abs(heights - z_m))])
    layer = wind_map[wind_map["point_z_m"] == z].sort_values(["point_y_m", "point_x_m"], kind="stable")
    xs, ys = np.unique(layer["point_x_m"].to_numpy(float)), np.unique(layer["point_y_m"].to_numpy(float))
    if len(layer) != xs.size * ys.size:
        raise RecordError(f"wind map layer z = {z:g} m: {len(layer)} rows are not a {ys.size} x {xs.size} grid")

    def grid(col: str) -> np.ndarray:
        return layer[col].to_numpy(float).reshape(ys.size, xs.size)

    gx, gy = np.meshgrid(xs, ys)
    return WindSlice(z, gx, gy, grid("wind_x_m_s"), grid("wind_y_m_s"), grid("wind_speed_m_s"))
