"""The SITL study kind (`mode = "sitl"`): each scenario is one task that flies one mission on its own simulator
and its own ports.

A SITL study names a base mission, fixed changes to it (`[set]`, any mission key), the speed factor, the
algorithms, and under `[vary]` the mission parameters that change per scenario (`sweep.flights`). One scenario
= one task = one chunk (`s00003`): its flights land in `OUT/flights/s00003/`, its rows in
`OUT/rows/part-s00003.parquet` (`sweep.fly`). Every scenario's mission is built and checked when the study
loads, before anything flies. See missions/study_sitl.toml and docs/sweep.md.

`[vary] fan_outlet_speed_m_s` / `fan_outlet_diameter_m` scale a base fan table (`fan_table`, default: the base
mission's own wind table) per scenario (`sweep.fanjet`); `independent_flights = true` flies each algorithm of a
scenario on its own (`flights/s00003/<algorithm>/`), so that one law's failed flight does not leave the next
unflown. See missions/study_fan.toml.
"""

from __future__ import annotations

import copy
import hashlib
import json
import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import pandas as pd

from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.fleet.mission import Mission
from etasmc_sitl.plant.wind import TurbulenceSection
from etasmc_sitl.runlog.sweep import BASE_MISSION
from etasmc_sitl.sweep.fanjet import BaseFan, check_outlet, load_base_fan
from etasmc_sitl.sweep.flights import DESIGNS, SIM_SEEDS, SPAWN_DRAWS, Flight, FlightSpace, SitlVary, build_mission
from etasmc_sitl.sweep.fly import fly_scenario
from etasmc_sitl.sweep.protocol import Chunk
from etasmc_sitl.sweep.values import algorithm_list
from etasmc_sitl.validate import choice, in_range, integer

MISSION_KEYS = ("name, algorithms, graph, formation, law, sequence, sim, frame, safety, fan_zone, proposed, alg37, "
                "alg27, description")


CLOCKS = ("lockstep", "realtime")           # a study's clock: fly_all's default (lockstep) or --realtime


