"""Fixed-step integration of the numerical study: followers dxt_i/dt = ut_i + d_i(t) (36).

Two engines compute the same thing:
- "numpy": steps the pure law functions of `etasmc_sitl.laws` one sample at a time (the reference,
  the same code the SITL fleet runs each tick);
- "numba": the fused, compiled loop of `kernels.py`, cross-checked against "numpy" in the tests, used
  by default because the study is 30001 samples per algorithm and a sweep is thousands of scenarios.

Integration: explicit Euler at dt_s for the plant and the law memories (the paper used a 1 ms fixed
step in Simulink). Sample k is t_k = k dt_s; the control decided at t_k is applied on [t_k, t_k+1).

Communication (`[communication]`, laws.broadcast): "continuous", every follower reads its neighbours' states at
every sample (each follower someone hears sends a message per sample); "event", at each sample first every
follower whose broadcast trigger fires sends its state, then each law reads its own state and the neighbours'
last broadcasts. `RunRecord.broadcast` marks the messages sent.
"""

from __future__ import annotations

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import broadcast, registry
from etasmc_sitl.laws.graph import consensus_term
from etasmc_sitl.numerics import kernels
from etasmc_sitl.numerics.scenario import Scenario
from etasmc_sitl.runlog.records import RunRecord

ENGINES = ("numba", "numpy")


def simulate(scenario: Scenario, algorithm: str, engine: str = "numba") -> RunRecord:
    """Run one algorithm on one scenario and record every sample. A law without a compiled kernel
    (`registry.Law.kernel` None) runs on the numpy engine whichever is asked."""
    law = registry.law(algorithm)
    if engine not in ENGINES:
        raise ConfigError(f"engine {engine!r}: accepted are {', '.join(ENGINES)}")
    if engine == "numpy" or law.kernel is None:
        return _simulate_numpy(scenario, algorithm)
    return kernels.simulate_recorded(scenario, algorithm)


def _simulate_numpy(scenario: Scenario, algorithm: str) -> RunRecord:
    T = scenario.time.n_samples
    dt = scenario.time.dt_s
    t = np.arange(T) * dt
    x0, u0 = scenario.leader.position_velocity(t)
    d = scenario.disturbance.at(t)
    graph = scenario.graph.graph
    N = graph.n_followers
    xt = scenario.initial_relative_state()
    law = registry.law(algorithm)
    params = scenario.params(algorithm)
    memory = law.init(params, xt)
    H = graph.coupling(params.mu)

    comm = scenario.communication
    heard = broadcast.listened(graph.adjacency)
    xb, sent = xt.copy(), np.zeros(N, bool)     # the states each follower broadcast last

    nan3 = np.full((T, N, 3), np.nan)
    rec = RunRecord(algorithm, dt, t, x0, u0, d, np.empty((T, N, 3)), nan3.copy(), np.zeros((T, N)), nan3.copy(),
                    nan3.copy(), np.full((T, N), np.nan), np.empty((T, N, 3)), np.empty((T, N, 3)),
                    np.empty((T, N, 3)), np.zeros((T, N), bool), np.empty((T, N)), np.empty((T, N)),
                    broadcast=np.zeros((T, N), bool))
    for k in range(T):
        if comm.event:
            due = broadcast.due(xt, xb, sent, comm.threshold_m(t[k]))
            xb[due], sent = xt[due], sent | due
            rec.broadcast[k] = due & heard
            q = broadcast.heard_consensus_term(H, xt, xb)
        else:
            rec.broadcast[k] = heard
            q = consensus_term(H, xt)
        out = law.decide(params, memory, xt, q)
        rec.xt[k], rec.q[k], rec.ideal[k], rec.applied[k] = xt, q, out.ideal, out.applied
        rec.event[k], rec.e_norm[k], rec.rho[k], rec.S[k] = out.event, out.e_norm, out.rho, out.S
        rec.K[k], rec.dh[k], rec.G[k] = law.internals(memory)
        rec.threshold[k] = law.threshold(params, q)
        memory = law.advance(params, memory, xt, q, out, dt)
        xt = xt + (out.applied + d[k]) * dt
    return rec
