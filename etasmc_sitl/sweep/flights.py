"""The scenarios of a SITL study: what `[vary]` may change in the base mission, the grid, and how scenario i's
mission is drawn.

    wind = ["", "../aircraft/wind/fan.toml"]   # wind table per scenario ("" = calm; relative to the study)
    fan_outlet_speed_m_s = [0, 6, 12]          # or: the study's fan_table (default: the base mission's wind
    fan_outlet_diameter_m = [0.5, 1.0]         #   table) scaled by free-jet similarity (sweep.fanjet); 0 = calm
    alg37_D = [0.15, 0.3, 0.6]                 # Alg 37's assumed bound D (alg37.disturbance_bound)
    rate_hz = [20.0, 50.0]                     # the law's rate (law.rate_hz)
    tau = {min = 0.03, max = 0.08}             # the proposed law's event threshold
    loss = [0.0, 0.05]                         # datagram loss per direction (sim.loss)
    latency_ms = [0.0, 20.0]                   # one-way link latency (sim.latency_ms)
    proposed_beta = [0.5, 1.0]                 # the proposed law's tanh slope (proposed.beta)
    alg37_rho_b_fraction = [0.2, 0.5, 0.8]     # Alg 37's trigger: rho_b = fraction x (K1 - D) (alg37.rho_b_fraction)
    alg37_k1_factor = [1.5, 2.0]               # Alg 37's gain: K1 = factor x D (alg37.k1_factor)
    alg37_beta = [5.0, 10.0]                   # Alg 37's tanh slope (alg37.beta)
    jitter_ms = [0.0, 20.0]                    # link jitter: each datagram's latency +- U(jitter) (sim.jitter_ms)
    spawn_distance_m = {min = 0.3, max = 1.0}  # each follower spawns this far from its slot (per follower,
                                               # random direction in x-y, seeded per scenario)

`design = "grid"`: scenario i flies grid cell `i % cells` (repeat `i // cells`) of the list-valued dimensions;
ranges and `spawn_distance_m` are drawn per scenario from its seed. `design = "paired"`: the same, but the
list-valued dimensions (all of one length) are read side by side instead of crossed: cell k takes each list's
k-th value (so one law's k-th setting flies beside the other's, e.g. an equal-events front: tau for the
proposed law and rho_b_fraction for Alg 37 in one scenario). `design = "random"` draws every dimension per
scenario. Scenario i's seed is `scenario_seed(study seed, i)`.

`sim_seed = "scenario"` (a study key; default "mission") sets each scenario's simulator seed (`sim.seed`: JSBSim's
turbulence, the link's impairment draws) from the scenario's seed, so that repeats of a cell differ in those
draws as well as in their spawn points; "mission" keeps the base mission's seed for every scenario; "repeat" (grid
and paired designs) gives every cell of one repeat the same seed, that repeat's (`repeat_seed`).
`spawn_per = "repeat"` (default "scenario") draws the spawn points from the repeat's generator instead of the
scenario's: with `sim_seed = "repeat"` every cell of a repeat flies from the same spawn points in the same
turbulence, so two cells differ only in their dimensions (e.g. a fan's flight and its calm twin, the fan at
outlet speed 0: the wind-induced increase is then a difference of two flights that differ in the wind alone).

`[turbulence]` (a study table: model, windspeed_at_20ft_m_s, severity, as a wind table's) adds JSBSim's
turbulence to every flight's wind (the base mission's table, a scaled fan's, or calm air): the flight then flies
a table `<wind>_turbulence.toml` that `Flight.prepare` writes into its folder. JSBSim's random stream is seeded
from the simulator's seed, so with `sim_seed = "scenario"` every repeat meets its own turbulence.

A scenario with a scaled fan table carries the table's text (`Flight.wind_table`); its mission names the file
(`fan_12ms_1m.toml`) but only `Flight.prepare(folder)` writes it, into the flight's folder, and returns the
mission that flies it.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import tomllib

from etasmc_sitl.config import build, dump_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.plant.wind import TurbulenceSection, WindTable
from etasmc_sitl.sweep.fanjet import BaseFan, scaled_table_text, table_name
from etasmc_sitl.sweep.protocol import scenario_seed
from etasmc_sitl.sweep.values import Choice, Dimension, dimension

DESIGNS = ("grid", "paired", "random")
SIM_SEEDS = ("mission", "scenario", "repeat")   # where each scenario's sim.seed comes from
SPAWN_DRAWS = ("scenario", "repeat")            # whose generator draws each scenario's spawn points
REPEAT_SEED_OFFSET = 1 << 40                    # repeat r's seed is scenario_seed(study seed, offset + r): no scenario's
# numeric dimensions: key -> (mission path, lower bound, lower bound open, upper bound, upper bound open)
NUMERIC_DIMENSIONS: dict[str, tuple[tuple[str, str], float, bool, float, bool]] = {
    "alg37_D": (("alg37", "disturbance_bound"), 0.0, True, math.inf, False),
    "rate_hz": (("law", "rate_hz"), 0.0, True, 200.0, False),
    "tau": (("proposed", "tau"), 0.0, True, math.inf, False),
    "loss": (("sim", "loss"), 0.0, False, 1.0, True),
    "latency_ms": (("sim", "latency_ms"), 0.0, False, math.inf, False),
    # appended after the first five so that the studies written before them draw exactly as they did
    "proposed_beta": (("proposed", "beta"), 0.0, True, math.inf, False),
    "alg37_rho_b_fraction": (("alg37", "rho_b_fraction"), 0.0, True, 1.0, True),
    "alg37_k1_factor": (("alg37", "k1_factor"), 1.0, True, math.inf, False),
    "alg37_beta": (("alg37", "beta"), 0.0, True, math.inf, False),
    "jitter_ms": (("sim", "jitter_ms"), 0.0, False, math.inf, False),
}
# the fan's outlet (sweep.fanjet): key -> (lower bound, lower bound open); the diameter's upper bound is the
# base fan's (2 x its outlet height), checked by SitlStudy once the base table is read
FAN_DIMENSIONS: dict[str, tuple[float, bool]] = {
    "fan_outlet_speed_m_s": (0.0, False),
    "fan_outlet_diameter_m": (0.0, True),
}


def build_mission(data: dict[str, Any], base_path: str) -> Mission:
    """A mission from a mapping of mission keys, read as the file `base_path` (relative paths against its folder)."""
    return build(Mission, {**data, "source": base_path}, base_path)


def wind_label(path: str) -> str:
    """The row's `wind`: "calm" for "", else the file's stem ("fan")."""
    return Path(path).stem if path else "calm"


@dataclass(frozen=True)
class SitlVary:
    """The `[vary]` table of a SITL study (wind files are resolved by `SitlStudy`, which knows their folder)."""

    wind: Any = None
    fan_outlet_speed_m_s: Any = None
    fan_outlet_diameter_m: Any = None
    alg37_D: Any = None
    rate_hz: Any = None
    tau: Any = None
    loss: Any = None
    latency_ms: Any = None
    proposed_beta: Any = None
    alg37_rho_b_fraction: Any = None
    alg37_k1_factor: Any = None
    alg37_beta: Any = None
    jitter_ms: Any = None
    spawn_distance_m: Any = None

    def __post_init__(self) -> None:
        if self.wind is not None:
            w = [self.wind] if isinstance(self.wind, str) else self.wind
            if not isinstance(w, list) or not w or not all(isinstance(v, str) for v in w):
                raise ConfigError(f"wind = {self.wind!r}: expected a wind table file, or a non-empty list of them "
                                  "(\"\" = calm air), relative to the study file")
            if len(set(w)) != len(w):
                raise ConfigError(f"wind = {self.wind!r}: a file is listed twice")
            object.__setattr__(self, "wind", Choice("wind", tuple(w)))
        for key, (lo, lo_open) in FAN_DIMENSIONS.items():
            v = getattr(self, key)
            if v is not None:
                if self.wind is not None:
                    raise ConfigError(f"[vary] {key} and wind both choose the wind table: give wind (files) or "
                                      "fan_outlet_speed_m_s / fan_outlet_diameter_m (a scaled fan), not both")
                object.__setattr__(self, key, dimension(key, v, lo=lo, lo_open=lo_open))
        for key, (_, lo, lo_open, hi, hi_open) in NUMERIC_DIMENSIONS.items():
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, dimension(key, v, lo=lo, lo_open=lo_open, hi=hi, hi_open=hi_open))
        if self.spawn_distance_m is not None:
            object.__setattr__(self, "spawn_distance_m", dimension("spawn_distance_m", self.spawn_distance_m, lo=0,
                                                                   hi=20.0))

    def dimensions(self) -> dict[str, Dimension | Choice]:
        """Every given dimension, in draw order (wind, the fan's, the numeric ones, spawn_distance_m)."""
        names = ("wind", *FAN_DIMENSIONS, *NUMERIC_DIMENSIONS, "spawn_distance_m")
        return {n: getattr(self, n) for n in names if getattr(self, n) is not None}


    @property
    def scales_fan(self) -> bool:
        """True when the wind is a fan scaled per scenario (either fan dimension given)."""
        return self.fan_outlet_speed_m_s is not None or self.fan_outlet_diameter_m is not None


@dataclass(frozen=True)
class Flight:
    index: int
    seed: int
    mission: Mission             # the base mission, changed by the scenario (see `prepare`)
    params: dict[str, Any]       # the row columns that describe the scenario
    # a scaled fan table: (file name, TOML text); the mission's sim.wind names the file, `prepare` writes it
    wind_table: tuple[str, str] | None = None

    def prepare(self, folder: str | Path) -> Mission:
        """The mission to fly from `folder` (created if need be): with a scaled fan table, the table written
        there and sim.wind pointing at it (absolute); otherwise `mission` itself."""
        if self.wind_table is None:
            return self.mission
        name, text = self.wind_table
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        path = (folder / name).resolve()
        path.write_text(text)
        return dataclasses.replace(self.mission, sim=dataclasses.replace(self.mission.sim, wind=str(path)))


@dataclass(frozen=True)
class FlightSpace:
    """The missions a SITL study draws from: its base mission (as loaded with [set] applied: `base_raw`; as
    built: `base`), its `[vary]` with the wind files resolved (`winds`, in the order of `vary.wind`), its design,
    seed, name and speed factor (the same for every flight); `fan`: the base fan table the fan dimensions scale
    (None without them)."""

    base_raw: dict[str, Any]
    base_path: str
    base: Mission
    vary: SitlVary
    winds: tuple[str, ...]
    design: str
    seed: int
    name: str
    speed: float
    fan: BaseFan | None = None
    sim_seed: str = "mission"    # "scenario": each scenario's sim.seed from its own seed (SIM_SEEDS)
    spawn_per: str = "scenario"  # "repeat": spawn points drawn per repeat, the same in every cell (SPAWN_DRAWS)
    turbulence: TurbulenceSection | None = None   # added to every flight's wind table (None: the tables as they are)

    def __post_init__(self) -> None:
        if not self.has_cells and "repeat" in (self.sim_seed, self.spawn_per):
            raise ConfigError(f"sim_seed = {self.sim_seed!r}, spawn_per = {self.spawn_per!r}: \"repeat\" needs "
                              "design = \"grid\" or \"paired\" (a random design has no repeats)")
        if self.design == "paired":
            lengths = {name: len(values) for name, values in self.grid_axes().items()}
            if len(set(lengths.values())) > 1:
                given = ", ".join(f"{k} ({n})" for k, n in lengths.items())
                raise ConfigError(f"design = \"paired\": the list-valued dimensions must have one length (cell k "
                                  f"takes each list's k-th value); given: {given}")

    @property
    def has_cells(self) -> bool:
        """True for the designs whose scenarios fly cells in turn (grid, paired)."""
        return self.design in ("grid", "paired")

    def grid_axes(self) -> dict[str, tuple]:
        """The list-valued dimensions with several values (grid and paired designs), in draw order; spawn
        distances and ranges are drawn per scenario instead."""
        if not self.has_cells:
            return {}
        out = {}
        for name, d in self.vary.dimensions().items():
            if name == "spawn_distance_m" or not d.varies:
                continue
            if isinstance(d, Choice) or d.values:
                out[name] = d.values
        return out

    def cells(self) -> list[dict[str, Any]]:
        """The cells in order: every combination of the axes (grid), or the axes read side by side (paired)."""
        axes = self.grid_axes()
        if self.design == "paired":
            return [dict(zip(axes, combo)) for combo in zip(*axes.values())] or [{}]
        return [dict(zip(axes, combo)) for combo in itertools.product(*axes.values())] or [{}]

    def _with_turbulence(self, data: dict[str, Any], wind_table: tuple[str, str] | None) -> tuple[str, str]:
        """The flight's wind table (a scaled fan's, the mission's file, or calm air) with the study's turbulence
        added, as (file name, TOML text); `data`'s sim.wind is set to the name."""
        sim = data.setdefault("sim", {})
        wind = sim.get("wind", "")
        if wind_table is not None:
            name, text = wind_table
            table = tomllib.loads(text)
        elif wind:
            path = Path(wind) if Path(wind).is_absolute() else Path(self.base_path).parent / wind
            name = path.name
            try:
                table = tomllib.loads(path.read_text())
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise ConfigError(f"sim.wind {wind!r}: the table that [turbulence] adds to does not load: {exc}") \
                    from None
        else:
            name, table = "calm.toml", {"description": "calm air", "frame": "ned"}
        if "turbulence" in table:
            raise ConfigError(f"[turbulence]: the wind table {name!r} has its own [turbulence]; give one or the "
                              "other")
        t = self.turbulence
        table["turbulence"] = {"model": t.model, "windspeed_at_20ft_m_s": t.windspeed_at_20ft_m_s,
                               "severity": t.severity}
        name = f"{Path(name).stem}_turbulence.toml"
        build(WindTable, table, f"wind table {name}").to_field(name)
        sim["wind"] = name
        return name, dump_toml(table, header=(
            f"wind table generated by etasmc-sitl sweep: {wind or 'calm air'} with the study's [turbulence] "
            f"(JSBSim {t.model}, {t.windspeed_at_20ft_m_s:g} m/s at 20 ft, severity {t.severity}; seeded by "
            "sim.seed)"))

    def repeat_seed(self, repeat: int) -> int:
        """The seed shared by every cell of repeat `repeat` (sim_seed / spawn_per = "repeat"): not any scenario's."""
        return scenario_seed(self.seed, REPEAT_SEED_OFFSET + int(repeat))

    def draw(self, index: int) -> Flight:
        """Scenario `index`: the base mission changed by the scenario's grid cell and draws.
        Draw order (fixed): wind, fan_outlet_speed_m_s, fan_outlet_diameter_m, alg37_D, rate_hz, tau, loss,
        latency_ms, proposed_beta, alg37_rho_b_fraction, alg37_k1_factor, alg37_beta, jitter_ms, then per follower
        the spawn distance and direction (or from the repeat's generator: spawn_per = "repeat"). A grid axis or a fixed value consumes no
        randomness."""
        seed = scenario_seed(self.seed, index)
        rng = np.random.default_rng(seed)
        cells = self.cells()
        cell_i = index % len(cells) if self.has_cells else -1
        cell = cells[cell_i] if self.has_cells else {}
        data = copy.deepcopy(self.base_raw)
        base = self.base
        v = self.vary
        values: dict[str, Any] = {}
        if v.wind is not None:
            label = cell["wind"] if "wind" in cell else v.wind.sample(rng)
            values["wind"] = self.winds[v.wind.values.index(label)]
            data.setdefault("sim", {})["wind"] = values["wind"]
        wind_table = None
        if v.scales_fan:
            fan = self.fan
            if fan is None:
                raise ConfigError("[vary] fan_outlet_*: no base fan table (the study's fan_table)")
            outlet = {}
            for key, default in (("fan_outlet_speed_m_s", fan.outlet_speed_m_s),
                                 ("fan_outlet_diameter_m", fan.outlet_diameter_m)):
                dim = getattr(v, key)
                outlet[key] = default if dim is None else float(cell[key]) if key in cell else float(dim.sample(rng))
            speed_m_s, diameter_m = outlet["fan_outlet_speed_m_s"], outlet["fan_outlet_diameter_m"]
            if speed_m_s == 0.0:
                data.setdefault("sim", {})["wind"] = ""
            else:
                name = table_name(fan, speed_m_s, diameter_m) + ".toml"
                wind_table = (name, scaled_table_text(fan, speed_m_s, diameter_m))
                data.setdefault("sim", {})["wind"] = name
        if self.turbulence is not None:
            wind_table = self._with_turbulence(data, wind_table)
        for key, (path, *_bounds) in NUMERIC_DIMENSIONS.items():
            dim = getattr(v, key)
            if dim is None:
                continue
            values[key] = float(cell[key]) if key in cell else dim.sample(rng)
            data.setdefault(path[0], {})[path[1]] = values[key]
        n = base.n_followers
        x0 = np.asarray(base.sequence.leader_start, float)
        slots = x0[None, :2] - np.asarray(base.formation.delta, float)[:, :2]
        repeat = index // len(cells) if cell_i >= 0 else 0
        if v.spawn_distance_m is not None:
            spawn_rng = rng if self.spawn_per == "scenario" else np.random.default_rng(self.repeat_seed(repeat))
            dist = v.spawn_distance_m.sample_many(spawn_rng, n)
            ang = spawn_rng.uniform(0.0, 2 * math.pi, n)
            spawn = slots + dist[:, None] * np.stack((np.cos(ang), np.sin(ang)), axis=-1)
            data.setdefault("sim", {})["spawn"] = [[float(a), float(b)] for a, b in spawn]
        if self.sim_seed != "mission":
            own = seed if self.sim_seed == "scenario" else self.repeat_seed(repeat)
            data.setdefault("sim", {})["seed"] = own & 0x7FFFFFFF       # sim.seed accepts [0, 2**31 - 1]
        data["name"] = f"{self.name}-s{index:05d}"
        mission = build_mission(data, self.base_path)
        spawn_now = np.asarray(mission.sim.spawn, float) if mission.sim.spawn else None
        wind_path = mission.resolve(mission.sim.wind)
        if mission.sim.aircraft == "kinematic" and wind_path is not None:
            raise ConfigError(f"wind {mission.sim.wind!r} with aircraft 'kinematic': the kinematic stand-in has no "
                              "drag; use qav250 or F450, or calm air")
        if wind_path is not None and wind_table is None and not wind_path.is_file():
            raise ConfigError(f"sim.wind {mission.sim.wind!r}: no such file ({wind_path})")
        params = {
            "scenario": index, "seed": seed, "cell": cell_i, "repeat": repeat,
            "n_followers": n, "wind": wind_label(mission.sim.wind),
            "spawn_distance_m": (float(np.mean(np.linalg.norm(spawn_now - slots, axis=-1)))
                                 if spawn_now is not None else math.nan),
            "alg37_D": float(mission.alg37.disturbance_bound), "rate_hz": float(mission.law.rate_hz),
            "tau": float(mission.proposed.tau), "loss": float(mission.sim.loss),
            "latency_ms": float(mission.sim.latency_ms), "speed": float(self.speed),
            "aircraft": mission.sim.aircraft,
            # not columns of the rows (runlog.dictionary.SITL_PARAMS): analysis.sitl_fronts re-draws them
            "proposed_beta": float(mission.proposed.beta), "alg37_rho_b_fraction": float(mission.alg37.rho_b_fraction),
            "alg37_k1_factor": float(mission.alg37.k1_factor), "alg37_beta": float(mission.alg37.beta),
            "alg37_rho_b": float(mission.alg37.rho_b), "sim_seed": int(mission.sim.seed),
            "jitter_ms": float(mission.sim.jitter_ms),
        }
        return Flight(index, seed, mission, params, wind_table)
