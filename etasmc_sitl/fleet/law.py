"""One follower's law, ticked by the fleet: the same pure step functions as the numerical study.

`FollowerLaw.tick(xt_all, dt_s)` evaluates the consensus term of this follower from every follower's
relative state (only the neighbours' rows of the coupling are non-zero), runs one step of its law (a
`laws.registry.Law`) with memory of shape (1, ...), and returns what to record and whether an event fired.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from etasmc_sitl.laws.graph import Graph
from etasmc_sitl.laws.registry import Law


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
    threshold: float      # the trigger's threshold this tick: tau (proposed), rho_b (alg37), alg27's of |q|
    cmd: np.ndarray       # (3,) the velocity to send, u_i = ut_i + u0 (paper frame), saturated
    saturated: bool = False   # the law asked for more than max_speed_m_s (cmd is scaled down to it)
    input_rel: np.ndarray | None = None   # (3,) the relative control the observer was driven by over this sample


class FollowerLaw:
    """One follower's law in the fleet: `registry.Law` (the same pure functions as the numerical study)
    with memory of shape (1, ...) and the consensus row of this follower."""

    def __init__(self, law: Law, params, graph: Graph, index: int) -> None:
        self.law = law
        self.params = law.check_params(params)
        self.index = index
        self._row = graph.coupling(params.mu)[index]      # (N,)
        self._memory = None
        self._nan3 = np.full(3, np.nan)

    def tick(self, xt_all: np.ndarray, dt_s: float, u0: np.ndarray, max_speed_m_s: float = math.inf,
             flying_rel: np.ndarray | None = None) -> Tick:
        """One law tick: xt of every follower (N, 3), the sample interval, the leader's velocity u0.
        `flying_rel`: the relative control the vehicle actually flies on over this sample when it is not this
        tick's command (a tick the ground station serves late, catching up: its command reaches the vehicle only
        after the catch-up, if at all); the observer is driven by what drives the plant. None: this tick's."""
        law, params = self.law, self.params
        xt_i = xt_all[self.index][None]
        if self._memory is None:
            self._memory = law.init(params, xt_i)
        q = -(self._row @ xt_all)[None]
        memory = self._memory
        out = law.decide(params, memory, xt_i, q)
        cmd = out.applied[0] + u0
        speed = float(np.linalg.norm(cmd))
        saturated = speed > max_speed_m_s
        if saturated:
            cmd = cmd * (max_speed_m_s / speed)
        # an observer is driven by what the vehicle was actually told (after saturation), sub-stepped
        substeps = max(1, math.ceil(dt_s / SUBSTEP_S - 1e-9))
        input_rel = cmd - u0 if flying_rel is None else np.asarray(flying_rel, float)
        self._memory = law.advance(params, memory, xt_i, q, out, dt_s, substeps=substeps,
                                   input_applied=input_rel[None], leader_velocity=np.asarray(u0, float)[None])
        if law.adaptive:
            K, dh, _ = law.internals(memory)
            K, dh = K[0], dh[0]
        else:
            K = dh = self._nan3
        return Tick(q[0], out.S[0], float(out.rho[0]), K, dh, out.ideal[0], out.applied[0], bool(out.event[0]),
                    float(out.e_norm[0]), float(law.threshold(params, q)[0]), cmd, saturated, input_rel)
