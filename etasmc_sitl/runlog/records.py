"""The numerical study's run record: `RunRecord` in memory (every sample of one algorithm on one
scenario, as the engines produce it) and `timeseries.parquet` on disk, with its writer and reader.

Long format on disk, one row per (algorithm, sample, follower). Signals are float32 (7 significant
digits, plenty for metres and m/s, half the disk); time is float64.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

if TYPE_CHECKING:
    import pandas as pd

XYZ = ("x", "y", "z")


@dataclass
class RunRecord:
    """Every sample of one algorithm on one scenario. Shapes: T samples, N followers, n = 3."""

    algorithm: str
    dt_s: float
    t_s: np.ndarray            # (T,)
    leader_pos: np.ndarray     # (T, 3)
    leader_vel: np.ndarray     # (T, 3)
    disturbance: np.ndarray    # (T, 3) d(t), the same for every follower
    xt: np.ndarray             # (T, N, 3)
    S: np.ndarray              # (T, N, 3) (NaN for alg27)
    rho: np.ndarray            # (T, N) switching gain (K1 for alg37, 0 for alg27)
    K: np.ndarray              # (T, N, 3) adaptive gains (NaN for baselines)
    dh: np.ndarray             # (T, N, 3) disturbance estimate (NaN for baselines)
    G: np.ndarray              # (T, N) observer gain (NaN for baselines)
    q: np.ndarray              # (T, N, 3) consensus term
    ideal: np.ndarray          # (T, N, 3)
    applied: np.ndarray        # (T, N, 3)
    event: np.ndarray          # (T, N) bool
    e_norm: np.ndarray         # (T, N) |held - ideal| before the event decision
    threshold: np.ndarray      # (T, N) trigger threshold

    @property
    def n_followers(self) -> int:
        return self.xt.shape[1]

    def position(self, delta: np.ndarray) -> np.ndarray:
        """x_i = xt_i + x0 - delta_i."""
        return self.xt + self.leader_pos[:, None, :] - np.asarray(delta)[None]


def _vec(prefix: str, a: np.ndarray) -> dict[str, np.ndarray]:
    return {f"{prefix}_{c}": a[..., k].reshape(-1).astype(np.float32) for k, c in enumerate(XYZ)}


def record_table(rec: RunRecord, delta: np.ndarray) -> pa.Table:
    T, N = rec.event.shape
    cols: dict[str, np.ndarray] = {
        "follower": np.tile(np.arange(1, N + 1, dtype=np.int16), T),
        "t_s": np.repeat(rec.t_s, N),
    }
    pos = rec.position(delta)
    cols |= {c: pos[..., k].reshape(-1).astype(np.float32) for k, c in enumerate(XYZ)}
    cols |= _vec("xt", rec.xt) | _vec("S", rec.S)
    cols["rho"] = rec.rho.reshape(-1).astype(np.float32)
    cols |= {f"K{j}": rec.K[..., j].reshape(-1).astype(np.float32) for j in range(3)}
    cols |= _vec("dh", rec.dh)
    cols["G"] = rec.G.reshape(-1).astype(np.float32)
    cols |= _vec("q", rec.q) | _vec("ideal", rec.ideal) | _vec("applied", rec.applied)
    cols["event"] = rec.event.reshape(-1)
    cols["e_norm"] = rec.e_norm.reshape(-1).astype(np.float32)
    cols["threshold"] = rec.threshold.reshape(-1).astype(np.float32)
    cols |= _vec("leader", np.repeat(rec.leader_pos, N, axis=0).reshape(T, N, 3))
    cols |= _vec("d", np.repeat(rec.disturbance, N, axis=0).reshape(T, N, 3))
    algorithm = pa.DictionaryArray.from_arrays(pa.array(np.zeros(T * N, dtype=np.int8)), pa.array([rec.algorithm]))
    return pa.table({"algorithm": algorithm, **cols})


def write_timeseries(path: Path, records: list[RunRecord], delta: np.ndarray) -> None:
    """Write every record to one parquet file, one row group per algorithm, flushed as each is written."""
    writer = None
    try:
        for rec in records:
            table = record_table(rec, delta)
            if writer is None:
                # dictionary-encoding float columns costs 20x the write and gains nothing on noisy signals
                writer = pq.ParquetWriter(path, table.schema, compression="snappy", use_dictionary=["algorithm"],
                                          write_statistics=["algorithm", "follower", "t_s"])
            writer.write_table(table)
    finally:
        if writer is not None:
            writer.close()


def read_timeseries(path: Path, columns: list[str] | None = None) -> pd.DataFrame:
    """The time series of a study run (all columns, or only `columns`: reading 7 of 38 is 30x faster)."""
    import pandas as pd

    df = pd.read_parquet(path, columns=columns)
    df["algorithm"] = df["algorithm"].astype(str)
    return df
