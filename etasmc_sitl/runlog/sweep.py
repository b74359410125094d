"""The run folder of a Monte Carlo sweep (`etasmc-sitl sweep`): its files, the rows of each study kind, the
manifest, and how a run folder is read back.

    OUT/
      study.toml           the study file as given (the configuration actually used)
      base_scenario.toml   numerical studies: the base scenario, resolved (with the study's duration_s)
      base_mission.toml    SITL studies: the base mission with [set] applied, resolved
      manifest.json        name, mode, fingerprint (study + base), package version, algorithms, scenarios,
                           seed, the varied dimensions, the chunk plan
      rows/part-<chunk>.parquet
                           one per finished chunk; `read_rows(OUT)` (or `pandas.read_parquet(OUT / "rows")`)
      flights/<chunk>/     SITL studies: the fleet's whole run folder of that scenario (runlog.flight)

A part is written to `rows/.part-<chunk>.parquet.tmp`, flushed to disk, then renamed over its final name
(`os.replace`, atomic on one file system), so an interrupted run leaves only whole parts; leftover `.tmp`
files (which parquet readers skip: their discovery ignores names starting with "." or "_") are removed by
`remove_leftovers`. Every part of one kind has that kind's schema (`NUMERICAL_ROWS`, `SITL_ROWS`): one row
per (scenario, algorithm, follower), the columns in order, integers int64, text str, the rest float64.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import pyarrow.parquet as pq

from etasmc_sitl import __version__
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.folders import RUNS

ROWS = "rows"
MANIFEST = "manifest.json"
STUDY = "study.toml"
BASE_SCENARIO = "base_scenario.toml"
BASE_MISSION = "base_mission.toml"
FLIGHTS = "flights"

# -- the rows' columns: the data dictionary's (units and descriptions in docs/records.md)
PARAM_COLUMNS, STAT_COLUMNS = dictionary.SWEEP_PARAMS, dictionary.SWEEP_STATS
ROW_COLUMNS = dictionary.columns(dictionary.SWEEP_ROWS)            # numerics.batch.run_batch
SITL_PARAM_COLUMNS, SITL_OUTCOME_COLUMNS, SITL_STAT_COLUMNS = (dictionary.SITL_PARAMS, dictionary.SITL_OUTCOME,
                                                               dictionary.SITL_STATS)
SITL_ROW_COLUMNS = dictionary.columns(dictionary.SWEEP_SITL_ROWS)  # sweep.sitl


@dataclass(frozen=True)
class RowSchema:
    """The rows of one study kind: the columns in order and their types (anything else is float64)."""

    mode: str
    columns: tuple[str, ...]
    text: tuple[str, ...]
    integer: tuple[str, ...]
    boolean: tuple[str, ...] = ()

    def tidy(self, rows: pd.DataFrame) -> pd.DataFrame:
        """`rows` in this schema: the columns in order and typed, sorted by scenario, algorithm (in the order
        of first appearance), follower. Every part file is written through this."""
        out = rows[list(self.columns)].copy()
        for c in self.columns:
            if c in self.text:
                out[c] = out[c].astype(str)
            elif c in self.integer:
                out[c] = out[c].astype(np.int64)
            elif c in self.boolean:
                out[c] = out[c].astype(bool)
            else:
                out[c] = out[c].astype(np.float64)
        return sort_rows(out, list(dict.fromkeys(out["algorithm"])))


NUMERICAL_ROWS = RowSchema("numerical", ROW_COLUMNS, text=("chunk", "algorithm"),
                           integer=("scenario", "seed", "n_followers", "edges", "leader_links", "extra_edges",
                                    "follower", "events"))
SITL_ROWS = RowSchema("sitl", SITL_ROW_COLUMNS, text=("chunk", "algorithm", "wind", "aircraft", "reason", "flight_dir"),
                      integer=("follower", "scenario", "seed", "cell", "repeat", "n_followers", "attempts"),
                      boolean=("completed",))
SCHEMAS = {s.mode: s for s in (NUMERICAL_ROWS, SITL_ROWS)}
MODES = tuple(SCHEMAS)     # the study kinds, as the manifest's "mode" names them


def sort_rows(rows: pd.DataFrame, algorithms: Sequence[str]) -> pd.DataFrame:
    """Sorted by scenario, algorithm (in the order given), follower; a fresh index."""
    order = {a: k for k, a in enumerate(algorithms)}
    rows = rows.sort_values(["scenario", "algorithm", "follower"],
                            key=lambda s: s.map(order) if s.name == "algorithm" else s, kind="stable")
    return rows.reset_index(drop=True)


def default_run_dir(name: str) -> Path:
    """runs/sweep-<name>: the same folder for every run of a study (no time stamp), so that a rerun resumes."""
    return RUNS / f"sweep-{name}"


# -- writing -------------------------------------------------------------------------------------------------

def part_path(root: str | Path, key: str) -> Path:
    return Path(root) / ROWS / f"part-{key}.parquet"


def write_part(root: str | Path, key: str, rows: pd.DataFrame) -> Path:
    """Write chunk `key`'s rows atomically (a temporary file, flushed, then renamed over the part)."""
    import pyarrow as pa

    final = part_path(root, key)
    tmp = final.with_name(f".{final.name}.tmp")
    file = dictionary.SWEEP_SITL_ROWS if "completed" in rows.columns else dictionary.SWEEP_ROWS
    table = dictionary.with_metadata(file, pa.Table.from_pandas(rows, preserve_index=False))
    with tmp.open("wb") as fh:
        pq.write_table(table, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, final)
    return final