@dataclass(frozen=True)
class SitlStudy:
    """A SITL study (implements `sweep.protocol.Study`)."""

    mode: ClassVar[str] = "sitl"
    retryable: ClassVar[bool] = True            # a flight that did not complete is a row; --retry-failed flies it

    mission: str                                   # the base mission file (relative to the study file)
    name: str = "sitl-study"
    description: str = ""
    algorithms: list[str] | None = None            # default: the mission's own
    design: str = "grid"
    scenarios: int | None = None                   # random: how many; grid: optional check (cells x repeats)
    repeats: int = 1                               # grid, paired: every cell this many times
    seed: int = 0
    sim_seed: str = "mission"                      # "scenario": each scenario's sim.seed from its seed; "repeat":
                                                   # one per repeat, shared by its cells (sweep.flights)
    spawn_per: str = "scenario"                    # "repeat": spawn points drawn per repeat (sweep.flights)
    speed: float | str = 5.0                       # simulator speed factor, the same for every flight; "max": in
                                                   # lockstep (the default clock), as fast as the machine allows
    clock: str = "lockstep"                        # "realtime": every flight on the wall clock x speed (fly
                                                   # --realtime: to rehearse real-time conditions)
    attempts: int = 3                              # a simulator that cannot bind its ports: retry on a new block
    # true: each algorithm of a scenario flown by its own fly_all into flights/<chunk>/<algorithm>/ (a failed
    # flight does not leave the algorithms after it unflown); false: one fly_all of them all, in turn
    independent_flights: bool = False
    fan_table: str = ""                            # the base fan that [vary] fan_outlet_* scale (relative to the
                                                   # study file); "": the base mission's wind table
    set: dict[str, Any] = field(default_factory=dict)   # fixed changes to the base mission (any mission key)
    # JSBSim turbulence added to every flight's wind table (sweep.flights): model, windspeed_at_20ft_m_s, severity
    turbulence: dict[str, Any] = field(default_factory=dict)
    vary: SitlVary = field(default_factory=SitlVary)
    base_dir: str = field(default=".", repr=False, compare=False)   # set by the loader, not by the file

    def __post_init__(self) -> None:
        if not isinstance(self.mission, str) or not self.mission:
            raise ConfigError(f"mission = {self.mission!r}: expected the path of a mission file")
        choice("design", self.design, DESIGNS)
        choice("sim_seed", self.sim_seed, SIM_SEEDS)
        choice("spawn_per", self.spawn_per, SPAWN_DRAWS)
        choice("clock", self.clock, CLOCKS)
        integer("repeats", self.repeats, 1)
        integer("seed", self.seed, 0)
        integer("attempts", self.attempts, 1)
        if not isinstance(self.independent_flights, bool):
            raise ConfigError(f"independent_flights = {self.independent_flights!r}: accepted: true or false")
        if not isinstance(self.fan_table, str):
            raise ConfigError(f"fan_table = {self.fan_table!r}: expected the path of a wind table with a [fan]")
        if self.speed == "max":
            object.__setattr__(self, "speed", math.inf)
        elif isinstance(self.speed, str):
            raise ConfigError(f"speed = {self.speed!r}: accepted: a number in (0, 50], or \"max\" (lockstep)")
        else:
            object.__setattr__(self, "speed", in_range("speed", self.speed, 0, 50, lo_open=True, hi_open=False))
        if self.clock == "realtime" and self.speed == math.inf:
            raise ConfigError('speed = "max" with clock = "realtime": accepted: a speed factor in (0, 50] in real '
                              'time ("max" is lockstep\'s)')
        if not isinstance(self.set, dict):
            raise ConfigError(f"set = {self.set!r}: expected a table of mission keys, e.g. [set.sequence]")
        for key in ("mission", "source"):
            if key in self.set:
                raise ConfigError(f"[set]: unknown key {key!r}; accepted: the mission file's keys ({MISSION_KEYS})")
        base_path = (Path(self.base_dir) / self.mission).resolve()
        try:
            base_raw = read_toml(base_path)
        except ConfigError as exc:
            raise ConfigError(f"mission = {self.mission!r}: the base mission does not load: {exc}") from None
        if "source" in base_raw:
            raise ConfigError(f"mission = {self.mission!r}: the base mission does not load: 'source' is set by the "
                              "loader, not in the file")
        turbulence = None
        if not isinstance(self.turbulence, dict):
            raise ConfigError(f"turbulence = {self.turbulence!r}: expected a table: model = \"milspec\" | "
                              "\"tustin\", windspeed_at_20ft_m_s, severity")
        if self.turbulence:
            turbulence = build(TurbulenceSection, self.turbulence, "study", "turbulence")
        merged = _merge(base_raw, self.set)
        object.__setattr__(self, "_base_text", base_path.read_text())
        try:
            base = build_mission(merged, str(base_path))
        except ConfigError as exc:
            raise ConfigError(f"mission = {self.mission!r} with [set]: the base mission is refused: {exc}") from None
        algs = self.algorithms if self.algorithms is not None else list(base.algorithms)
        object.__setattr__(self, "algorithms", algorithm_list(algs))
        space = FlightSpace(merged, str(base_path), base, self.vary, self._resolve_winds(), self.design,
                            self.seed, self.name, self.speed, self._base_fan(base),
                            sim_seed=self.sim_seed, spawn_per=self.spawn_per, turbulence=turbulence)
        object.__setattr__(self, "_space", space)
        if space.has_cells:
            n_cells = len(space.cells())
            total = n_cells * self.repeats
            if self.scenarios is not None and self.scenarios != total:
                raise ConfigError(f"scenarios = {self.scenarios!r}: the grid has {n_cells} cells x {self.repeats} "
                                  f"repeats = {total} scenarios; leave scenarios out or set it to {total}")
            object.__setattr__(self, "scenarios", total)
        else:
            if self.repeats != 1:
                raise ConfigError("repeats is for design = \"grid\" or \"paired\"; with design = \"random\" set "
                                  "scenarios")
            s = self.scenarios if self.scenarios is not None else 8
            object.__setattr__(self, "scenarios", integer("scenarios", s, 1))
        # every scenario must make a mission the fleet accepts (cheap next to one flight)
        for index in range(self.scenarios):
            try:
                space.draw(index)
            except ConfigError as exc:
                raise ConfigError(f"scenario {index} of the study is refused: {exc}") from None

    def _resolve_winds(self) -> tuple[str, ...]:
        """The wind files, resolved against the study's folder now (a worker gets absolute paths)."""
        v = self.vary
        if v.wind is None:
            return ()
        resolved = []
        for w in v.wind.values:
            if not w:
                resolved.append("")
                continue
            p = (Path(self.base_dir) / w).resolve()
            if not p.is_file():
                raise ConfigError(f"[vary] wind = {v.wind.describe()}: {w!r} is not a file (looked for {p})")
            resolved.append(str(p))
        return tuple(resolved)

    def _base_fan(self, base: Mission) -> BaseFan | None:
        """The base fan table of the fan dimensions (None without them), checked with every outlet diameter."""
        v = self.vary
        if not v.scales_fan:
            if self.fan_table:
                raise ConfigError(f"fan_table = {self.fan_table!r}: it is the base fan of [vary] "
                                  "fan_outlet_speed_m_s / fan_outlet_diameter_m, and the study gives neither")
            return None
        if self.fan_table:
            path, what = (Path(self.base_dir) / self.fan_table).resolve(), f"fan_table = {self.fan_table!r}"
        elif base.sim.wind:
            path, what = base.resolve(base.sim.wind).resolve(), f"the base mission's sim.wind {base.sim.wind!r}"
        else:
            raise ConfigError("[vary] fan_outlet_speed_m_s / fan_outlet_diameter_m scale a base fan table: set "
                              "fan_table = \"...\" (e.g. \"../aircraft/wind/fan.toml\") or give the base mission "
                              "one (sim.wind)")
        if not path.is_file():
            raise ConfigError(f"{what}: not a file (looked for {path})")
        try:
            fan = load_base_fan(path)
        except ConfigError as exc:
            raise ConfigError(f"{what}: {exc}") from None
        if v.fan_outlet_diameter_m is not None:
            d = v.fan_outlet_diameter_m
            try:
                check_outlet(fan, 0.0, d.largest)
            except ConfigError as exc:
                raise ConfigError(f"[vary] fan_outlet_diameter_m = {d.describe()}: {exc}") from None
        return fan

    @property
    def base_mission(self) -> Mission:
        """The base mission with [set] applied."""
        return self._space.base

    @property
    def n_followers(self) -> int:
        return self._space.base.n_followers

    # -- sweep.protocol.Study
    def fingerprint(self, raw: dict[str, Any]) -> str:
        """What a rerun must match to resume: the study's own keys, the base mission's, wind files' and base fan
        table's text."""
        winds = {w: Path(w).read_text() for w in self._space.winds if w}
        fan = self._space.fan
        if fan is not None:
            winds[fan.path] = Path(fan.path).read_text()
        text = json.dumps({"study": raw, "base": self._base_text, "winds": winds}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def base_record(self) -> tuple[str, str]:
        return BASE_MISSION, self.base_mission.to_toml()

    def varied(self) -> list[str]:
        return sorted(k for k, d in self.vary.dimensions().items() if d.varies)

    def draw(self, index: int) -> Flight:
        """Scenario `index`'s mission and the row columns that describe it."""
        return self._space.draw(index)

    def plan(self) -> list[Chunk]:
        """One chunk per scenario, `s00003`."""
        return [Chunk(f"s{i:05d}", self.n_followers, (i,)) for i in range(self.scenarios)]

    def run(self, chunk: Chunk, run_dir: Path | None = None, *, fly: Callable | None = None) -> pd.DataFrame:
        """Fly the chunk's scenario into `run_dir/flights/<key>/`. `fly`: stands in for fly_all (tests)."""
        if run_dir is None:
            raise ConfigError(f"chunk {chunk.key}: a SITL chunk needs its run folder (its flights are written there)")
        (index,) = chunk.indices
        return fly_scenario(self.draw(index), self.algorithms, run_dir, chunk.key, speed=self.speed,
                            attempts=self.attempts, independent=self.independent_flights, fly=fly,
                            realtime=self.clock == "realtime")

    def default_workers(self) -> int:
        """A simulator and its ground station keep about two cores busy at speed 5: one flight per two cores."""
        return max(1, (os.cpu_count() or 1) // 2)


def _merge(base: dict[str, Any], changes: dict[str, Any]) -> dict[str, Any]:
    out = copy.deepcopy(base)
    for k, v in changes.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out
