"""Run records of a flight (SITL or real), written while flying.

`records.parquet/` is a parquet dataset: one complete part file per flush (every `flush_every` ticks
of a follower and at close), so an interrupted run leaves every flushed part readable
(`pandas.read_parquet("records.parquet")` reads the folder). `events.csv` gets one line per event,
flushed at once. `summary.csv` and the comparison are computed from the records.
"""

from __future__ import annotations

import csv
import math
import queue
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.stats import follower_stats

# every column's unit, frame and meaning: runlog.dictionary (docs/records.md)
SUMMARY_COLUMNS = list(dictionary.columns(dictionary.SUMMARY))
EVENT_COLUMNS = list(dictionary.columns(dictionary.EVENTS))
XT = ["xt_x_m", "xt_y_m", "xt_z_m"]


class FlightRecorder:
    """Collects per-tick rows and writes them as parquet parts from a background thread (building and
    encoding a part takes tens of milliseconds, which the control loop must not wait for: a simulator at
    speed 10 would turn it into a hole of several tenths of a second); events go to a line-flushed CSV."""

    def __init__(self, out: Path, *, flush_every: int = 200, name: str = "") -> None:
        """`name`: this recorder's share of a run folder that several processes write (a decentralized
        flight's followers): its parts are part-NAME-*.parquet, its events events-NAME.csv."""
        self.out = out
        self.parts_dir = out / "records.parquet"
        self._stem = f"part-{name}-" if name else "part-"
        if self.parts_dir.exists() and any(self.parts_dir.glob(f"{self._stem}*")):
            raise ConfigError(f"{out} already holds flight records; a run folder is written once: "
                              "give a new --out (or remove the old folder)")
        self.parts_dir.mkdir(parents=True, exist_ok=True)
        self._rows: list[dict[str, Any]] = []
        self._checked: set[str] = set()        # the last row's keys found in the dictionary
        self._part = 0
        self._flush_every = flush_every
        self._events_fh = (out / (f"events-{name}.csv" if name else "events.csv")).open("w", newline="")
        self._events = csv.writer(self._events_fh)
        self._events.writerow(EVENT_COLUMNS)
        self._event_keys = set(EVENT_COLUMNS)
        self._events_fh.flush()
        self._queue: queue.Queue = queue.Queue()
        self._error: BaseException | None = None
        self._writer = threading.Thread(target=self._write_parts, name="flight-recorder", daemon=True)
        self._writer.start()

    def tick(self, row: dict[str, Any]) -> None:
        """One row of records.parquet; RecordError if it has a column the data dictionary does not know."""
        if row.keys() != self._checked:
            dictionary.check(dictionary.RECORDS, row)
            self._checked = set(row)
        self._rows.append(row)
        if len(self._rows) >= self._flush_every:
            self._hand_over()

    def event(self, row: dict[str, Any]) -> None:
        """One line of events.csv; RecordError if the row has a column the data dictionary does not know."""
        if len(row) != len(EVENT_COLUMNS) or row.keys() != self._event_keys:
            dictionary.check(dictionary.EVENTS, row)
        self._events.writerow([row[c] for c in EVENT_COLUMNS])
        self._events_fh.flush()

    def _hand_over(self) -> None:
        if self._rows:
            self._queue.put((self._part, self._rows))
            self._part += 1
            self._rows = []

    def _write_parts(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                number, rows = item
                try:
                    table = dictionary.with_metadata(dictionary.RECORDS, pa.Table.from_pylist(rows))
                    tmp = self.parts_dir / f".{self._stem}{number:05d}.tmp"
                    pq.write_table(table, tmp, compression="snappy", use_dictionary=["algorithm"])
                    tmp.rename(self.parts_dir / f"{self._stem}{number:05d}.parquet")   # visible only when whole
                except BaseException as exc:  # noqa: BLE001 - kept, re-raised by flush()/close()
                    self._error = self._error or exc
            finally:
                self._queue.task_done()

    def flush(self) -> None:
        """Hand over what is collected and wait until every part is on disk."""
        self._hand_over()
        self._queue.join()
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        try:
            self.flush()
        finally:
            self._queue.put(None)
            self._writer.join(timeout=30)
            self._events_fh.close()

    def __enter__(self) -> "FlightRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def read_mission(run_dir: Path) -> dict[str, Any]:
    """The run's mission.toml (the mission as resolved) as plain data; {} when the folder has none."""
    import tomllib

    path = Path(run_dir) / "mission.toml"
    if not path.is_file():
        return {}
    with path.open("rb") as fh:
        return tomllib.load(fh)


def _renamed(df: pd.DataFrame) -> pd.DataFrame:
    """The columns of a run folder written before the naming rule under their new names."""
    old = dictionary.renames(df.columns)
    return df.rename(columns=old) if old else df


def read_records(run_dir: Path) -> pd.DataFrame:
    """records.parquet of a flight run folder (fly's or `etasmc-sitl ulog`'s), old column names mapped to the
    new ones (`dictionary.RENAMED`), sorted by algorithm, follower and time."""
    parts = sorted((Path(run_dir) / "records.parquet").glob("part-*.parquet"))
    if not parts:
        return pd.DataFrame()
    df = _renamed(pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True))
    df["algorithm"] = df["algorithm"].astype(str)
    return df.sort_values(["algorithm", "follower", "t_s"], kind="stable").reset_index(drop=True)


