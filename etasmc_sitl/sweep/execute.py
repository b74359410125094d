"""One chunk of a study, computed where it runs: in this process or on a Dask worker.

`run_chunk(study, chunk)` rebuilds the chunk's scenarios from their per-scenario seeds and runs each
algorithm once over all of them (`numerics.batch.run_batch`, one compiled batched call per algorithm).
It returns one row per (scenario, algorithm, follower): the scenario's parameters, then Table 1's
statistics. `rows_in_process(study)` runs every chunk here, with no Dask: the reference the cluster's
rows are checked against (tests/sweep/test_sweep_cluster.py).
"""

from __future__ import annotations

import threading
from collections.abc import Iterable

import numpy as np
import pandas as pd

from etasmc_sitl.numerics.batch import run_batch
from etasmc_sitl.sweep.scenarios import Chunk, make_scenario, plan_chunks
from etasmc_sitl.sweep.study import Study

PARAM_COLUMNS = ("scenario", "seed", "n_followers", "edges", "leader_links", "extra_edges", "initial_distance_m",
                 "tau", "beta", "amplitude", "w1_rad_s", "w2_rad_s", "max_abs_d", "alg37_D", "alg37_D_factor",
                 "alg37_k1_factor", "alg37_rho_b_fraction", "alg37_K1", "alg37_rho_b", "alg27_eps")
INT_COLUMNS = ("scenario", "seed", "n_followers", "edges", "leader_links", "extra_edges", "follower", "events")
STAT_COLUMNS = ("events", "min_inter_event_s", "max_inter_event_s", "min_inter_event_after_transient_s",
                "mean_consensus_error_m", "max_consensus_error_m")
ROW_COLUMNS = ("chunk", "algorithm", "follower") + PARAM_COLUMNS + STAT_COLUMNS

# numba's parallel kernels must not be launched from two threads of one process at once: a worker with
# several threads runs one chunk at a time, on as many numba threads as the worker has.
_KERNEL = threading.Lock()


def _worker_threads() -> int | None:
    try:
        from distributed import get_worker
        return int(get_worker().state.nthreads)
    except (ImportError, ValueError, AttributeError):
        return None   # not on a Dask worker: numba's default (every core)


def run_chunk(study: Study, chunk: Chunk, *, threads: int | None = None) -> pd.DataFrame:
    """Rows of one chunk. `threads`: numba threads for the kernel (default: the Dask worker's thread count,
    or numba's default outside a worker)."""
    draws = [make_scenario(study, i) for i in chunk.indices]
    threads = threads or _worker_threads()
    parts = []
    with _KERNEL:
        if threads is not None:
            import numba
            numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
        for alg in study.algorithms:
            stats = run_batch([d.scenario for d in draws], alg, transient_s=study.transient_s)
            parts.append(stats.assign(algorithm=alg))
    stats = pd.concat(parts, ignore_index=True)
    params = pd.DataFrame([d.params for d in draws])
    params["position"] = np.arange(len(draws))
    rows = stats.rename(columns={"scenario": "position"}).merge(params, on="position", how="left")
    rows["chunk"] = chunk.key
    return tidy(rows)


def tidy(rows: pd.DataFrame) -> pd.DataFrame:
    """The row schema: ROW_COLUMNS in order, integers int64, everything else float64 (text: chunk,
    algorithm), sorted by scenario, algorithm (study order), follower. Every part file has this schema."""
    out = rows[list(ROW_COLUMNS)].copy()
    for c in ROW_COLUMNS:
        if c in ("chunk", "algorithm"):
            out[c] = out[c].astype(str)
        elif c in INT_COLUMNS:
            out[c] = out[c].astype(np.int64)
        else:
            out[c] = out[c].astype(np.float64)
    order = {a: k for k, a in enumerate(dict.fromkeys(out["algorithm"]))}
    out = out.sort_values(["scenario", "algorithm", "follower"], key=lambda s: s.map(order)
                          if s.name == "algorithm" else s, kind="stable")
    return out.reset_index(drop=True)


def rows_in_process(study: Study, chunks: Iterable[Chunk] | None = None, *,
                    threads: int | None = None) -> pd.DataFrame:
    """Every row of the study (or of the given chunks), computed here without Dask."""
    chunks = plan_chunks(study) if chunks is None else list(chunks)
    frames = [run_chunk(study, c, threads=threads) for c in chunks]
    return sort_rows(pd.concat(frames, ignore_index=True), study.algorithms)


def sort_rows(rows: pd.DataFrame, algorithms: list[str]) -> pd.DataFrame:
    order = {a: k for k, a in enumerate(algorithms)}
    rows = rows.sort_values(["scenario", "algorithm", "follower"],
                            key=lambda s: s.map(order) if s.name == "algorithm" else s, kind="stable")
    return rows.reset_index(drop=True)
