"""The numerical study kind: many scenarios of the paper's numerical study, batched, many per chunk.

A numerical study names a base scenario (a file of `etasmc_sitl.numerics.scenario`), the algorithms, how many
scenarios to draw and the study seed, and under `[vary]` the dimensions drawn per scenario (`sweep.scenarios`).
See missions/study_robustness.toml and docs/sweep.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import pandas as pd

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import registry
from etasmc_sitl.numerics.scenario import Scenario, TimeSpec, load_scenario
from etasmc_sitl.runlog.stats import TRANSIENT_S
from etasmc_sitl.runlog.sweep import BASE_SCENARIO
from etasmc_sitl.sweep.execute import run_draws
from etasmc_sitl.sweep.protocol import Chunk
from etasmc_sitl.sweep.scenarios import Draw, ScenarioSpace, Vary, chunks_by_follower_count
from etasmc_sitl.sweep.values import algorithm_list
from etasmc_sitl.validate import integer, positive


@dataclass(frozen=True)
class NumericalStudy:
    """A numerical study (implements `sweep.protocol.Study`)."""

    mode: ClassVar[str] = "numerical"
    retryable: ClassVar[bool] = False           # a chunk either computes all its rows or raises

    base: str                                  # the base scenario file (relative to the study file)
    name: str = "study"
    description: str = ""
    algorithms: list[str] = field(default_factory=lambda: ["proposed", "alg37"])
    scenarios: int = 100
    seed: int = 0
    chunk_size: int = 50                       # scenarios per task (one batched kernel call per algorithm)
    duration_s: float | None = None            # overrides the base scenario's duration (all scenarios share it)
    transient_s: float = TRANSIENT_S           # for min_inter_event_after_transient_s, as in Table 1
    vary: Vary = field(default_factory=Vary)
    base_dir: str = field(default=".", repr=False, compare=False)   # set by the loader, not by the file

    def __post_init__(self) -> None:
        integer("scenarios", self.scenarios, 1)
        integer("chunk_size", self.chunk_size, 1)
        integer("seed", self.seed, 0)
        algs = algorithm_list(self.algorithms)
        if self.duration_s is not None:
            object.__setattr__(self, "duration_s", positive("duration_s", self.duration_s))
        object.__setattr__(self, "transient_s", positive("transient_s", self.transient_s))
        if not isinstance(self.base, str) or not self.base:
            raise ConfigError(f"base = {self.base!r}: expected the path of a scenario file")
        path = Path(self.base_dir) / self.base
        try:
            scenario = load_scenario(path)
        except ConfigError as exc:
            raise ConfigError(f"base = {self.base!r}: the base scenario is refused: {exc}") from None
        if self.duration_s is not None:
            scenario = dataclasses.replace(scenario, time=TimeSpec(scenario.time.dt_s, float(self.duration_s)))
        object.__setattr__(self, "_base_text", path.read_text())
        v = self.vary
        n0 = scenario.n_followers
        if v.n_followers is not None and (v.n_followers.varies or v.n_followers.values[0] != n0):
            missing = [k for k, x in (("[vary.graph]", v.graph), ("[vary.initial_state]", v.initial_state))
                       if x is None]
            if missing:
                raise ConfigError(
                    f"vary.n_followers = {v.n_followers.describe()} differs from the base scenario's {n0} "
                    f"followers, so its graph and initial positions do not fit; add {' and '.join(missing)}")
        if v.graph is not None and v.n_followers is None and v.graph.leader_links.largest > n0:
            raise ConfigError(
                f"vary.graph.leader_links up to {v.graph.leader_links.largest:g} with the base's {n0} followers: "
                "an impossible graph; accepted: leader_links <= n_followers")
        if v.alg37_D_factor is not None and any(registry.law(a).needs_disturbance_bound for a in algs):
            amp = v.amplitude.smallest if v.amplitude is not None else scenario.disturbance.amplitude
            if amp <= 0:
                raise ConfigError("alg37_D_factor with a disturbance amplitude that can be 0: D = factor * max |d| "
                                  "would be 0; use alg37_D, or amplitudes > 0")
        object.__setattr__(self, "_space", ScenarioSpace(scenario, v, self.seed, self.name))

    @property
    def scenario(self) -> Scenario:
        """The base scenario (with `duration_s` applied)."""
        return self._space.base

    # -- sweep.protocol.Study
    def fingerprint(self, raw: dict[str, Any]) -> str:
        """What a rerun must match to resume: the study's own keys and the base scenario file's text."""
        text = json.dumps({"study": raw, "base": self._base_text}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()

    def base_record(self) -> tuple[str, str]:
        return BASE_SCENARIO, self.scenario.to_toml()

    def varied(self) -> list[str]:
        return sorted(k for k, d in self.vary.dimensions().items() if d.varies)

    def draw(self, index: int) -> Draw:
        """Scenario `index` (its parameters are the row columns that describe it)."""
        return self._space.draw(index)

    def plan(self) -> list[Chunk]:
        """Chunks of `chunk_size` scenarios of one follower count each."""
        return chunks_by_follower_count(self._space, self.scenarios, self.chunk_size)

    def run(self, chunk: Chunk, run_dir: Path | None = None) -> pd.DataFrame:
        """The chunk's rows (nothing is written: `run_dir` is not used)."""
        return run_draws([self.draw(i) for i in chunk.indices], self.algorithms, transient_s=self.transient_s,
                         key=chunk.key)

    def default_workers(self) -> int:
        """One per core (each runs one chunk at a time on one numba thread)."""
        return os.cpu_count() or 1
