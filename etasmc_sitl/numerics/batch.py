"""A batch of scenarios packed for the compiled kernel, and run for Table 1 statistics only.

`pack_batch(scenarios, algorithm)` turns B scenarios (same follower count, sampling and duration; anything
else may differ: graph, gains, switching, offsets, initial states, disturbance) into the arrays of
`kernels.run_batch_stats`; `run_batch(scenarios, algorithm)` runs them (numba `prange` over scenarios) and
returns the per-follower statistics as a frame (with `broadcasts`, the messages to the neighbours of
`[communication]`). It computes what `engine.simulate` + `runlog.stats` compute
for one recorded run, without recording the samples (tests/analysis/test_batch.py cross-checks the two).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.numerics import kernels
from etasmc_sitl.laws import registry
from etasmc_sitl.numerics.scenario import Scenario
from etasmc_sitl.runlog.stats import LATE_S, TRANSIENT_S

# the kernel's statistics by their index in `kernels.run_batch_stats`' last axis
STATS_COLUMNS = {"events": 0, "min_inter_event_s": 1, "max_inter_event_s": 2, "min_inter_event_after_transient_s": 3,
                 "sum_consensus_error_m": 4, "max_consensus_error_m": 5, "broadcasts": 6,
                 "sum_consensus_error_after_5s_m": 7, "min_inter_broadcast_s": 8, "max_inter_broadcast_s": 9}

BROADCAST_STATS = ("broadcasts", "min_inter_broadcast_s", "max_inter_broadcast_s")   # [communication]'s messages


@dataclass(frozen=True)
class Batch:
    """The kernel's inputs for B scenarios of one algorithm (shapes as in `kernels.run_batch_stats`)."""

    algorithm: str
    params: np.ndarray      # (B, N_PARAMS)
    indptr: np.ndarray      # (B, N + 1) CSR row pointers of the coupling H = Omega (L + B)
    indices: np.ndarray     # (B, nnz_max), zero-padded
    weights: np.ndarray     # (B, nnz_max), zero-padded
    xt0: np.ndarray         # (B, N, 3)
    dist: np.ndarray        # (B, 3) amplitude, w1, w2 of (37)
    comm: np.ndarray        # (B, 4) [communication]: event mode, c0, c1, alpha
    heard: np.ndarray       # (B, N) 1.0 for a follower some follower hears
    n_samples: int
    dt_s: float

    @property
    def size(self) -> int:
        return self.xt0.shape[0]

    @property
    def n_followers(self) -> int:
        return self.xt0.shape[1]


def pack_batch(scenarios: Sequence[Scenario], algorithm: str) -> Batch:
    """Pack B scenarios for one algorithm. They must share N, dt_s and the number of samples."""
    registry.check(algorithm)
    scenarios = list(scenarios)
    if not scenarios:
        raise ConfigError("pack_batch: no scenarios given; at least one is needed")
    first = scenarios[0]
    N, T, dt = first.n_followers, first.time.n_samples, first.time.dt_s
    for k, s in enumerate(scenarios):
        if (s.n_followers, s.time.n_samples, s.time.dt_s) != (N, T, dt):
            raise ConfigError(
                f"pack_batch: scenario {k} ({s.name!r}) has N = {s.n_followers}, {s.time.n_samples} samples, "
                f"dt_s = {s.time.dt_s}; a batch needs those of scenario 0: N = {N}, {T} samples, dt_s = {dt}")
    csr = [kernels.csr_coupling(s.graph.graph.coupling(s.params(algorithm).mu)) for s in scenarios]
    nnz = max(1, max(c[1].size for c in csr))
    B = len(scenarios)
    indptr = np.stack([c[0] for c in csr]).astype(np.int64)
    indices = np.zeros((B, nnz), dtype=np.int64)
    weights = np.zeros((B, nnz))
    for b, (_, idx, w) in enumerate(csr):
        indices[b, :idx.size] = idx
        weights[b, :w.size] = w
    return Batch(
        algorithm=algorithm,
        params=np.stack([kernels.pack_params(s, algorithm) for s in scenarios]),
        indptr=indptr, indices=indices, weights=weights,
        xt0=np.stack([s.initial_relative_state() for s in scenarios]).astype(float),
        dist=np.stack([kernels.dist_params(s) for s in scenarios]),
        comm=np.stack([kernels.comm_params(s) for s in scenarios]),
        heard=np.stack([kernels.heard_flags(s) for s in scenarios]),
        n_samples=T, dt_s=dt)


def run_packed(batch: Batch, transient_s: float = TRANSIENT_S) -> np.ndarray:
    """The kernel's raw statistics (B, N, kernels.N_STATS)."""
    return kernels.run_batch_stats(batch.algorithm, batch.params, batch.indptr, batch.indices, batch.weights,
                                   batch.xt0, batch.dist, batch.n_samples, batch.dt_s, transient_s,
                                   comm=batch.comm, heard=batch.heard)


def run_batch(scenarios: Sequence[Scenario], algorithm: str, transient_s: float = TRANSIENT_S) -> pd.DataFrame:
    """Per (scenario, follower) statistics: one row each, `scenario` the index in `scenarios` (0-based),
    `follower` 1..N, the columns of `STATS_COLUMNS`, `mean_consensus_error_m` (time mean of |xt_i| over
    all samples, the paper's measure) and `mean_consensus_error_after_5s_m` (from t = LATE_S = 5 s on).
    Inter-event gaps are NaN for a follower with fewer than two events."""
    batch = pack_batch(scenarios, algorithm)
    return stats_frame(run_packed(batch, transient_s), batch.n_samples, batch.dt_s)


def stats_frame(stats: np.ndarray, n_samples: int, dt_s: float) -> pd.DataFrame:
    B, N = stats.shape[:2]
    cols = {name: stats[..., k].reshape(-1) for name, k in STATS_COLUMNS.items()}
    df = pd.DataFrame({"scenario": np.repeat(np.arange(B), N), "follower": np.tile(np.arange(1, N + 1), B),
                       **cols})
    df["events"] = df["events"].round().astype(np.int64)
    df["broadcasts"] = df["broadcasts"].round().astype(np.int64)
    for c in ("min_inter_event_s", "max_inter_event_s", "min_inter_event_after_transient_s"):
        df[c] = df[c].where(np.isfinite(df[c]) & (df["events"] >= 2), np.nan)
    for c in ("min_inter_broadcast_s", "max_inter_broadcast_s"):
        df[c] = df[c].where(np.isfinite(df[c]) & (df["broadcasts"] >= 2), np.nan)
    df["mean_consensus_error_m"] = df["sum_consensus_error_m"] / n_samples
    late = n_samples - kernels.late_samples(LATE_S, dt_s)
    df["mean_consensus_error_after_5s_m"] = df["sum_consensus_error_after_5s_m"] / late if late > 0 else np.nan
    return df