def in_zone(x: np.ndarray, y: np.ndarray, zone: list[list[float]] | None) -> np.ndarray:
    if not zone:
        return np.zeros(len(x), dtype=bool)
    (x0, x1), (y0, y1) = zone
    return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)


def flight_summary(records: pd.DataFrame, setpoint_messages: dict[tuple[str, int], int] | None = None,
                   fan_zone: list[list[float]] | None = None) -> pd.DataFrame:
    """The summary table of a flight: Table 1's statistics per algorithm and follower, plus messages
    sent and the mean error while the follower is inside the fan zone (paper-frame x-y box)."""
    rows = []
    for (alg, f), g in records.groupby(["algorithm", "follower"], sort=True):
        err = np.linalg.norm(g[XT].to_numpy(float), axis=1)
        s = follower_stats(g["event"].to_numpy(bool), err, g["t_s"].to_numpy(), transient_s=0.0)
        zone = in_zone(g["pos_x_m"].to_numpy(), g["pos_y_m"].to_numpy(), fan_zone)
        sysid = int(g["sysid"].iloc[0]) if "sysid" in g and len(g) else -1
        # where the law's positions came from: the vehicles' telemetry ("px4") or motion capture ("mocap")
        source = str(g["position_source"].iloc[0]) if "position_source" in g and len(g) else "px4"
        rows.append({"algorithm": alg, "follower": int(f), "sysid": sysid, "position_source": source,
                     "events": s["events"],
                     "setpoint_messages": (setpoint_messages or {}).get((alg, int(f)), math.nan),
                     "max_inter_event_s": s["max_inter_event_s"], "min_inter_event_s": s["min_inter_event_s"],
                     "mean_consensus_error_m": s["mean_consensus_error_m"],
                     "max_consensus_error_m": s["max_consensus_error_m"],
                     "fan_zone_mean_error_m": float(err[zone].mean()) if zone.any() else math.nan,
                     # states sent to the neighbours (a decentralized flight); NaN when the law read them for free
                     "broadcasts": int(g["broadcast"].sum()) if "broadcast" in g and g["broadcast"].notna().all()
                     else math.nan})
    return pd.DataFrame(rows, columns=SUMMARY_COLUMNS)


def write_summary(summary: pd.DataFrame, run_dir: Path) -> Path:
    """summary.csv of a flight run folder (checked against the data dictionary)."""
    dictionary.check(dictionary.SUMMARY, summary.columns)
    path = Path(run_dir) / dictionary.SUMMARY
    summary.to_csv(path, index=False)
    return path


def read_summary(run_dir: Path) -> pd.DataFrame:
    return _renamed(pd.read_csv(Path(run_dir) / dictionary.SUMMARY))


def read_events(run_dir: Path) -> pd.DataFrame:
    """events.csv (and a decentralized flight's events-*.csv, one per follower), old column names (cmd_vx...)
    mapped to the new ones, sorted by algorithm, follower and time."""
    run_dir = Path(run_dir)
    paths = [run_dir / dictionary.EVENTS, *sorted(run_dir.glob("events-*.csv"))]
    frames = [_renamed(pd.read_csv(p)) for p in paths if p.is_file()]
    if not frames:
        raise FileNotFoundError(f"{run_dir}: no events.csv")
    df = pd.concat(frames, ignore_index=True)
    return df.sort_values(["algorithm", "follower", "t_s"], kind="stable").reset_index(drop=True)


def truth_path(run_dir: Path, algorithm: str) -> Path:
    return Path(run_dir) / f"truth-{algorithm}.csv"


def read_truth(path: Path) -> pd.DataFrame:
    """A simulator truth CSV, old column names (north_m, wind_n_m_s...) mapped to the new ones."""
    return _renamed(pd.read_csv(path))


def add_followers_to_truth(path: Path, follower_of_sysid: dict[int, int]) -> None:
    """Give a truth CSV (the simulator knows system ids only) its `follower` column, after `sysid`; replaced
    whole. Nothing to do when the file is absent or already has the column."""
    path = Path(path)
    if not path.is_file():
        return
    df = read_truth(path)
    if "follower" in df.columns:
        return
    df.insert(int(df.columns.get_loc("sysid")) + 1, "follower",
              [follower_of_sysid.get(int(s), -1) for s in df["sysid"]])
    dictionary.check(dictionary.TRUTH, df.columns)
    tmp = path.with_name(f".{path.name}.tmp")
    df.to_csv(tmp, index=False, float_format="%.6g")
    tmp.replace(path)
