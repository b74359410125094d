"""Study files of the Monte Carlo sweeps: TOML -> frozen, self-validating dataclasses.

A study names a base scenario (a file of `etasmc_sitl.numerics.scenario`), the algorithms, how many
scenarios to draw and the study seed, and, under `[vary]`, the dimensions drawn per scenario. Every
dimension is written one of three ways:

    tau = 0.35                      # fixed
    tau = [0.2, 0.35, 0.5]          # one value drawn per scenario, uniformly among these
    tau = {min = 0.2, max = 0.5}    # drawn uniformly in [min, max] (integers: min..max inclusive);
                                    # add `log = true` for log-uniform

A dimension left out keeps the base scenario's value. `[vary.graph]` draws a random directed graph with
a spanning tree rooted at the leader per scenario (`laws.graph.random_spanning_graph`); `[vary.initial_state]`
places each follower at a random distance from its slot. See missions/study_robustness.toml and docs/sweep.md.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.numerics.engine import ALGORITHMS
from etasmc_sitl.numerics.scenario import Scenario, TimeSpec, load_scenario

FORMS = ("a number, a non-empty list of numbers (one drawn per scenario) or a table "
         "{min = .., max = .. [, log = true]}")


@dataclass(frozen=True)
class Dimension:
    """One varied quantity: `values` to choose among, or a [lo, hi] interval (uniform or log-uniform)."""

    name: str
    values: tuple[float, ...] = ()
    lo: float = math.nan
    hi: float = math.nan
    log: bool = False
    integer: bool = False

    @property
    def is_range(self) -> bool:
        return not self.values

    @property
    def varies(self) -> bool:
        return len(self.values) > 1 or (self.is_range and self.lo < self.hi)

    @property
    def smallest(self) -> float:
        return min(self.values) if self.values else self.lo

    @property
    def largest(self) -> float:
        return max(self.values) if self.values else self.hi

    def sample(self, rng: np.random.Generator) -> float | int:
        """One draw. A fixed value consumes no randomness."""
        if self.values:
            v = self.values[0] if len(self.values) == 1 else self.values[int(rng.integers(len(self.values)))]
        elif self.integer:
            v = int(rng.integers(int(self.lo), int(self.hi) + 1))
        elif self.log:
            v = float(math.exp(rng.uniform(math.log(self.lo), math.log(self.hi))))
        else:
            v = float(rng.uniform(self.lo, self.hi))
        return int(v) if self.integer else float(v)

    def sample_many(self, rng: np.random.Generator, n: int) -> np.ndarray:
        return np.array([self.sample(rng) for _ in range(n)], dtype=float)

    def describe(self) -> str:
        if self.values:
            return ", ".join(f"{v:g}" for v in self.values) if len(self.values) > 1 else f"{self.values[0]:g}"
        return f"{'log-' if self.log else ''}uniform [{self.lo:g}, {self.hi:g}]"


def dimension(name: str, value: Any, *, lo: float, lo_open: bool = False, hi: float = math.inf,
              hi_open: bool = False, integer: bool = False) -> Dimension:
    """Parse one `[vary]` entry. Every value (or both ends of a range) must lie in the accepted interval."""
    accepted = (f"{'integers' if integer else 'numbers'} in {'(' if lo_open else '['}{lo:g}, "
                f"{hi:g}{')' if hi_open or math.isinf(hi) else ']'}")

    def number(v: Any, what: str) -> float:
        bad = isinstance(v, bool) or not isinstance(v, (int, float)) or (integer and not float(v).is_integer())
        if not bad:
            f = float(v)
            bad = not math.isfinite(f) or (f <= lo if lo_open else f < lo) or (f >= hi if hi_open else f > hi)
        if bad:
            raise ConfigError(f"{name} = {value!r}: {what} {v!r} is not accepted; accepted: {accepted}")
        return float(v)

    if isinstance(value, dict):
        unknown = sorted(set(value) - {"min", "max", "log"})
        if unknown or "min" not in value or "max" not in value:
            raise ConfigError(f"{name} = {value!r}: a range needs exactly the keys min, max (and optionally log)"
                              f"{'; unknown: ' + ', '.join(unknown) if unknown else ''}")
        a, b = number(value["min"], "min"), number(value["max"], "max")
        if a > b:
            raise ConfigError(f"{name} = {value!r}: an empty range (min {a:g} > max {b:g}); accepted: min <= max")
        log = value.get("log", False)
        if not isinstance(log, bool):
            raise ConfigError(f"{name} = {value!r}: log = {log!r}; accepted: true or false")
        if log and (a <= 0 or integer):
            raise ConfigError(f"{name} = {value!r}: log = true needs a real-valued range with min > 0")
        return Dimension(name, (), a, b, log, integer)
    if isinstance(value, (list, tuple)):
        if not value:
            raise ConfigError(f"{name} = []: an empty list; accepted: {FORMS}")
        return Dimension(name, tuple(number(v, "value") for v in value), integer=integer)
    return Dimension(name, (number(value, "value"),), integer=integer)


# Scenario dimensions: key -> (where it goes, lower bound, lower bound open, upper bound, upper bound open).
# "beta" is the tanh slope of both sliding-mode laws (proposed and Alg 37), varied together like for like.
PARAMETER_DIMENSIONS: dict[str, tuple[str, float, bool, float, bool]] = {
    "tau": ("proposed.tau", 0.0, True, math.inf, False),
    "beta": ("proposed.beta, alg37.beta", 0.0, True, math.inf, False),
    "amplitude": ("disturbance.amplitude", 0.0, False, math.inf, False),
    "w1_rad_s": ("disturbance.w1_rad_s", 0.0, False, math.inf, False),
    "w2_rad_s": ("disturbance.w2_rad_s", 0.0, False, math.inf, False),
    "alg37_D": ("alg37.disturbance_bound", 0.0, True, math.inf, False),
    "alg37_D_factor": ("alg37.disturbance_bound = factor * true max |d| of the scenario", 0.0, True, math.inf,
                       False),
    "alg37_k1_factor": ("alg37.k1_factor", 1.0, True, math.inf, False),
    "alg37_rho_b_fraction": ("alg37.rho_b_fraction", 0.0, True, 1.0, True),
    "alg27_eps": ("alg27.eps", 0.0, True, math.inf, False),
}


@dataclass(frozen=True)
class GraphVary:
    """A random directed graph per scenario: `leader_links` followers hear the leader, the others form a
    random tree under them, then `extra_edges` random edges are added (capped at the complete graph)."""

    extra_edges: Any = 0
    leader_links: Any = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "extra_edges", dimension("extra_edges", self.extra_edges, lo=0, integer=True))
        object.__setattr__(self, "leader_links", dimension("leader_links", self.leader_links, lo=1, integer=True))


@dataclass(frozen=True)
class InitialVary:
    """Random initial states: follower i starts `distance_m` (drawn per follower) from its slot x0(0) - delta_i,
    in a uniformly random direction. `formation_radius_m`: the offsets delta_i are a regular polygon of this
    radius in x-y when the follower count differs from the base scenario's (else the base's offsets)."""

    distance_m: Any = field(default_factory=lambda: {"min": 0.5, "max": 1.2})
    formation_radius_m: float = 1.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "distance_m", dimension("distance_m", self.distance_m, lo=0))
        r = self.formation_radius_m
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not (math.isfinite(r) and r > 0):
            raise ConfigError(f"formation_radius_m = {r!r}: expected a finite number > 0")


@dataclass(frozen=True)
class Vary:
    n_followers: Any = None
    tau: Any = None
    beta: Any = None
    amplitude: Any = None
    w1_rad_s: Any = None
    w2_rad_s: Any = None
    alg37_D: Any = None
    alg37_D_factor: Any = None
    alg37_k1_factor: Any = None
    alg37_rho_b_fraction: Any = None
    alg27_eps: Any = None
    graph: GraphVary | None = None
    initial_state: InitialVary | None = None

    def __post_init__(self) -> None:
        if self.n_followers is not None:
            object.__setattr__(self, "n_followers", dimension("n_followers", self.n_followers, lo=1,
                                                              integer=True))
        for key, (_, lo, lo_open, hi, hi_open) in PARAMETER_DIMENSIONS.items():
            v = getattr(self, key)
            if v is not None:
                object.__setattr__(self, key, dimension(key, v, lo=lo, lo_open=lo_open, hi=hi, hi_open=hi_open))
        if self.alg37_D is not None and self.alg37_D_factor is not None:
            raise ConfigError("alg37_D and alg37_D_factor are both given: Alg 37's bound D is either absolute "
                              "(alg37_D) or relative to the scenario's true max |d| (alg37_D_factor), not both")
        if self.graph is not None and self.n_followers is not None:
            ll, n = self.graph.leader_links, self.n_followers
            if ll.largest > n.smallest:
                raise ConfigError(
                    f"graph.leader_links up to {ll.largest:g} with n_followers down to {n.smallest:g}: an "
                    "impossible graph (more leader links than followers); accepted: leader_links <= n_followers "
                    "for every draw")

    def dimensions(self) -> dict[str, Dimension]:
        """Every given dimension by its row column name (graph.* and initial_state.* prefixed)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)
               if isinstance(getattr(self, f.name), Dimension)}
        if self.graph is not None:
            out |= {"extra_edges": self.graph.extra_edges, "leader_links": self.graph.leader_links}
        if self.initial_state is not None:
            out["initial_distance_m"] = self.initial_state.distance_m
        return out


