"""The compiled engine: the laws of `etasmc_sitl.laws` fused with the plant into one numba loop.

Same equations, same order of evaluation and the same explicit Euler steps as `engine._simulate_numpy`
(which steps the pure numpy laws); tests/numerics/test_engines.py checks they agree sample by sample.
A batch of B scenarios of one algorithm runs per call (`prange` over scenarios); the graph of each
scenario is a CSR matrix of the coupling H = Omega (L + B), so the cost is O(N + edges) per step.

Two modes: `simulate_recorded` keeps every sample of one scenario (for table1 and plots);
`run_batch_stats` keeps only the per-follower statistics of Table 1 (for sweeps and benchmarks).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.laws import broadcast, registry
from etasmc_sitl.laws.registry import KernelCode
from etasmc_sitl.numerics.scenario import Scenario
from etasmc_sitl.runlog.records import RunRecord
from etasmc_sitl.runlog.stats import LATE_S, TRANSIENT_S

# The branches of `_scenario_loop`, one per kind of law (`registry.KernelCode`; a law names its own in
# `Law.kernel`). numba freezes these globals into its cached machine code: they are literals of this file.
PROPOSED, ALG37, ALG27 = int(KernelCode.ADAPTIVE_SMC), int(KernelCode.FIXED_SMC), int(KernelCode.HELD_POWER)
N_PARAMS = 24
N_STATS = 10  # events, min_gap, max_gap, min_gap_after_transient, sum|xt|, max|xt|, broadcasts, sum|xt| from
#               late_s, min and max inter-broadcast gap
_NJIT = dict(cache=True, fastmath=False, nogil=True)

# The parameter vector P each branch reads: one named index per entry of the layout the registry gives its laws
# (`Law.kernel.layout`, the names of the parameters' `kernel_values()`, in order: `pack_params` checks the two
# agree, and `_check_layouts` below that these indices read that layout, at import). A change of layout is a
# change of this file, which also refreshes numba's cache.
(PR_TAU, PR_LAMBDA_X, PR_LAMBDA_Y, PR_LAMBDA_Z, PR_ETA, PR_ALPHA_0, PR_ALPHA_1, PR_ALPHA_2, PR_K0_INIT, PR_K1_INIT,
 PR_K2_INIT, PR_C1, PR_C2, PR_C3, PR_C4, PR_ALPHA_G, PR_G_INIT, PR_TANH, PR_BETA, PR_OBSERVER_EPS, PR_OBSERVER_ON,
 PR_G_GAIN_FLOOR) = range(22)
A37_ETA, A37_K1, A37_K2, A37_RHO_B, A37_TANH, A37_BETA = range(6)
A27_ALPHA, A27_GAMMA, A27_THRESHOLD_FACTOR, A27_BETA = range(4)
_INDEX_PREFIX = {PROPOSED: "PR_", ALG37: "A37_", ALG27: "A27_"}


def _check_layouts() -> None:
    """Each law's layout (registry) against the named indices of its branch here: the same names, in order."""
    for law in registry.LAWS.values():
        if law.kernel is None:
            continue
        prefix = _INDEX_PREFIX.get(int(law.kernel.code))
        if prefix is None:
            raise ConfigError(f"{law.name}: kernel code {law.kernel.code!r} has no branch in numerics/kernels.py")
        named = sorted((v, k[len(prefix):].lower()) for k, v in globals().items()
                       if k.startswith(prefix) and isinstance(v, int))
        if [n for _, n in named] != [n.lower() for n in law.kernel.layout] or len(law.kernel.layout) > N_PARAMS:
            raise ConfigError(f"{law.name}: the registry's kernel layout {law.kernel.layout} is not what "
                              f"numerics/kernels.py reads ({', '.join(prefix + n.upper() for _, n in named)})")


_check_layouts()


def kernel_of(algorithm: str) -> registry.Kernel:
    """The law's compiled kernel, or ConfigError for a law that has none (it runs on the numpy engine)."""
    law = registry.law(algorithm)
    if law.kernel is None:
        raise ConfigError(f"{algorithm}: the law has no compiled kernel (registry: kernel = None); run it on "
                          "engine 'numpy'")
    return law.kernel


