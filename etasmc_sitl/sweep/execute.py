"""One chunk, computed where it runs: in this process or on a Dask worker.

`run_chunk(study, chunk, run_dir)` is the task of every study kind: it asks the study for the chunk's rows
(`Study.run`). The runner submits this function to Dask, pickled by reference, so every worker must import
`etasmc_sitl`. `run_draws` is the numerical kind's chunk: each algorithm runs once over all of the chunk's
scenarios (`numerics.batch.run_batch`, one compiled batched call per algorithm), giving one row per
(scenario, algorithm, follower): the scenario's parameters, then Table 1's statistics
(`runlog.sweep.NUMERICAL_ROWS`).
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path

import numba
import numpy as np
import pandas as pd

from etasmc_sitl.numerics.batch import run_batch
from etasmc_sitl.runlog.sweep import NUMERICAL_ROWS
from etasmc_sitl.sweep.protocol import Chunk, Study
from etasmc_sitl.sweep.scenarios import Draw

# numba's parallel kernels must not be launched from two threads of one process at once: a worker with
# several threads runs one chunk at a time, on as many numba threads as the worker has.
_KERNEL = threading.Lock()


def run_chunk(study: Study, chunk: Chunk, run_dir: str | Path | None = None) -> pd.DataFrame:
    """The rows of one chunk of any study (`study.run`). `run_dir`: the run folder on this machine."""
    return study.run(chunk, Path(run_dir) if run_dir is not None else None)


def _worker_threads() -> int | None:
    from distributed import get_worker   # here: an in-process run need not import distributed

    try:
        return int(get_worker().state.nthreads)
    except (ValueError, AttributeError):
        return None   # not on a Dask worker: numba's default (every core)


def run_draws(draws: Sequence[Draw], algorithms: Sequence[str], *, transient_s: float, key: str) -> pd.DataFrame:
    """Rows of the numerical chunk `key` made of `draws`: one batched kernel call per algorithm, on the Dask
    worker's thread count (numba's default outside a worker)."""
    threads = _worker_threads()
    parts = []
    with _KERNEL:
        if threads is not None:
            numba.set_num_threads(max(1, min(threads, numba.config.NUMBA_NUM_THREADS)))
        for alg in algorithms:
            stats = run_batch([d.scenario for d in draws], alg, transient_s=transient_s)
            parts.append(stats.assign(algorithm=alg))
    stats = pd.concat(parts, ignore_index=True)
    params = pd.DataFrame([d.params for d in draws])
    params["position"] = np.arange(len(draws))
    rows = stats.rename(columns={"scenario": "position"}).merge(params, on="position", how="left")
    rows["chunk"] = key
    return NUMERICAL_ROWS.tidy(rows)