def part_rows(path: str | Path) -> int:
    """The number of rows of a part file (from its footer; raises if the file is not whole parquet)."""
    return pq.read_metadata(path).num_rows


def part_failed(path: str | Path) -> bool:
    """A written SITL part with a row that did not complete."""
    return not bool(pq.read_table(path, columns=["completed"]).column("completed").to_pandas().all())


def remove_leftovers(root: str | Path) -> list[Path]:
    """Remove the temporary part files an interrupted run left behind; returns them."""
    gone = sorted((Path(root) / ROWS).glob(".part-*.tmp"))
    for tmp in gone:
        tmp.unlink()
    return gone


def make_manifest(*, name: str, mode: str, fingerprint: str, algorithms: Sequence[str], scenarios: int, seed: int,
                  varied: Iterable[str], chunks: Iterable[tuple[str, int, Sequence[int]]]) -> dict[str, Any]:
    """The manifest of a run folder. `chunks`: (key, follower count, scenario indices) of every chunk."""
    if mode not in MODES:
        raise ConfigError(f"mode = {mode!r}: accepted values are {', '.join(map(repr, MODES))}")
    return {"name": name, "mode": mode, "fingerprint": fingerprint, "package_version": __version__,
            "algorithms": list(algorithms), "scenarios": scenarios, "seed": seed, "varied": sorted(varied),
            "chunks": [{"key": k, "n_followers": n, "indices": list(idx)} for k, n, idx in chunks]}


def write_manifest(root: str | Path, manifest: dict[str, Any]) -> Path:
    path = Path(root) / MANIFEST
    tmp = path.with_name(f".{MANIFEST}.tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, path)
    return path


# -- reading -------------------------------------------------------------------------------------------------

def read_manifest(root: str | Path) -> dict[str, Any]:
    """The manifest of a run folder; "mode" is "numerical" in folders written before the key existed."""
    path = Path(root) / MANIFEST
    if not path.exists():
        raise ConfigError(f"{root}: not a sweep run folder (no {MANIFEST})")
    manifest = json.loads(path.read_text())
    manifest.setdefault("mode", "numerical")
    return manifest


def read_rows(root: str | Path) -> pd.DataFrame:
    """Every finished row of a run folder, sorted by scenario, algorithm (in the manifest's order), follower."""
    rows_dir = Path(root) / ROWS
    if not rows_dir.is_dir() or not any(rows_dir.glob("part-*.parquet")):
        raise ConfigError(f"{root}: no finished chunks (expected {rows_dir}/part-*.parquet)")
    df = pd.read_parquet(rows_dir)
    manifest = Path(root) / MANIFEST
    algs = json.loads(manifest.read_text())["algorithms"] if manifest.exists() else sorted(df["algorithm"].unique())
    return sort_rows(df, algs)
