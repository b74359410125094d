"""The numerical study's run record: `RunRecord` in memory (every sample of one algorithm on one
scenario, as the engines produce it) and `timeseries.parquet` on disk, with its writer and reader.

Long format on disk, one row per (algorithm, sample, follower). Signals are float32 (7 significant
digits, plenty for metres and m/s, half the disk); time is float64. Column names, units and frames:
`runlog.dictionary` (docs/records.md), attached to the file as field metadata.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from etasmc_sitl.runlog import dictionary

if TYPE_CHECKING:
    import pandas as pd

XYZ = ("x", "y", "z")
K_COLUMNS = ("K0_m_s", "K1_1_s", "K2_1_m_s")     # K_0..2 of (11): m/s, 1/s, 1/(m s)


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
    broadcast: np.ndarray      # (T, N) bool: the follower sent its state to its neighbours ([communication])

    @property
    def n_followers(self) -> int:
        return self.xt.shape[1]

    def position(self, delta: np.ndarray) -> np.ndarray:
        """x_i = xt_i + x0 - delta_i."""
        return self.xt + self.leader_pos[:, None, :] - np.asarray(delta)[None]


def _vec(prefix: str, a: np.ndarray, unit: str) -> dict[str, np.ndarray]:
    return {f"{prefix}_{c}_{unit}": a[..., k].reshape(-1).astype(np.float32) for k, c in enumerate(XYZ)}


def record_table(rec: RunRecord, delta: np.ndarray) -> pa.Table:
    T, N = rec.event.shape
    cols: dict[str, np.ndarray] = {
        "follower": np.tile(np.arange(1, N + 1, dtype=np.int16), T),
        "t_s": np.repeat(rec.t_s, N),
    }
    pos = rec.position(delta)
    cols |= _vec("pos", pos, "m") | _vec("xt", rec.xt, "m") | _vec("S", rec.S, "m")
    cols["rho_m_s"] = rec.rho.reshape(-1).astype(np.float32)
    cols |= {name: rec.K[..., j].reshape(-1).astype(np.float32) for j, name in enumerate(K_COLUMNS)}
    cols |= _vec("dh", rec.dh, "m_s")
    cols["G"] = rec.G.reshape(-1).astype(np.float32)
    cols |= _vec("q", rec.q, "m_s") | _vec("ideal", rec.ideal, "m_s") | _vec("applied", rec.applied, "m_s")
    cols["event"] = rec.event.reshape(-1)
    cols["e_norm_m_s"] = rec.e_norm.reshape(-1).astype(np.float32)
    cols["threshold_m_s"] = rec.threshold.reshape(-1).astype(np.float32)
    cols["broadcast"] = rec.broadcast.reshape(-1)
    cols |= _vec("leader_pos", np.repeat(rec.leader_pos, N, axis=0).reshape(T, N, 3), "m")
    cols |= _vec("d", np.repeat(rec.disturbance, N, axis=0).reshape(T, N, 3), "m_s")
    algorithm = pa.DictionaryArray.from_arrays(pa.array(np.zeros(T * N, dtype=np.int8)), pa.array([rec.algorithm]))
    return dictionary.with_metadata(dictionary.TIMESERIES, pa.table({"algorithm": algorithm, **cols}))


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
    """The time series of a study run (all columns, or only `columns`: reading 7 of 38 is 30x faster).
    A file written before the naming rule is read with its old names mapped to the new ones (`columns` are
    new names either way)."""
    import pandas as pd

    old = dictionary.renames(pq.read_schema(path).names)
    new_to_old = {n: o for o, n in old.items()}
    read = None if columns is None else [new_to_old.get(c, c) for c in columns]
    df = pd.read_parquet(path, columns=read)
    if old:
        df = df.rename(columns=old)
    df["algorithm"] = df["algorithm"].astype(str)
    return df
