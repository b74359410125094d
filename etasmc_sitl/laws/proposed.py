"""The proposed law: event-triggered adaptive sliding-mode consensus with a disturbance observer.

Symbols (paper equation numbers; ALGORITHM.md items 1-7):
- xt   relative state x_i - x0 + delta_i (36); q the consensus term (7), computed by `graph.consensus_term`
- S    integral sliding surface (8): S = xt - integral q^eta; `integral` is that integral, integrated from
       the continuously evaluated q (not the held one), as dS/dt = dxt/dt - q^eta in (21)
- rho  adaptive switching gain (10): rho = K0 + K1 |xt| + K2 |xt|^2 + tau
- K    the gains K_j (11): dK_j/dt = |S| |xt|^j - alpha_j K_j, K_j(0) > 0, one set per follower
- xh, dh, G  the adaptive multivariable disturbance observer (4)-(5) on the relative dynamics:
       dxh/dt = -k1 E/|E|^(1/2) - k2 E + dh + ut,  ddh/dt = -k3 E/|E| - k4 E,  E = xh - xt,
       k1 = c1 G^(1/2), k2 = c2 G, k3 = c3 G, k4 = c4 G^2,  dG/dt = |E| - alpha_g G.
       |E| is never exactly zero in floating point but can underflow the divisions; they are guarded by
       `observer_eps` (|E| + eps in the denominators), which changes nothing measurable.
       ut fed to the observer is the control actually applied (held), which is what drives the plant.
       With `observer = "loop"` (a flight variant, not the paper's) the model (4) is driven by the vehicle's
       velocity as a first-order model of its closed velocity loop predicts it, vm' = (u - vm)/T with
       u = ut + u0 the velocity command and T = `loop_tau_s` (identified from the plant's step response),
       relative to the leader: dxh/dt = ... + dh + (vm - u0). With `loop_delay_s` = L > 0 the loop's dead
       time (the identified step's L plus the link's latency) is a first-order lag before it: vc' = (u - vc)/L,
       vm' = (vc - vm)/T (a lag standing in for the dead time; T is then the step's own T, not T + L).
       On a vehicle whose velocity follows the
       command with a lag, the paper's model reads that lag as a disturbance and feeds it back; this one
       estimates only what the loop model does not explain (the wind, and the model's error).
- ideal control (13): ut = q^eta - rho sw(S) - Lambda S - dh, sw = sign or tanh(beta S) (item 7)
- event trigger (14)-(16): applied = ideal sampled at the last event and held; event when |held - ideal| > tau.

`decide` and `advance` are pure: arrays and memory in, the output at t or the memory at t + dt_s out
(one explicit Euler step of length dt_s, the integration the fixed-step study uses, 1 ms in the paper);
`registry.LAWS["proposed"]` wraps them, with the baselines', behind one interface.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fractions import Fraction
from typing import NamedTuple

import numpy as np

from etasmc_sitl.validate import array, choice, positive
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws.power import fracpow, odd_ratio, vnorm
from etasmc_sitl.laws.trigger import zoh_trigger

SWITCHING = ("tanh", "sign")
# The disturbance observer (4)-(5): "paper" as printed; "off": no observer (dh = 0 throughout); "floor": as
# printed, but the gains k1..k4 are computed from max(G, G_floor), so that they cannot leak below what the
# disturbance's rate needs (with the paper's gains dG/dt = |E| - alpha_g G holds G near 1-1.7 and the estimate
# barely tracks: issue 11, README "The observer").
# "loop": the flight variant above (docs/replication.md, item 4); "loop_floor": "loop" with the gains of "floor".
OBSERVERS = ("paper", "off", "floor", "loop", "loop_floor")
LOOP_OBSERVERS = ("loop", "loop_floor")     # the variants that model the vehicle's velocity loop
_POWERS = np.arange(3.0)


@dataclass(frozen=True)
class ProposedParams:
    tau: float = 0.35                      # event threshold and the constant of (10)
    Lambda: list[float] | float = 0.08     # diag of the reaching-law gain, scalar or (n,)
    mu: float = 0.1
    eta: str = "5/7"
    alpha: list[float] = field(default_factory=lambda: [0.1, 0.1, 0.1])   # alpha_0..2 of (11)
    K_init: list[float] = field(default_factory=lambda: [0.25, 0.05, 0.01])  # K_0..2(0)
    c1: float = 0.3
    c2: float = 0.3
    c3: float = 0.5
    c4: float = 0.5
    alpha_g: float = 0.1
    G_init: float = 0.25
    switching: str = "tanh"
    beta: float = 10.0                     # slope of tanh(beta S); unused with "sign"
    observer_eps: float = 1e-9
    observer: str = "paper"                # OBSERVERS: the observer as printed, none, or with a floor on G
    G_floor: float = 2.0                   # with observer = "floor": the gains use max(G, G_floor)
    # with observer = "loop": the velocity loop's time constant T (> 0) and its dead time L as a lag before T
    # (0: none), each one number for every axis or (x, y, z): a PX4 vehicle's vertical loop is faster
    loop_tau_s: list[float] | float = 0.0
    loop_delay_s: list[float] | float = 0.0

    def __post_init__(self) -> None:
        positive("tau", self.tau)
        lam = np.atleast_1d(array("Lambda", self.Lambda, (3,) if np.ndim(self.Lambda) else (), positive_entries=True))
        object.__setattr__(self, "_lambda", lam)
        positive("mu", self.mu)
        object.__setattr__(self, "_eta", odd_ratio("eta", self.eta))
        array("alpha", self.alpha, (3,), positive_entries=True)
        array("K_init", self.K_init, (3,), positive_entries=True)
        for name in ("c1", "c2", "c3", "c4", "alpha_g", "G_init", "beta", "observer_eps", "G_floor"):
            positive(name, getattr(self, name))
        choice("switching", self.switching, SWITCHING)
        choice("observer", self.observer, OBSERVERS)
        for name, what in (("loop_tau_s", "a time constant"), ("loop_delay_s", "a dead time")):
            value = getattr(self, name)
            v = np.asarray(value, float) if np.ndim(value) <= 1 else np.full(0, np.nan)
            if v.shape not in ((), (3,)) or not (np.isfinite(v).all() and (v >= 0).all()):
                raise ConfigError(f"{name} = {value!r}: expected {what} >= 0 s, one number or three (x, y, z)")
            object.__setattr__(self, f"_{name}", np.broadcast_to(v, (3,)).copy())
        if self.observer in LOOP_OBSERVERS and not (self._loop_tau_s > 0).all():
            raise ConfigError(f"observer = {self.observer!r} needs loop_tau_s > 0: the time constant (s) of the "
                              "vehicle's closed velocity loop, e.g. T + L from benchmarks/velocity_loop.py")
        check_observer_gains(self.c1, self.c2, self.c3, self.c4)
        object.__setattr__(self, "_loop_steps", {})

    def loop_steps(self, h_s: float) -> tuple[np.ndarray, np.ndarray]:
        """The "loop" observer's two lags' exact steps over h_s, per axis, (1 - exp(-h/T), 1 - exp(-h/L), 1 where
        L = 0: vc = u): computed once per step length (a fleet tick would otherwise pay two exp and two where)."""
        steps = self._loop_steps.get(h_s)
        if steps is None:
            L = self._loop_delay_s
            steps = (1.0 - np.exp(-h_s / self._loop_tau_s),
                     np.where(L > 0, 1.0 - np.exp(-h_s / np.where(L > 0, L, 1.0)), 1.0))
            if len(self._loop_steps) < 64:
                self._loop_steps[h_s] = steps
        return steps

    @property
    def eta_value(self) -> float:
        return float(self._eta)

    @property
    def eta_fraction(self) -> Fraction:
        return self._eta

    @property
    def lambda_diag(self) -> np.ndarray:
        return self._lambda

    def kernel_values(self, n: int = 3) -> dict[str, float]:
        """Every number the law uses, by name, as plain floats (the compiled engine's parameter vector)."""
        lam = np.broadcast_to(self.lambda_diag, (3,))
        return {"tau": self.tau, "lambda_x": lam[0], "lambda_y": lam[1], "lambda_z": lam[2], "eta": self.eta_value,
                "alpha_0": self.alpha[0], "alpha_1": self.alpha[1], "alpha_2": self.alpha[2],
                "K0_init": self.K_init[0], "K1_init": self.K_init[1], "K2_init": self.K_init[2],
                "c1": self.c1, "c2": self.c2, "c3": self.c3, "c4": self.c4, "alpha_g": self.alpha_g,
                "G_init": self.G_init, "tanh": 1.0 if self.switching == "tanh" else 0.0, "beta": self.beta,
                "observer_eps": self.observer_eps, "observer_on": 0.0 if self.observer == "off" else 1.0,
                "G_gain_floor": self.gain_floor}

    @property
    def gain_floor(self) -> float:
        """The least G the observer's gains are computed from (0: none, as printed)."""
        return float(self.G_floor) if self.observer in ("floor", "loop_floor") else 0.0


def check_observer_gains(c1: float, c2: float, c3: float, c4: float) -> None:
    """Condition (6): 9 c1^2 c2^2 + 8 c2^2 c3 < 4 c3 c4, else ConfigError with both sides."""
    lhs = 9 * c1**2 * c2**2 + 8 * c2**2 * c3
    rhs = 4 * c3 * c4
    if not lhs < rhs:
        raise ConfigError(
            f"observer gains c1={c1}, c2={c2}, c3={c3}, c4={c4} break condition (6): "
            f"9 c1^2 c2^2 + 8 c2^2 c3 = {lhs:.6g} must be < 4 c3 c4 = {rhs:.6g}"
        )


class ProposedMemory(NamedTuple):
    integral: np.ndarray  # (..., N, n)  integral of q^eta, so S = xt - integral
    K: np.ndarray         # (..., N, 3)
    xh: np.ndarray        # (..., N, n)
    dh: np.ndarray        # (..., N, n)
    G: np.ndarray         # (..., N)
    held: np.ndarray      # (..., N, n)
    started: np.ndarray   # (..., N) bool: an event has happened (the first sample always fires)
    vm: np.ndarray        # (..., N, n) observer "loop": the modelled vehicle velocity (absolute)
    vc: np.ndarray        # (..., N, n) observer "loop" with loop_delay_s: the command through the dead-time lag


class StepOut(NamedTuple):
    ideal: np.ndarray     # (..., N, n)
    applied: np.ndarray   # (..., N, n)
    event: np.ndarray     # (..., N) bool
    e_norm: np.ndarray    # (..., N) |held - ideal| compared with the threshold
    S: np.ndarray         # (..., N, n) (NaN for a law without a sliding surface)
    rho: np.ndarray       # (..., N)
    held: np.ndarray      # (..., N, n) what the trigger holds until the next event (the applied control,
                          # except for Alg 27, which holds q^alpha and applies gamma times it)
    q_pow: np.ndarray     # (..., N, n) q^eta (q^alpha for Alg 27), computed once for decide and advance


def init_memory(params: ProposedParams, xt0: np.ndarray) -> ProposedMemory:
    """Memory at t = 0: integral 0 (so S(0) = xt(0)), K(0), observer started on the state, dh = 0."""
    xt0 = np.asarray(xt0, dtype=float)
    lead = xt0.shape[:-1]
    return ProposedMemory(
        integral=np.zeros_like(xt0),
        K=np.broadcast_to(np.asarray(params.K_init, dtype=float), lead + (3,)).copy(),
        xh=xt0.copy(),
        dh=np.zeros_like(xt0),
        G=np.full(lead, float(params.G_init)),
        held=np.zeros_like(xt0),
        started=np.zeros(lead, dtype=bool),
        vm=np.zeros_like(xt0),   # observer "loop": the vehicle hovers when the law starts
        vc=np.zeros_like(xt0),
    )


def switch(S: np.ndarray, switching: str, beta: float) -> np.ndarray:
    return np.tanh(beta * S) if switching == "tanh" else np.sign(S)


def observer_derivatives(params: ProposedParams, xh: np.ndarray, dh: np.ndarray, G: np.ndarray,
                         xt: np.ndarray, ut: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-hand sides of (4)-(5): (dxh/dt, ddh/dt, dG/dt)."""
    E = xh - xt
    En = vnorm(E)[..., None]
    Gc = np.maximum(G, params.gain_floor)[..., None]
    k1, k2, k3, k4 = params.c1 * np.sqrt(Gc), params.c2 * Gc, params.c3 * Gc, params.c4 * Gc**2
    eps = params.observer_eps
    dxh = -k1 * E / np.sqrt(En + eps) - k2 * E + dh + ut
    ddh = -k3 * E / (En + eps) - k4 * E
    dG = En[..., 0] - params.alpha_g * G
    return dxh, ddh, dG


def decide(params: ProposedParams, memory: ProposedMemory, xt: np.ndarray, q: np.ndarray) -> StepOut:
    """The law's output at one sample: S (8), rho (10), ideal control (13), the trigger (14)-(16)."""
    q_eta = fracpow(q, params.eta_value)
    S = xt - memory.integral
    xn = vnorm(xt)
    K = memory.K
    rho = K[..., 0] + K[..., 1] * xn + K[..., 2] * xn**2 + params.tau
    ideal = q_eta - rho[..., None] * switch(S, params.switching, params.beta) - params.lambda_diag * S - memory.dh
    applied, event, e_norm = zoh_trigger(memory.held, ideal, params.tau, memory.started)
    return StepOut(ideal, applied, event, e_norm, S, rho, applied, q_eta)


def threshold(params: ProposedParams, q: np.ndarray) -> np.ndarray:
    """The trigger's threshold per follower: tau (16)."""
    return np.full(q.shape[:-1], float(params.tau))


def advance(params: ProposedParams, memory: ProposedMemory, xt: np.ndarray, q: np.ndarray, out: StepOut,
            dt_s: float, *, substeps: int = 1, input_applied: np.ndarray | None = None,
            leader_velocity: np.ndarray | None = None) -> ProposedMemory:
    """Memory at t + dt_s: the ODEs (11), (4)-(5) and the integral of (8) by explicit Euler in `substeps`
    equal steps, with xt, q and the applied control held over the sample (they are sampled signals).
    The numerical study samples at 1 ms with one Euler step; the fleet's law ticks at 20-50 Hz and
    sub-steps the memory at a few ms, because the observer's gains grow with G and explicit Euler at
    50 ms would not follow (4)-(5).

    `input_applied` is the relative control the plant actually received when it differs from the law's
    held output (a vehicle whose commands are saturated): the observer's model (4) must be driven by
    what drives the plant, or it reads the saturation as a disturbance and winds up. The held value
    the trigger compares against stays the law's own.

    `leader_velocity` (u0, (..., n) or (n,)) is needed by the "loop" observer only: its velocity model is
    driven by the absolute command ut + u0 and enters (4) relative to the leader (zero when not given).
    """
    q_eta = out.q_pow
    xn = vnorm(xt)
    Sn = vnorm(out.S)
    xpow = xn[..., None] ** _POWERS   # (1, |xt|, |xt|^2)
    alpha = np.asarray(params.alpha)
    ut = out.applied if input_applied is None else input_applied
    h = dt_s / substeps
    K = memory.K
    for _ in range(substeps):
        dK = Sn[..., None] * xpow - alpha * K
        K = K + dK * h
    xh, dh, G, vm, vc = observe(params, memory.xh, memory.dh, memory.G, memory.vm, memory.vc, xt, ut, dt_s,
                                substeps=substeps, leader_velocity=leader_velocity)
    return ProposedMemory(integral=memory.integral + q_eta * dt_s, K=K, xh=xh, dh=dh, G=G, held=out.held,
                          started=np.ones_like(memory.started), vm=vm, vc=vc)


def observe(params: ProposedParams, xh: np.ndarray, dh: np.ndarray, G: np.ndarray, vm: np.ndarray,
            vc: np.ndarray, xt: np.ndarray, ut: np.ndarray, dt_s: float, *, substeps: int = 1,
            leader_velocity: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
    """The observer (4)-(5) over one sample of length dt_s in `substeps` Euler steps, xt and the applied
    relative control ut held: (xh, dh, G, vm, vc) at t + dt_s (unchanged with observer = "off")."""
    if params.observer == "off":
        return xh, dh, G, vm, vc
    h = dt_s / substeps
    loop = params.observer in LOOP_OBSERVERS
    if loop:
        u0 = 0.0 if leader_velocity is None else leader_velocity     # broadcast against ut by the arithmetic
        cmd = ut + u0
        lag, lag_delay = params.loop_steps(h)
    for _ in range(substeps):
        drive = (vm - u0) if loop else ut
        dxh, ddh, dG = observer_derivatives(params, xh, dh, G, xt, drive)
        xh, dh, G = xh + dxh * h, dh + ddh * h, G + dG * h
        if loop:
            vc = vc + (cmd - vc) * lag_delay
            vm = vm + (vc - vm) * lag
    return xh, dh, G, vm, vc


def internals(memory: ProposedMemory) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K (..., N, 3), dh (..., N, n), G (..., N)) for the records."""
    return memory.K, memory.dh, memory.G
