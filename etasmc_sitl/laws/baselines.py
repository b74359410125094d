"""The paper's two baselines, as pure functions with the same shape as the proposed law's: init, decide
(the output at t), advance (the memory at t + dt_s), threshold; `registry.LAWS` wraps them.

Algorithm 37 (Nair et al.), event-triggered SMC consensus:
    ut = q^eta - K1 sw(S) - K2 S,  S = xt - integral q^eta (same surface (8)),
    event when |held - ideal| > rho_b.
    Its design rule needs the disturbance bound D: lambda_min(K1) > D and rho_b < lambda_min(K1) - D.
    The configuration states D and two design factors, and K1, rho_b are derived from them here:
    K1 = k1_factor * D (k1_factor > 1), rho_b = rho_b_fraction * (K1 - D) (0 < fraction < 1).
    No observer, no adaptation. The paper writes its trigger as `|e| <= rho_b` (the condition that
    holds between events); the event is its violation.
    Switching: the paper's sign(); the same `sign | tanh(beta S)` choice as the proposed law is offered,
    because with sign() every zero crossing of S flips the held sign and fires (ALGORITHM.md item 7).

Algorithm 27 (Zhu et al.), event-triggered consensus:
    ut = gamma q(t_k)^alpha,  e = q(t_k)^alpha - q(t)^alpha,
    event when |e| >= (eps / n^((1-beta)/2))^(1/beta) |q|^(alpha/beta),  alpha in (0,1), beta in (0,1].
    Our copy's `(...)^(1/beta)` on e is garbled; with beta = 1 (the default) every reading agrees.
"""

from __future__ import annotations

from dataclasses import dataclass
from fractions import Fraction
from typing import NamedTuple

import numpy as np

from etasmc_sitl.validate import choice, in_range, positive
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.power import fracpow, odd_ratio
from etasmc_sitl.laws.proposed import SWITCHING, StepOut, switch
from etasmc_sitl.laws.trigger import zoh_trigger


@dataclass(frozen=True)
class Alg37Params:
    disturbance_bound: float = 0.866     # D: the stated bound on |d_i| the design needs
    k1_factor: float = 1.5               # K1 = k1_factor * D, > 1 by the rule lambda_min(K1) > D
    rho_b_fraction: float = 0.5          # rho_b = fraction * (K1 - D), in (0, 1) by rho_b < K1 - D
    K2: float = 0.08
    mu: float = 0.1
    eta: str = "5/7"
    switching: str = "tanh"
    beta: float = 10.0

    def __post_init__(self) -> None:
        positive("disturbance_bound", self.disturbance_bound)
        v = positive("k1_factor", self.k1_factor)
        if v <= 1:
            raise ConfigError(
                f"k1_factor = {self.k1_factor!r}: must be > 1 (Algorithm 37's rule lambda_min(K1) > D)")
        in_range("rho_b_fraction", self.rho_b_fraction, 0.0, 1.0)
        positive("K2", self.K2)
        positive("mu", self.mu)
        object.__setattr__(self, "_eta", odd_ratio("eta", self.eta))
        choice("switching", self.switching, SWITCHING)
        positive("beta", self.beta)

    @property
    def K1(self) -> float:
        return self.k1_factor * self.disturbance_bound

    @property
    def rho_b(self) -> float:
        return self.rho_b_fraction * (self.K1 - self.disturbance_bound)

    @property
    def eta_value(self) -> float:
        return float(self._eta)

    def kernel_values(self, n: int = 3) -> dict[str, float]:
        """Every number the law uses, by name, as plain floats (the compiled engine's parameter vector)."""
        return {"eta": self.eta_value, "K1": self.K1, "K2": self.K2, "rho_b": self.rho_b,
                "tanh": 1.0 if self.switching == "tanh" else 0.0, "beta": self.beta}


