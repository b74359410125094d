"""Scenario files of the numerical study: TOML -> frozen, self-validating dataclasses.

A scenario is the paper's "Numerical simulations" set-up: N followers, single integrators
dxt_i/dt = ut_i + d_i(t) (36), a graph, offsets delta_i, initial positions, the leader's path, the
disturbance (37), and the parameters of every algorithm of the registry, each in its own table
(`[proposed]`, `[alg37]`, `[alg27]`). See missions/numerical_study.toml.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from etasmc_sitl.config import build, read_toml, to_toml
from etasmc_sitl.validate import array, choice, positive
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import broadcast, registry
from etasmc_sitl.laws.broadcast import COMMUNICATION_MODES
from etasmc_sitl.laws.graph import Graph
from etasmc_sitl.laws.proposed import LOOP_OBSERVERS, OBSERVERS


@dataclass(frozen=True)
class TimeSpec:
    dt_s: float = 0.001
    duration_s: float = 30.0

    def __post_init__(self) -> None:
        positive("dt_s", self.dt_s)
        positive("duration_s", self.duration_s)
        if self.duration_s < self.dt_s:
            raise ConfigError(f"duration_s = {self.duration_s}: must be at least one sample (dt_s = {self.dt_s})")

    @property
    def n_samples(self) -> int:
        """Samples including t = 0 and t = duration (30 s at 1 ms -> 30001, as in Table 1)."""
        return int(round(self.duration_s / self.dt_s)) + 1


@dataclass(frozen=True)
class GraphSpec:
    adjacency: list[list[float]]     # a_ij: follower i (row) hears follower j (column)
    leader: list[float]              # b_i: follower i hears the leader

    def __post_init__(self) -> None:
        a = array("adjacency", self.adjacency, (None, None))
        b = array("leader", self.leader, (None,))
        object.__setattr__(self, "_graph", Graph(a, b))

    @property
    def graph(self) -> Graph:
        return self._graph


@dataclass(frozen=True)
class FollowersSpec:
    delta: list[list[float]]                 # desired deviation: at consensus x_i = x0 - delta_i
    initial_position: list[list[float]]      # x_i(0), paper frame, m

    def __post_init__(self) -> None:
        d = array("delta", self.delta, (None, 3))
        x = array("initial_position", self.initial_position, (None, 3))
        if d.shape != x.shape:
            raise ConfigError(f"initial_position has {x.shape[0]} rows, delta has {d.shape[0]}: one per follower")


LEADER_PATHS = ("static", "line", "circle")


@dataclass(frozen=True)
class LeaderSpec:
    """x0(t): "static" at `start`; "line" start + velocity t; "circle" around `center` (radius, period,
    counter-clockwise in x-y, starting at angle 0) with a constant climb rate."""

    path: str = "circle"
    start: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    velocity_m_s: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    center: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    radius_m: float = 1.0
    period_s: float = 30.0
    climb_m_s: float = 0.0

    def __post_init__(self) -> None:
        choice("path", self.path, LEADER_PATHS)
        array("start", self.start, (3,))
        array("velocity_m_s", self.velocity_m_s, (3,))
        array("center", self.center, (3,))
        positive("radius_m", self.radius_m)
        positive("period_s", self.period_s)
        if not math.isfinite(float(self.climb_m_s)):
            raise ConfigError(f"climb_m_s = {self.climb_m_s!r}: expected a finite number")

    def position_velocity(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x0, u0) of shape t.shape + (3,)."""
        t = np.asarray(t_s, dtype=float)[..., None]
        if self.path == "static":
            return np.broadcast_to(np.array(self.start), t.shape[:-1] + (3,)).copy(), np.zeros(t.shape[:-1] + (3,))
        if self.path == "line":
            v = np.array(self.velocity_m_s)
            return np.array(self.start) + v * t, np.broadcast_to(v, t.shape[:-1] + (3,)).copy()
        w = 2 * math.pi / self.period_s
        r = self.radius_m
        th = w * t[..., 0]
        c = np.array(self.center)
        x0 = np.stack((c[0] + r * np.cos(th), c[1] + r * np.sin(th), c[2] + self.climb_m_s * t[..., 0]), axis=-1)
        u0 = np.stack((-r * w * np.sin(th), r * w * np.cos(th), np.full_like(th, self.climb_m_s)), axis=-1)
        return x0, u0


