"""The one registry of the consensus laws: every algorithm the project flies or simulates, as an object.

A `Law` bundles one algorithm's pure functions behind one interface, so the numerical engines, the SITL
fleet and the missions hold a law instead of dispatching on its name:

    law = registry.law("proposed")
    memory = law.init(params, xt0)                  # params: law.params_type
    out = law.decide(params, memory, xt, q)         # StepOut at t: ideal, applied, event, |e|, S, rho, held
    memory = law.advance(params, memory, xt, q, out, dt_s, substeps=..., input_applied=...)
    law.threshold(params, q)                        # the trigger's threshold per follower
    law.internals(memory)                           # (K, dh, G) of the adaptive law, NaN for the baselines

`ALGORITHMS` is the one list of their names (the order tables and figures show them in); `check(name)`
refuses any other name, listing the accepted ones.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import baselines, proposed
from etasmc_sitl.laws.proposed import StepOut


def _no_internals(memory: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A law without adaptive gains or observer: NaN in their place, shaped as the proposed law's."""
    lead = memory.started.shape
    n = memory.held.shape[-1]
    return np.full(lead + (3,), np.nan), np.full(lead + (n,), np.nan), np.full(lead, np.nan)


@dataclass(frozen=True)
class Law:
    name: str                                       # the name in configurations, records and tables
    title: str                                      # for reports and figures
    params_type: type
    init: Callable[[Any, np.ndarray], Any]          # (params, xt0) -> memory
    decide: Callable[..., StepOut]                  # (params, memory, xt, q) -> StepOut
    advance: Callable[..., Any]                     # (params, memory, xt, q, out, dt_s, *, substeps, input_applied, leader_velocity)
    threshold: Callable[[Any, np.ndarray], np.ndarray]   # (params, q) -> (..., N)
    internals: Callable[[Any], tuple[np.ndarray, np.ndarray, np.ndarray]] = _no_internals
    has_surface: bool = True                        # an integral sliding surface S (8)

    @property
    def adaptive(self) -> bool:
        """It has adaptive gains and an observer (its internals are not NaN)."""
        return self.internals is not _no_internals

    def step(self, params: Any, memory: Any, xt: np.ndarray, q: np.ndarray, dt_s: float, *,
             substeps: int = 1, leader_velocity: np.ndarray | None = None) -> tuple[StepOut, Any]:
        """One sample: (output at t, memory at t + dt_s); `leader_velocity` for a loop observer."""
        out = self.decide(params, memory, xt, q)
        return out, self.advance(params, memory, xt, q, out, dt_s, substeps=substeps, leader_velocity=leader_velocity)

    def check_params(self, params: Any) -> Any:
        if not isinstance(params, self.params_type):
            raise ConfigError(f"{self.name}: parameters of type {type(params).__name__} given, "
                              f"expected {self.params_type.__name__}")
        return params


LAWS: dict[str, Law] = {
    "proposed": Law("proposed", "proposed (ET-ASMC with observer)", proposed.ProposedParams, proposed.init_memory,
                    proposed.decide, proposed.advance, proposed.threshold, proposed.internals),
    "alg37": Law("alg37", "Algorithm 37 (Nair et al., ET-SMC)", baselines.Alg37Params, baselines.alg37_init,
                 baselines.alg37_decide, baselines.alg37_advance, baselines.alg37_threshold),
    "alg27": Law("alg27", "Algorithm 27 (Zhu et al., ET consensus)", baselines.Alg27Params, baselines.alg27_init,
                 baselines.alg27_decide, baselines.alg27_advance, baselines.alg27_threshold, has_surface=False),
}
ALGORITHMS: tuple[str, ...] = tuple(LAWS)


def check(name: str, what: str = "algorithm") -> str:
    """`name` if it is a known algorithm, else ConfigError naming it and the accepted ones."""
    if name not in LAWS:
        raise ConfigError(f"{what} {name!r}: accepted are {', '.join(ALGORITHMS)}")
    return name


def law(name: str) -> Law:
    return LAWS[check(name)]
