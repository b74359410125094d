"""Fixed-step integration of the numerical study: followers dxt_i/dt = ut_i + d_i(t) (36).

Two engines compute the same thing:
- "numpy": steps the pure law functions of `etasmc_sitl.laws` one sample at a time (the reference,
  the same code the SITL fleet runs each tick);
- "numba": the fused, compiled loop of `kernels.py`, cross-checked against "numpy" in the tests, used
  by default because the study is 30001 samples per algorithm and a sweep is thousands of scenarios.

Integration: explicit Euler at dt_s for the plant and the law memories (the paper used a 1 ms fixed
step in Simulink). Sample k is t_k = k dt_s; the control decided at t_k is applied on [t_k, t_k+1).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import baselines, proposed
from etasmc_sitl.laws.graph import consensus_term
from etasmc_sitl.numerics.scenario import Scenario

ALGORITHMS = ("proposed", "alg37", "alg27")
ENGINES = ("numba", "numpy")


@dataclass
class RunRecord:
    """Every sample of one algorithm on one scenario. Shapes: T samples, N followers, n = 3."""

    algorithm: str
    dt_s: float
    t_s: np.ndarray            # (T,)
    leader_pos: np.ndarray     # (T, 3)
    leader_vel: np.ndarray     # (T, 3)
    disturbance: np.ndarray    # (T, 3) d(t), the same for every follower
    xt: np.ndarray             # (T, N, 3)
    S: np.ndarray              # (T, N, 3) (NaN for alg27)
    rho: np.ndarray            # (T, N) switching gain (K1 for alg37, 0 for alg27)
    K: np.ndarray              # (T, N, 3) adaptive gains (NaN for baselines)
    dh: np.ndarray             # (T, N, 3) disturbance estimate (NaN for baselines)
    G: np.ndarray              # (T, N) observer gain (NaN for baselines)
    q: np.ndarray              # (T, N, 3) consensus term
    ideal: np.ndarray          # (T, N, 3)
    applied: np.ndarray        # (T, N, 3)
    event: np.ndarray          # (T, N) bool
    e_norm: np.ndarray         # (T, N) |held - ideal| before the event decision
    threshold: np.ndarray      # (T, N) trigger threshold

    @property
    def n_followers(self) -> int:
        return self.xt.shape[1]

    def position(self, delta: np.ndarray) -> np.ndarray:
        """x_i = xt_i + x0 - delta_i."""
        return self.xt + self.leader_pos[:, None, :] - np.asarray(delta)[None]


def initial_relative_state(scenario: Scenario) -> np.ndarray:
    x0, _ = scenario.leader.position_velocity(np.array(0.0))
    return np.asarray(scenario.followers.initial_position, float) - x0 + np.asarray(scenario.followers.delta, float)


def simulate(scenario: Scenario, algorithm: str, engine: str = "numba") -> RunRecord:
    """Run one algorithm on one scenario and record every sample."""
    if algorithm not in ALGORITHMS:
        raise ConfigError(f"algorithm {algorithm!r}: accepted are {', '.join(ALGORITHMS)}")
    if engine == "numpy":
        return _simulate_numpy(scenario, algorithm)
    if engine == "numba":
        from etasmc_sitl.numerics import kernels
        return kernels.simulate_recorded(scenario, algorithm)
    raise ConfigError(f"engine {engine!r}: accepted are {', '.join(ENGINES)}")


def _simulate_numpy(scenario: Scenario, algorithm: str) -> RunRecord:
    T = scenario.time.n_samples
    dt = scenario.time.dt_s
    t = np.arange(T) * dt
    x0, u0 = scenario.leader.position_velocity(t)
    d = scenario.disturbance.at(t)
    graph = scenario.graph.graph
    N = graph.n_followers
    xt = initial_relative_state(scenario)

    if algorithm == "proposed":
        params = scenario.proposed
        mu, memory, step = params.mu, proposed.init_memory(params, xt), proposed.step
    elif algorithm == "alg37":
        params = scenario.alg37
        mu, memory, step = params.mu, baselines.alg37_init(xt), baselines.alg37_step
    else:
        params = scenario.alg27
        mu, memory, step = params.mu, baselines.alg27_init(xt), baselines.alg27_step
    H = graph.coupling(mu)

    nan3 = np.full((T, N, 3), np.nan)
    rec = RunRecord(algorithm, dt, t, x0, u0, d, np.empty((T, N, 3)), nan3.copy(), np.zeros((T, N)), nan3.copy(),
                    nan3.copy(), np.full((T, N), np.nan), np.empty((T, N, 3)), np.empty((T, N, 3)),
                    np.empty((T, N, 3)), np.zeros((T, N), bool), np.empty((T, N)), np.empty((T, N)))
    for k in range(T):
        q = consensus_term(H, xt)
        out, new_memory = step(params, memory, xt, q, dt)
        rec.xt[k], rec.q[k], rec.ideal[k], rec.applied[k] = xt, q, out.ideal, out.applied
        rec.event[k], rec.e_norm[k], rec.rho[k] = out.event, out.e_norm, out.rho
        if algorithm != "alg27":
            rec.S[k] = out.S
        if algorithm == "proposed":
            rec.K[k], rec.dh[k], rec.G[k] = memory.K, memory.dh, memory.G
            rec.threshold[k] = params.tau
        elif algorithm == "alg37":
            rec.threshold[k] = params.rho_b
        else:
            rec.threshold[k] = params.threshold_factor(3) * np.linalg.norm(q, axis=-1) ** (
                params.alpha_value / params.beta)
        memory = new_memory
        xt = xt + (out.applied + d[k]) * dt
    return rec