@dataclass(frozen=True)
class DisturbanceSpec:
    """d_i(t) = amplitude [cos(w1 t) + sin(w2 t), sin(w1 t) + cos(w2 t), sin(w1 t) + sin(w2 t)] (37), the
    same for every follower. The paper: amplitude 0.25, w1 = 0.5 pi, w2 = 0.3 pi rad/s."""

    amplitude: float = 0.25
    w1_rad_s: float = 0.5 * math.pi
    w2_rad_s: float = 0.3 * math.pi

    def __post_init__(self) -> None:
        positive("amplitude", self.amplitude, allow_zero=True)
        positive("w1_rad_s", self.w1_rad_s, allow_zero=True)
        positive("w2_rad_s", self.w2_rad_s, allow_zero=True)

    def at(self, t_s: np.ndarray) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        a, b = self.w1_rad_s * t, self.w2_rad_s * t
        return self.amplitude * np.stack(
            (np.cos(a) + np.sin(b), np.sin(a) + np.cos(b), np.sin(a) + np.sin(b)), axis=-1)

    @property
    def bound(self) -> float:
        """A bound on |d| a designer can state from the form of (37): each axis is at most 2 amplitude."""
        return 2 * self.amplitude * math.sqrt(3)


@dataclass(frozen=True)
class CommunicationSpec:
    """How the followers hear each other (`laws.broadcast`, docs/broadcast.md). "continuous": every follower's
    state at every sample, as in the paper. "event": follower i broadcasts its relative state xt_i only when
    |xt_i - xb_i| > c0_m + c1_m exp(-alpha_1_s t) (Seyboth, Dimarogonas and Johansson 2013), and at t = 0; its
    neighbours hold the last one."""

    mode: str = "continuous"
    c0_m: float = 0.02
    c1_m: float = 0.0
    alpha_1_s: float = 0.0

    def __post_init__(self) -> None:
        choice("mode", self.mode, COMMUNICATION_MODES)
        for name in ("c0_m", "c1_m", "alpha_1_s"):
            positive(name, getattr(self, name), allow_zero=True)
        if self.mode == "event" and not self.c0_m + self.c1_m > 0:
            raise ConfigError("[communication] mode = 'event' with c0_m = c1_m = 0 broadcasts at every sample in "
                              "which a state moved at all; give a threshold: c0_m > 0 (m; it also excludes Zeno "
                              "behaviour) or c1_m > 0")

    @property
    def event(self) -> bool:
        return self.mode == "event"

    def threshold_m(self, t_s):
        """The broadcast threshold at t_s (m)."""
        return broadcast.threshold(self.c0_m, self.c1_m, self.alpha_1_s, t_s)


# the observer variants of the numerical study (the law's OBSERVERS but "loop", which models a vehicle)
NUMERICAL_OBSERVERS = tuple(o for o in OBSERVERS if o not in LOOP_OBSERVERS)


@dataclass(frozen=True)
@registry.parameter_sections
class Scenario:
    """The study's set-up. Each law's parameters are a field named by its section (`[proposed]`, `[alg37]`,
    `[alg27]`: `registry.parameter_sections`), read with `params(algorithm)`, replaced with
    `with_params(algorithm, params)`."""

    graph: GraphSpec
    followers: FollowersSpec
    name: str = "scenario"
    description: str = ""
    time: TimeSpec = field(default_factory=TimeSpec)
    leader: LeaderSpec = field(default_factory=LeaderSpec)
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    communication: CommunicationSpec = field(default_factory=CommunicationSpec)

    def __post_init__(self) -> None:
        n = self.graph.graph.n_followers
        if len(self.followers.delta) != n:
            raise ConfigError(
                f"followers: {len(self.followers.delta)} followers given (delta, initial_position), "
                f"but the graph has {n}")
        for law in registry.LAWS.values():
            observer = getattr(getattr(self, law.section), "observer", None)
            if observer is not None and observer not in NUMERICAL_OBSERVERS:
                raise ConfigError(
                    f"[{law.section}] observer = {observer!r}: the numerical study's followers are single "
                    "integrators, with no velocity loop to model; accepted here: "
                    f"{', '.join(map(repr, NUMERICAL_OBSERVERS))} ('loop' and 'loop_floor' are for flights)")

    @property
    def n_followers(self) -> int:
        return self.graph.graph.n_followers

    def initial_relative_state(self) -> np.ndarray:
        """xt(0) = x(0) - x0(0) + delta, (N, 3)."""
        x0, _ = self.leader.position_velocity(np.array(0.0))
        return np.asarray(self.followers.initial_position, float) - x0 + np.asarray(self.followers.delta, float)

    def to_toml(self) -> str:
        return to_toml(self, header=f"scenario {self.name!r} as resolved by etasmc-sitl")


def load_scenario(path: str | Path) -> Scenario:
    return scenario_from_dict(read_toml(path), where=str(path))


def scenario_from_dict(data: dict[str, Any], where: str = "scenario") -> Scenario:
    return build(Scenario, data, where)
