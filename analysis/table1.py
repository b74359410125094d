"""Table 1 from any run folder, read back from its records.

`table1_from_run(run_dir)` reads the folder's `timeseries.parquet` and rebuilds the Table 1 frame with the
study's own statistics function (`etasmc_sitl.runlog.stats.follower_stats`); the proposed law's Theorem 2
bound, which needs the law's internals, is read from the folder's `zeno.csv`; `broadcasts` counts the
`broadcast` flags (NaN for a folder written before they were recorded). For a numerical-study run the
result equals the folder's `table1.csv` up to the float32 storage of xt (relative 1e-6 on the mean error).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from etasmc_sitl.errors import EtasmcError
from etasmc_sitl.laws import registry
from etasmc_sitl.runlog.records import read_timeseries
from etasmc_sitl.runlog.study import read_zeno
from etasmc_sitl.runlog.stats import TABLE1_COLUMNS, TRANSIENT_S, follower_stats

XT = ["xt_x_m", "xt_y_m", "xt_z_m"]
NEEDED_COLUMNS = ["algorithm", "follower", "t_s", "event", *XT]


def table1_from_run(run_dir: str | Path, *, transient_s: float = TRANSIENT_S) -> pd.DataFrame:
    """The Table 1 frame (columns `TABLE1_COLUMNS`, algorithms in the order they were recorded, followers 1..N)."""
    run = Path(run_dir)
    path = run / "timeseries.parquet"
    if not path.is_file():
        raise EtasmcError(f"{run}: no timeseries.parquet (expected a run folder written by `etasmc-sitl table1`)")
    has_broadcast = "broadcast" in pq.read_schema(path).names      # a folder written before [communication]: NaN
    ts = read_timeseries(path, NEEDED_COLUMNS + (["broadcast"] if has_broadcast else []))
    return table1_from_timeseries(ts, zeno_bounds(run), transient_s=transient_s)


def table1_from_timeseries(ts: pd.DataFrame, bounds: dict[int, float] | None = None, *,
                           transient_s: float = TRANSIENT_S) -> pd.DataFrame:
    """Table 1 from a long time-series frame (one row per algorithm, sample and follower, the layout of
    `etasmc_sitl.runlog.records`); `bounds` maps follower -> the proposed law's Theorem 2 bound."""
    missing = set(NEEDED_COLUMNS) - set(ts.columns)
    if missing:
        raise EtasmcError(f"time series lacks columns {sorted(missing)}")
    bounds = bounds or {}
    proposed = registry.proposed_law().name       # Theorem 2's bound is the proposed law's
    order = {alg: k for k, alg in enumerate(pd.unique(ts["algorithm"]))}   # as recorded
    rows = []
    for (alg, follower), f in ts.groupby(["algorithm", "follower"], sort=False, observed=True):
        f = f.sort_values("t_s", kind="stable")
        xt = f[XT].to_numpy(dtype=np.float64)
        s = follower_stats(f["event"].to_numpy(bool), np.linalg.norm(xt, axis=-1), f["t_s"].to_numpy(float),
                           transient_s=transient_s)
        rows.append({"algorithm": str(alg), "follower": int(follower), **s,
                     "inter_event_bound_s": bounds.get(int(follower), np.nan) if alg == proposed else np.nan,
                     "broadcasts": int(f["broadcast"].sum()) if "broadcast" in f else np.nan})
    if not rows:
        return pd.DataFrame(columns=TABLE1_COLUMNS)
    rows.sort(key=lambda r: (order[r["algorithm"]], r["follower"]))
    return pd.DataFrame(rows)[TABLE1_COLUMNS]


def zeno_bounds(run_dir: str | Path) -> dict[int, float]:
    """follower -> `inter_event_bound_s` from the run's zeno.csv (empty when the proposed law was not run)."""
    path = Path(run_dir) / "zeno.csv"
    if not path.is_file() or path.stat().st_size == 0:
        return {}
    try:
        z = read_zeno(run_dir)
    except pd.errors.EmptyDataError:
        return {}
    if z.empty or "inter_event_bound_s" not in z:
        return {}
    return {int(f): float(b) for f, b in zip(z["follower"], z["inter_event_bound_s"])}


def main(argv: list[str] | None = None) -> int:
    """python -m analysis.table1 RUN_DIR: print the Table 1 of a run folder, rebuilt from its records."""
    import argparse
    import sys

    parser = argparse.ArgumentParser(prog="python -m analysis.table1", description=main.__doc__)
    parser.add_argument("run_dir", type=Path, help="a run folder written by `etasmc-sitl table1`")
    args = parser.parse_args(argv)
    try:
        frame = table1_from_run(args.run_dir)
    except EtasmcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(frame.to_string(index=False, float_format=lambda v: f"{v:.4f}", na_rep=""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
