"""Scenario generation and chunking.

Scenario `index` of a study draws everything from its own generator, seeded by
`scenario_seed(study.seed, index)` = the first 63 bits of `numpy.random.SeedSequence([study.seed, index])`.
The seed depends on nothing else (not on the worker, the chunk or the order of execution), so the same
scenario gives identical numbers in-process and on any worker, and one row's `seed` rebuilds its scenario.

Draw order inside a scenario (fixed): n_followers, the parameter dimensions in `PARAMETER_DIMENSIONS`
order, the graph (leader_links, extra_edges, then `random_spanning_graph`), the initial distances and
directions. A dimension with one value consumes no randomness.

Scenarios with different follower counts cannot share a batch, so chunks hold one follower count each:
`plan_chunks` groups the indices by N (in index order) and cuts each group into `chunk_size` pieces.
Chunk keys (`n005-c00003`) depend only on the study, so a rerun finds the same chunks.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from etasmc_sitl.laws.graph import random_spanning_graph
from etasmc_sitl.numerics.scenario import DisturbanceSpec, FollowersSpec, GraphSpec, Scenario
from etasmc_sitl.sweep.study import PARAMETER_DIMENSIONS, Study


def scenario_seed(study_seed: int, index: int) -> int:
    state = np.random.SeedSequence([int(study_seed), int(index)]).generate_state(2, np.uint32)
    return int(((int(state[0]) << 32) | int(state[1])) & ((1 << 63) - 1))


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


def follower_count(study: Study, index: int) -> int:
    v = study.vary
    if v.n_followers is None:
        return study.scenario.n_followers
    return int(v.n_followers.sample(np.random.default_rng(scenario_seed(study.seed, index))))


def make_scenario(study: Study, index: int) -> Draw:
    base = study.scenario
    seed = scenario_seed(study.seed, index)
    rng = np.random.default_rng(seed)
    v = study.vary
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
    scenario = dataclasses.replace(scenario, name=f"{study.name}-{index}", graph=graph, followers=followers,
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


@dataclass(frozen=True)
class Chunk:
    key: str                      # "n005-c00003": follower count and the chunk's number within it
    n_followers: int
    indices: tuple[int, ...]


def plan_chunks(study: Study) -> list[Chunk]:
    by_n: dict[int, list[int]] = {}
    for index in range(study.scenarios):
        by_n.setdefault(follower_count(study, index), []).append(index)
    chunks = []
    for n in sorted(by_n):
        idx = by_n[n]
        for k in range(0, len(idx), study.chunk_size):
            chunks.append(Chunk(f"n{n:03d}-c{k // study.chunk_size:05d}", n, tuple(idx[k:k + study.chunk_size])))
    return chunks
