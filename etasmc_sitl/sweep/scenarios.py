"""The scenarios of a numerical study: what `[vary]` may change in the base scenario, how scenario i is drawn,
and chunks of one follower count.

A dimension left out of `[vary]` keeps the base scenario's value. `[vary.graph]` draws a random directed graph
with a spanning tree rooted at the leader per scenario (`laws.graph.random_spanning_graph`);
`[vary.initial_state]` places each follower at a random distance from its slot.

Scenario `index` draws everything from its own generator, seeded by `scenario_seed(study seed, index)`, so the
same scenario gives identical numbers in-process and on any worker, and one row's `seed` rebuilds its scenario.
Draw order inside a scenario (fixed): n_followers, the parameter dimensions in `PARAMETER_DIMENSIONS` order,
the graph (leader_links, extra_edges, then `random_spanning_graph`), the initial distances and directions.
A dimension with one value consumes no randomness.

Scenarios with different follower counts cannot share a batch, so chunks hold one follower count each:
`chunks_by_follower_count` groups the indices by N (in index order) and cuts each group into `chunk_size`
pieces. Chunk keys (`n005-c00003`) depend only on the study, so a rerun finds the same chunks.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.graph import random_spanning_graph
from etasmc_sitl.numerics.scenario import DisturbanceSpec, FollowersSpec, GraphSpec, Scenario
from etasmc_sitl.sweep.protocol import Chunk, scenario_seed
from etasmc_sitl.sweep.values import Dimension, dimension
from etasmc_sitl.validate import positive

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
        object.__setattr__(self, "formation_radius_m", positive("formation_radius_m", self.formation_radius_m))


@dataclass(frozen=True)
class Vary:
    """The `[vary]` table of a numerical study (checks that need the base scenario: `NumericalStudy`)."""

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


def max_abs_disturbance(scenario: Scenario) -> float:
    """The true max |d(t)| over the run's samples (0.6404 for the paper's (37) over 30 s)."""
    return _max_abs_d(scenario.disturbance, scenario.time.n_samples, scenario.time.dt_s)


@functools.lru_cache(maxsize=256)
def _max_abs_d(disturbance: DisturbanceSpec, n_samples: int, dt_s: float) -> float:
    # three quarters of a scenario's generation time when computed afresh; most studies draw few disturbances
    t = np.arange(n_samples) * dt_s
    return float(np.max(np.linalg.norm(disturbance.at(t), axis=-1)))


def polygon_offsets(n: int, radius_m: float) -> np.ndarray:
    """delta_i on a regular n-gon in x-y (follower 1 on +x), z = 0."""
    ang = 2 * math.pi * np.arange(n) / n
    return np.stack((radius_m * np.cos(ang), radius_m * np.sin(ang), np.zeros(n)), axis=-1)


@dataclass(frozen=True)
class Draw:
    index: int
    seed: int
    scenario: Scenario
    params: dict[str, Any]     # the row columns that describe the scenario


@dataclass(frozen=True)
class ScenarioSpace:
    """The scenarios a numerical study draws from: its base scenario, its `[vary]`, its seed and name."""

    base: Scenario
    vary: Vary
    seed: int
    name: str

    def follower_count(self, index: int) -> int:
        if self.vary.n_followers is None:
            return self.base.n_followers
        return int(self.vary.n_followers.sample(np.random.default_rng(scenario_seed(self.seed, index))))

    def draw(self, index: int) -> Draw:
        base, v = self.base, self.vary
        seed = scenario_seed(self.seed, index)
        rng = np.random.default_rng(seed)
        n = int(v.n_followers.sample(rng)) if v.n_followers is not None else base.n_followers

        val: dict[str, float] = {}
        for key in PARAMETER_DIMENSIONS:
            dim = getattr(v, key)
            if dim is not None:
                val[key] = dim.sample(rng)
        dist = dataclasses.replace(base.disturbance, **{k: val[k] for k in ("amplitude", "w1_rad_s", "w2_rad_s")
                                                       if k in val})
        scenario = dataclasses.replace(base, disturbance=dist)
        max_d = max_abs_disturbance(scenario)
        if "alg37_D_factor" in val:
            D = val["alg37_D_factor"] * max_d
        else:
            D = val.get("alg37_D", base.alg37.disturbance_bound)
        beta_p = val.get("beta", base.proposed.beta)
        beta_37 = val.get("beta", base.alg37.beta)
        proposed = dataclasses.replace(base.proposed, tau=val.get("tau", base.proposed.tau), beta=beta_p)
        alg37 = dataclasses.replace(base.alg37, disturbance_bound=D, beta=beta_37,
                                    k1_factor=val.get("alg37_k1_factor", base.alg37.k1_factor),
                                    rho_b_fraction=val.get("alg37_rho_b_fraction", base.alg37.rho_b_fraction))
        alg27 = dataclasses.replace(base.alg27, eps=val.get("alg27_eps", base.alg27.eps))

        if v.graph is not None:
            leader_links = int(v.graph.leader_links.sample(rng))
            extra = int(v.graph.extra_edges.sample(rng))
            g = random_spanning_graph(n, rng, extra_edges=extra, leader_links=leader_links)
            graph = GraphSpec(g.adjacency.tolist(), g.leader.tolist())
        else:
            graph, extra = base.graph, -1
        delta = (np.asarray(base.followers.delta, float) if n == base.n_followers
                 else polygon_offsets(n, v.initial_state.formation_radius_m))
        if v.initial_state is not None:
            distance = v.initial_state.distance_m.sample_many(rng, n)
            direction = rng.normal(size=(n, 3))
            direction /= np.linalg.norm(direction, axis=-1, keepdims=True)
            x0, _ = base.leader.position_velocity(np.array(0.0))
            initial = x0 - delta + distance[:, None] * direction
            followers = FollowersSpec(delta.tolist(), initial.tolist())
        else:
            followers = base.followers
            x0, _ = base.leader.position_velocity(np.array(0.0))
            distance = np.linalg.norm(np.asarray(base.followers.initial_position) - (x0 - delta), axis=-1)
        scenario = dataclasses.replace(scenario, name=f"{self.name}-{index}", graph=graph, followers=followers,
                                       proposed=proposed, alg37=alg37, alg27=alg27)
        gr = scenario.graph.graph
        params = {
            "scenario": index, "seed": seed, "n_followers": n,
            "edges": int(np.count_nonzero(gr.adjacency)), "leader_links": int(np.count_nonzero(gr.leader)),
            "extra_edges": extra, "initial_distance_m": float(np.mean(distance)),
            "tau": proposed.tau, "beta": beta_p,
            "amplitude": dist.amplitude, "w1_rad_s": dist.w1_rad_s, "w2_rad_s": dist.w2_rad_s, "max_abs_d": max_d,
            "alg37_D": D, "alg37_D_factor": D / max_d if max_d > 0 else math.nan,
            "alg37_k1_factor": alg37.k1_factor, "alg37_rho_b_fraction": alg37.rho_b_fraction,
            "alg37_K1": alg37.K1, "alg37_rho_b": alg37.rho_b, "alg27_eps": alg27.eps,
        }
        return Draw(index, seed, scenario, params)


def chunks_by_follower_count(space: ScenarioSpace, scenarios: int, chunk_size: int) -> list[Chunk]:
    by_n: dict[int, list[int]] = {}
    for index in range(scenarios):
        by_n.setdefault(space.follower_count(index), []).append(index)
    chunks = []
    for n in sorted(by_n):
        idx = by_n[n]
        for k in range(0, len(idx), chunk_size):
            chunks.append(Chunk(f"n{n:03d}-c{k // chunk_size:05d}", n, tuple(idx[k:k + chunk_size])))
    return chunks