@dataclass(frozen=True)
class Study:
    base: str                                  # the base scenario file (relative to the study file)
    name: str = "study"
    description: str = ""
    algorithms: list[str] = field(default_factory=lambda: ["proposed", "alg37"])
    scenarios: int = 100
    seed: int = 0
    chunk_size: int = 50                       # scenarios per task (one batched kernel call per algorithm)
    duration_s: float | None = None            # overrides the base scenario's duration (all scenarios share it)
    transient_s: float = 2.0                   # for min_inter_event_after_transient_s, as in Table 1
    vary: Vary = field(default_factory=Vary)
    base_dir: str = field(default=".", repr=False, compare=False)   # set by the loader, not by the file

    def __post_init__(self) -> None:
        for key in ("scenarios", "chunk_size"):
            v = getattr(self, key)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise ConfigError(f"{key} = {v!r}: expected an integer >= 1")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ConfigError(f"seed = {self.seed!r}: expected an integer >= 0")
        algs = self.algorithms
        if (not isinstance(algs, list) or not algs or any(a not in ALGORITHMS for a in algs)
                or len(set(algs)) != len(algs)):
            raise ConfigError(f"algorithms = {algs!r}: expected a non-empty list without repeats of "
                              f"{', '.join(map(repr, ALGORITHMS))}")
        for key in ("duration_s", "transient_s"):
            v = getattr(self, key)
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                                  or not (math.isfinite(v) and v > 0)):
                raise ConfigError(f"{key} = {v!r}: expected a finite number > 0 (seconds)")
        if not isinstance(self.base, str) or not self.base:
            raise ConfigError(f"base = {self.base!r}: expected the path of a scenario file")
        path = Path(self.base_dir) / self.base
        try:
            scenario = load_scenario(path)
        except ConfigError as exc:
            raise ConfigError(f"base = {self.base!r}: the base scenario is refused: {exc}") from None
        if self.duration_s is not None:
            scenario = dataclasses.replace(scenario, time=TimeSpec(scenario.time.dt_s, float(self.duration_s)))
        object.__setattr__(self, "_scenario", scenario)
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
        if v.alg37_D_factor is not None and "alg37" in algs:
            amp = v.amplitude.smallest if v.amplitude is not None else scenario.disturbance.amplitude
            if amp <= 0:
                raise ConfigError("alg37_D_factor with a disturbance amplitude that can be 0: D = factor * max |d| "
                                  "would be 0; use alg37_D, or amplitudes > 0")

    @property
    def scenario(self) -> Scenario:
        """The base scenario (with `duration_s` applied)."""
        return self._scenario

    def fingerprint(self, raw: dict[str, Any]) -> str:
        """What a rerun must match to resume: the study's own keys and the base scenario file's text."""
        text = json.dumps({"study": raw, "base": self._base_text}, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()


MODES = ("numerical", "sitl")


def load_study(path: str | Path) -> tuple[Any, dict[str, Any]]:
    """The study and its raw mapping (kept for the fingerprint and for the run folder's copy).
    `mode = "sitl"` makes a SITL study (`sweep.sitl.SitlStudy`: one flight per scenario); `mode` left out or
    "numerical": a numerical study (`Study`)."""
    p = Path(path)
    raw = read_toml(p)
    mode = raw.get("mode", "numerical")
    if mode not in MODES:
        raise ConfigError(f"{p}: mode = {mode!r}; accepted: {', '.join(map(repr, MODES))} (default 'numerical')")
    if mode == "sitl":
        from etasmc_sitl.sweep.sitl import sitl_study_from_dict

        return sitl_study_from_dict(raw, where=str(p), base_dir=p.parent), raw
    data = {k: v for k, v in raw.items() if k != "mode"}
    return study_from_dict(data, where=str(p), base_dir=p.parent), raw


def study_from_dict(data: dict[str, Any], where: str = "study", base_dir: str | Path = ".") -> Study:
    if isinstance(data, dict) and "base_dir" in data:
        raise ConfigError(f"{where}: unknown key 'base_dir' (it is set from the study file's folder)")
    return build(Study, {**data, "base_dir": str(base_dir)}, where)
