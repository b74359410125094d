"""One follower's law, ticked by the fleet: the same pure step functions as the numerical study.

`FollowerLaw.tick(xt_all, dt_s)` evaluates the consensus term of this follower from every follower's
relative state (only the neighbours' rows of the coupling are non-zero), runs one step of the chosen
law with memory of shape (1, ...), and returns what to record and whether an event fired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from etasmc_sitl.laws import baselines, proposed
from etasmc_sitl.laws.graph import Graph


SUBSTEP_S = 0.01    # the observer's integration step inside a tick (its fastest mode is ~1 s: 10 ms is plenty)


@dataclass(frozen=True, slots=True)
class Tick:
    q: np.ndarray         # (3,) consensus term (7)
    S: np.ndarray         # (3,) sliding surface (NaN for alg27)
    rho: float
    K: np.ndarray         # (3,) adaptive gains (NaN for baselines)
    dh: np.ndarray        # (3,) disturbance estimate (NaN for baselines)
    ideal: np.ndarray     # (3,) ideal relative control
    applied: np.ndarray   # (3,) held relative control ut_i
    event: bool
    e_norm: float
    cmd: np.ndarray       # (3,) the velocity to send, u_i = ut_i + u0 (paper frame), saturated
    saturated: bool = False   # the law asked for more than max_speed_m_s (cmd is scaled down to it)


class FollowerLaw:
    def __init__(self, algorithm: str, params, graph: Graph, index: int) -> None:
        self.algorithm = algorithm
        self.params = params
        self.index = index
        self._row = graph.coupling(params.mu)[index]      # (N,)
        self._memory = None
        self._step = {"proposed": proposed.step, "alg37": baselines.alg37_step,
                      "alg27": baselines.alg27_step}[algorithm]

    def _init(self, xt_i: np.ndarray):
        if self.algorithm == "proposed":
            return proposed.init_memory(self.params, xt_i[None])
        if self.algorithm == "alg37":
            return baselines.alg37_init(xt_i[None])
        return baselines.alg27_init(xt_i[None])

    def tick(self, xt_all: np.ndarray, dt_s: float, u0: np.ndarray, max_speed_m_s: float = math.inf) -> Tick:
        """One law tick: xt of every follower (N, 3), the sample interval, the leader's velocity u0."""
        xt_i = xt_all[self.index]
        if self._memory is None:
            self._memory = self._init(xt_i)
        q = -(self._row @ xt_all)
        memory = self._memory
        if self.algorithm == "proposed":
            out = proposed.decide(self.params, memory, xt_i[None], q[None])
        else:
            out, self._memory = self._step(self.params, memory, xt_i[None], q[None], dt_s)
        cmd = out.applied[0] + u0
        speed = float(np.linalg.norm(cmd))
        saturated = speed > max_speed_m_s
        if saturated:
            cmd = cmd * (max_speed_m_s / speed)
        if self.algorithm == "proposed":
            # the observer is driven by what the vehicle was actually told (after saturation)
            substeps = max(1, math.ceil(dt_s / SUBSTEP_S - 1e-9))
            self._memory = proposed.advance(self.params, memory, xt_i[None], q[None], out, dt_s,
                                            substeps=substeps, input_applied=(cmd - u0)[None])
        nan3 = np.full(3, np.nan)
        K = memory.K[0] if self.algorithm == "proposed" else nan3
        dh = memory.dh[0] if self.algorithm == "proposed" else nan3
        return Tick(q, out.S[0], float(out.rho[0]), K, dh, out.ideal[0], out.applied[0], bool(out.event[0]),
                    float(out.e_norm[0]), cmd, saturated)