def pack_params(scenario: Scenario, algorithm: str) -> np.ndarray:
    """The algorithm's parameters as the flat float vector the kernel reads, entry by entry by name."""
    values = scenario.params(algorithm).kernel_values(n=3)
    layout = kernel_of(algorithm).layout
    if tuple(values) != layout:
        raise ConfigError(f"{algorithm}: the parameters' kernel_values() give {tuple(values)}, the kernel reads "
                          f"{layout}")
    p = np.zeros(N_PARAMS)
    p[:len(layout)] = [values[name] for name in layout]
    return p


def csr_coupling(H: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rows, cols = np.nonzero(H)
    indptr = np.zeros(H.shape[0] + 1, dtype=np.int64)
    np.add.at(indptr, rows + 1, 1)
    return np.cumsum(indptr), cols.astype(np.int64), H[rows, cols].astype(float)


def dist_params(scenario: Scenario) -> np.ndarray:
    d = scenario.disturbance
    return np.array([d.amplitude, d.w1_rad_s, d.w2_rad_s])


def comm_params(scenario: Scenario) -> np.ndarray:
    """[communication] as the kernel reads it: event mode (1/0), c0_m, c1_m, alpha_1_s."""
    c = scenario.communication
    return np.array([1.0 if c.event else 0.0, c.c0_m, c.c1_m, c.alpha_1_s])


def heard_flags(scenario: Scenario) -> np.ndarray:
    """(N,) 1.0 for a follower some follower hears (laws.broadcast.listened), else 0.0."""
    return broadcast.listened(scenario.graph.graph.adjacency).astype(float)


@numba.njit(**_NJIT)
def _fracpow(x, eta):
    if x > 0.0:
        return x ** eta
    if x < 0.0:
        return -((-x) ** eta)
    return 0.0


@numba.njit(**_NJIT)
def _sw(s, tanh_mode, beta):
    if tanh_mode:
        return math.tanh(beta * s)
    if s > 0.0:
        return 1.0
    if s < 0.0:
        return -1.0
    return 0.0


@numba.njit(**_NJIT)
def _keep_gap(stats, i, gap, shortest, longest):
    """Follower i's shortest gap so far in stats[i, shortest], its longest in stats[i, longest]."""
    if gap < stats[i, shortest]:
        stats[i, shortest] = gap
    if gap > stats[i, longest]:
        stats[i, longest] = gap


@numba.njit(**_NJIT)
def _scenario_loop(alg, P, indptr, indices, weights, xt0, dist, comm, heard, T, dt, transient_samples,
                   late_samples, stats, rec, rec_flags, rec_scalars, rec_broadcast):
    """One scenario. rec (T, N, 3, 10), rec_flags and rec_broadcast (T, N) and rec_scalars (T, N, 4) are
    zero-size when not recording. rec channels: xt, S, K, dh, q, ideal, applied; scalars: rho, G, e_norm, thr.
    comm: event mode, c0, c1, alpha of the broadcast trigger; heard (N,): someone hears follower i."""
    N = xt0.shape[0]
    record = rec.shape[0] > 0
    xt = xt0.copy()
    xb = xt0.copy()
    last_b = np.full(N, -1, dtype=np.int64)
    event_comm = comm[0] > 0.5
    integ = np.zeros((N, 3))
    K = np.zeros((N, 3))
    xh = xt0.copy()
    dh = np.zeros((N, 3))
    G = np.zeros(N)
    held = np.zeros((N, 3))
    q = np.zeros((N, 3))
    last = np.full(N, -1, dtype=np.int64)
    ideal = np.zeros(3)
    S = np.zeros(3)
    qe = np.zeros(3)
    E = np.zeros(3)
    if alg == PROPOSED:
        for i in range(N):
            K[i, 0], K[i, 1], K[i, 2] = P[PR_K0_INIT], P[PR_K1_INIT], P[PR_K2_INIT]
            G[i] = P[PR_G_INIT]
    for i in range(N):
        stats[i, 0] = 0.0
        stats[i, 1] = np.inf
        stats[i, 2] = 0.0
        stats[i, 3] = np.inf
        stats[i, 4] = 0.0
        stats[i, 5] = 0.0
        stats[i, 6] = 0.0
        stats[i, 7] = 0.0
        stats[i, 8] = np.inf
        stats[i, 9] = 0.0
    amp, w1, w2 = dist[0], dist[1], dist[2]
    for k in range(T):
        t = k * dt
        sa, ca, sb, cb = math.sin(w1 * t), math.cos(w1 * t), math.sin(w2 * t), math.cos(w2 * t)
        d0, d1, d2 = amp * (ca + sb), amp * (sa + cb), amp * (sa + sb)
        # broadcasts first (laws.broadcast.due), then every law reads its own state and the neighbours' last
        thr_b = comm[1] + comm[2] * math.exp(-comm[3] * t)
        for i in range(N):
            fired = True
            if event_comm:
                eb = math.sqrt((xt[i, 0] - xb[i, 0]) ** 2 + (xt[i, 1] - xb[i, 1]) ** 2 + (xt[i, 2] - xb[i, 2]) ** 2)
                fired = eb > thr_b or last_b[i] < 0
                if fired:
                    for c in range(3):
                        xb[i, c] = xt[i, c]
            if fired and heard[i] > 0.5:
                if last_b[i] >= 0:
                    _keep_gap(stats, i, (k - last_b[i]) * dt, 8, 9)
                stats[i, 6] += 1.0
                if record:
                    rec_broadcast[k, i] = True
            if fired:
                last_b[i] = k
        for i in range(N):
            for c in range(3):
                acc = 0.0
                for p in range(indptr[i], indptr[i + 1]):
                    j = indices[p]
                    acc += weights[p] * (xb[j, c] if event_comm and j != i else xt[j, c])
                q[i, c] = -acc
        for i in range(N):
            xn = math.sqrt(xt[i, 0] ** 2 + xt[i, 1] ** 2 + xt[i, 2] ** 2)
            rho = 0.0
            thr = 0.0
            if alg == PROPOSED:
                tau, eta = P[PR_TAU], P[PR_ETA]
                tanh_mode, beta = P[PR_TANH] > 0.5, P[PR_BETA]
                rho = K[i, 0] + K[i, 1] * xn + K[i, 2] * xn * xn + tau
                for c in range(3):
                    qe[c] = _fracpow(q[i, c], eta)
                    S[c] = xt[i, c] - integ[i, c]
                    ideal[c] = qe[c] - rho * _sw(S[c], tanh_mode, beta) - P[PR_LAMBDA_X + c] * S[c] - dh[i, c]
                thr = tau
            elif alg == ALG37:
                eta, K1, K2 = P[A37_ETA], P[A37_K1], P[A37_K2]
                tanh_mode, beta = P[A37_TANH] > 0.5, P[A37_BETA]
                rho = K1
                for c in range(3):
                    qe[c] = _fracpow(q[i, c], eta)
                    S[c] = xt[i, c] - integ[i, c]
                    ideal[c] = qe[c] - K1 * _sw(S[c], tanh_mode, beta) - K2 * S[c]
                thr = P[A37_RHO_B]
            else:
                alpha = P[A27_ALPHA]
                qn = math.sqrt(q[i, 0] ** 2 + q[i, 1] ** 2 + q[i, 2] ** 2)
                thr = P[A27_THRESHOLD_FACTOR] * qn ** (alpha / P[A27_BETA])
                for c in range(3):
                    ideal[c] = _fracpow(q[i, c], alpha)  # trigger on q^alpha; control = gamma * held
            e2 = 0.0
            for c in range(3):
                e2 += (held[i, c] - ideal[c]) ** 2
            e_norm = math.sqrt(e2)
            if alg == ALG27:
                event = e_norm >= thr or last[i] < 0
            else:
                event = e_norm > thr or last[i] < 0
            if record:
                for c in range(3):
                    rec[k, i, c, 0] = xt[i, c]
                    rec[k, i, c, 4] = q[i, c]
                    rec[k, i, c, 5] = ideal[c] * (P[A27_GAMMA] if alg == ALG27 else 1.0)
                    if alg != ALG27:
                        rec[k, i, c, 1] = S[c]
                    if alg == PROPOSED:
                        rec[k, i, c, 2] = K[i, c]
                        rec[k, i, c, 3] = dh[i, c]
                rec_scalars[k, i, 0] = rho
                rec_scalars[k, i, 1] = G[i]
                rec_scalars[k, i, 2] = e_norm
                rec_scalars[k, i, 3] = thr
            if event:
                for c in range(3):
                    held[i, c] = ideal[c]
                if last[i] >= 0:
                    gap = (k - last[i]) * dt
                    _keep_gap(stats, i, gap, 1, 2)
                    if k > transient_samples and gap < stats[i, 3]:   # gaps ending after t = 2 s, as follower_stats
                        stats[i, 3] = gap
                last[i] = k
                stats[i, 0] += 1.0
                if record:
                    rec_flags[k, i] = True
            stats[i, 4] += xn
            if k >= late_samples:
                stats[i, 7] += xn
            if xn > stats[i, 5]:
                stats[i, 5] = xn
            # memory updates (explicit Euler), with the control now applied
            if alg == PROPOSED:
                Sn = math.sqrt(S[0] ** 2 + S[1] ** 2 + S[2] ** 2)
                K0, K1, K2 = K[i, 0], K[i, 1], K[i, 2]
                K[i, 0] = K0 + (Sn - P[PR_ALPHA_0] * K0) * dt
                K[i, 1] = K1 + (Sn * xn - P[PR_ALPHA_1] * K1) * dt
                K[i, 2] = K2 + (Sn * xn * xn - P[PR_ALPHA_2] * K2) * dt
                for c in range(3):
                    integ[i, c] += qe[c] * dt
                if P[PR_OBSERVER_ON] > 0.5:
                    Gi = G[i]
                    Gg = max(Gi, P[PR_G_GAIN_FLOOR])
                    k1, k2, k3, k4 = P[PR_C1] * math.sqrt(Gg), P[PR_C2] * Gg, P[PR_C3] * Gg, P[PR_C4] * Gg * Gg
                    for c in range(3):
                        E[c] = xh[i, c] - xt[i, c]
                    En = math.sqrt(E[0] ** 2 + E[1] ** 2 + E[2] ** 2)
                    eps = P[PR_OBSERVER_EPS]
                    sq = math.sqrt(En + eps)
                    for c in range(3):
                        dxh = -k1 * E[c] / sq - k2 * E[c] + dh[i, c] + held[i, c]
                        ddh = -k3 * E[c] / (En + eps) - k4 * E[c]
                        xh[i, c] += dxh * dt
                        dh[i, c] += ddh * dt
                    G[i] = Gi + (En - P[PR_ALPHA_G] * Gi) * dt
            elif alg == ALG37:
                for c in range(3):
                    integ[i, c] += qe[c] * dt
            if record:
                for c in range(3):
                    rec[k, i, c, 6] = held[i, c] * (P[A27_GAMMA] if alg == ALG27 else 1.0)
        gain = P[A27_GAMMA] if alg == ALG27 else 1.0
        for i in range(N):
            xt[i, 0] += (gain * held[i, 0] + d0) * dt
            xt[i, 1] += (gain * held[i, 1] + d1) * dt
            xt[i, 2] += (gain * held[i, 2] + d2) * dt


@numba.njit(parallel=True, cache=True, nogil=True)
def _batch(alg, P, indptr, indices, weights, xt0, dist, comm, heard, T, dt, transient_samples, late_samples, stats):
    B = xt0.shape[0]
    empty4 = np.zeros((0, 1, 3, 10))
    emptyf = np.zeros((0, 1), dtype=np.bool_)
    emptys = np.zeros((0, 1, 4))
    for b in numba.prange(B):
        _scenario_loop(alg, P[b], indptr[b], indices[b], weights[b], xt0[b], dist[b], comm[b], heard[b], T, dt,
                       transient_samples, late_samples, stats[b], empty4, emptyf, emptys, emptyf)


def run_batch_stats(algorithm: str, params: np.ndarray, indptr: np.ndarray, indices: np.ndarray,
                    weights: np.ndarray, xt0: np.ndarray, dist: np.ndarray, n_samples: int, dt_s: float,
                    transient_s: float = TRANSIENT_S, late_s: float = LATE_S, comm: np.ndarray | None = None,
                    heard: np.ndarray | None = None) -> np.ndarray:
    """Statistics (B, N, N_STATS) for a batch of B scenarios of one algorithm.

    params (B, N_PARAMS); indptr (B, N+1), indices/weights (B, nnz_max) (pad with zeros); xt0 (B, N, 3);
    dist (B, 3) = amplitude, w1, w2; comm (B, 4) = event mode, c0, c1, alpha (None: continuous); heard (B, N)
    (None: every follower heard). Columns: events, min gap s, max gap s, min gap after transient s, sum |xt|
    (divide by n_samples for the mean), max |xt|, broadcasts, sum |xt| over the samples at or after late_s
    (divide by their count), min and max inter-broadcast gap s.
    """
    B, N = xt0.shape[0], xt0.shape[1]
    comm = np.zeros((B, 4)) if comm is None else comm
    heard = np.ones((B, N)) if heard is None else heard
    stats = np.zeros((B, N, N_STATS))
    _batch(int(kernel_of(algorithm).code), np.ascontiguousarray(params, float), np.ascontiguousarray(indptr, np.int64),
           np.ascontiguousarray(indices, np.int64), np.ascontiguousarray(weights, float),
           np.ascontiguousarray(xt0, float), np.ascontiguousarray(dist, float), np.ascontiguousarray(comm, float),
           np.ascontiguousarray(heard, float), int(n_samples), float(dt_s), int(round(transient_s / dt_s)),
           late_samples(late_s, dt_s), stats)
    return stats


def late_samples(late_s: float, dt_s: float) -> int:
    """The first sample at or after late_s (sample k is at k dt)."""
    return int(math.ceil(late_s / dt_s - 1e-9))


def simulate_recorded(scenario: Scenario, algorithm: str) -> RunRecord:
    """Every sample of one algorithm on one scenario."""
    T, dt = scenario.time.n_samples, scenario.time.dt_s
    N = scenario.n_followers
    law = registry.law(algorithm)
    H = scenario.graph.graph.coupling(scenario.params(algorithm).mu)
    indptr, indices, weights = csr_coupling(H)
    rec = np.empty((T, N, 3, 10))
    if not law.adaptive:
        rec[..., 2:4] = np.nan  # no K, no dh
    if not law.has_surface:
        rec[..., 1] = np.nan    # no sliding surface
    flags = np.zeros((T, N), dtype=np.bool_)
    sent = np.zeros((T, N), dtype=np.bool_)
    scal = np.zeros((T, N, 4))
    stats = np.zeros((N, N_STATS))
    P = pack_params(scenario, algorithm)
    _scenario_loop(int(kernel_of(algorithm).code), P, indptr, indices, weights, scenario.initial_relative_state(),
                   dist_params(scenario), comm_params(scenario), heard_flags(scenario), T, dt,
                   int(round(TRANSIENT_S / dt)), late_samples(LATE_S, dt), stats, rec, flags, scal, sent)
    t = np.arange(T) * dt
    x0, u0 = scenario.leader.position_velocity(t)
    G = scal[..., 1] if law.adaptive else np.full((T, N), np.nan)
    return RunRecord(algorithm, dt, t, x0, u0, scenario.disturbance.at(t), rec[..., 0], rec[..., 1], scal[..., 0],
                     rec[..., 2], rec[..., 3], G, rec[..., 4], rec[..., 5], rec[..., 6], flags, scal[..., 2],
                     scal[..., 3], broadcast=sent)