@dataclass(frozen=True)
class Alg27Params:
    gamma: float = 1.0
    alpha: str = "5/7"
    eps: float = 0.35
    beta: float = 1.0
    mu: float = 0.1

    def __post_init__(self) -> None:
        positive("gamma", self.gamma)
        object.__setattr__(self, "_alpha", odd_ratio("alpha", self.alpha, 0.0, 1.0))
        positive("eps", self.eps)
        in_range("beta", self.beta, 0.0, 1.0, hi_open=False)
        positive("mu", self.mu)

    @property
    def alpha_value(self) -> float:
        return float(self._alpha)

    @property
    def alpha_fraction(self) -> Fraction:
        return self._alpha

    def threshold_factor(self, n: int) -> float:
        """(eps / n^((1-beta)/2))^(1/beta)."""
        return (self.eps / n ** ((1 - self.beta) / 2)) ** (1 / self.beta)

    def kernel_values(self, n: int = 3) -> dict[str, float]:
        """Every number the law uses, by name, as plain floats (the compiled engine's parameter vector)."""
        return {"alpha": self.alpha_value, "gamma": self.gamma, "threshold_factor": self.threshold_factor(n),
                "beta": self.beta}


class SmcMemory(NamedTuple):
    integral: np.ndarray
    held: np.ndarray
    started: np.ndarray


class HoldMemory(NamedTuple):
    held: np.ndarray      # for Alg 27: the held q^alpha
    started: np.ndarray


def alg37_init(params: Alg37Params, xt0: np.ndarray) -> SmcMemory:
    del params
    xt0 = np.asarray(xt0, dtype=float)
    return SmcMemory(np.zeros_like(xt0), np.zeros_like(xt0), np.zeros(xt0.shape[:-1], dtype=bool))


def alg37_decide(params: Alg37Params, memory: SmcMemory, xt: np.ndarray, q: np.ndarray) -> StepOut:
    q_eta = fracpow(q, params.eta_value)
    S = xt - memory.integral
    ideal = q_eta - params.K1 * switch(S, params.switching, params.beta) - params.K2 * S
    applied, event, e_norm = zoh_trigger(memory.held, ideal, params.rho_b, memory.started)
    rho = np.full(xt.shape[:-1], params.K1)
    return StepOut(ideal, applied, event, e_norm, S, rho, applied, q_eta)


def alg37_advance(params: Alg37Params, memory: SmcMemory, xt: np.ndarray, q: np.ndarray, out: StepOut,
                  dt_s: float, *, substeps: int = 1, input_applied: np.ndarray | None = None,
                  leader_velocity: np.ndarray | None = None) -> SmcMemory:
    """The surface's integral advances; no observer, so what the plant received does not matter."""
    del xt, substeps, input_applied, leader_velocity
    return SmcMemory(memory.integral + out.q_pow * dt_s, out.held, np.ones_like(memory.started))


def alg37_threshold(params: Alg37Params, q: np.ndarray) -> np.ndarray:
    return np.full(q.shape[:-1], float(params.rho_b))


def alg27_init(params: Alg27Params, xt0: np.ndarray) -> HoldMemory:
    del params
    xt0 = np.asarray(xt0, dtype=float)
    return HoldMemory(np.zeros_like(xt0), np.zeros(xt0.shape[:-1], dtype=bool))


def alg27_threshold(params: Alg27Params, q: np.ndarray) -> np.ndarray:
    """(eps / n^((1-beta)/2))^(1/beta) |q|^(alpha/beta)."""
    n = q.shape[-1]
    return params.threshold_factor(n) * np.linalg.norm(q, axis=-1) ** (params.alpha_value / params.beta)


def alg27_decide(params: Alg27Params, memory: HoldMemory, xt: np.ndarray, q: np.ndarray) -> StepOut:
    q_alpha = fracpow(q, params.alpha_value)
    held_q, event, e_norm = zoh_trigger(memory.held, q_alpha, alg27_threshold(params, q), memory.started,
                                        inclusive=True)
    zeros = np.zeros(xt.shape[:-1])
    return StepOut(params.gamma * q_alpha, params.gamma * held_q, event, e_norm, np.full_like(xt, np.nan), zeros,
                   held_q, q_alpha)


def alg27_advance(params: Alg27Params, memory: HoldMemory, xt: np.ndarray, q: np.ndarray, out: StepOut,
                  dt_s: float, *, substeps: int = 1, input_applied: np.ndarray | None = None,
                  leader_velocity: np.ndarray | None = None) -> HoldMemory:
    """Memoryless between events: only the held q^alpha."""
    del params, xt, q, dt_s, substeps, input_applied, leader_velocity
    return HoldMemory(out.held, np.ones_like(memory.started))
