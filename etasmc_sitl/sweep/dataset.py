"""The run folder of a sweep: a parquet dataset with one part file per chunk, written atomically.

    OUT/
      study.toml           the study file as given (the configuration actually used)
      base_scenario.toml   the base scenario, resolved (durations overridden as the study says)
      manifest.json        fingerprint of study + base, the chunk plan, the package version
      rows/part-<chunk>.parquet
                           one per finished chunk; `pandas.read_parquet(OUT / "rows")` reads them all

A part is written to `rows/.part-<chunk>.parquet.tmp`, flushed to disk, then renamed over its final name
(`os.replace`, atomic on one file system), so an interrupted run leaves only whole parts; leftover `.tmp`
files (ignored by parquet readers, whose discovery skips names starting with "." or "_") are removed at the
next start. A rerun with the same folder skips chunks whose part exists with the expected number of rows.
"""

from __future__ import annotations

import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow.parquet as pq

from etasmc_sitl.config import to_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.sweep.scenarios import Chunk
from etasmc_sitl.sweep.study import Study

log = logging.getLogger(__name__)
ROWS = "rows"


@dataclass(frozen=True)
class Dataset:
    root: Path
    study: Study

    @property
    def rows_dir(self) -> Path:
        return self.root / ROWS

    def part(self, chunk: Chunk) -> Path:
        return self.rows_dir / f"part-{chunk.key}.parquet"

    def expected_rows(self, chunk: Chunk) -> int:
        return len(chunk.indices) * chunk.n_followers * len(self.study.algorithms)

    def finished(self, chunk: Chunk) -> bool:
        path = self.part(chunk)
        if not path.exists():
            return False
        try:
            n = pq.read_metadata(path).num_rows
        except Exception as exc:  # noqa: BLE001 - any unreadable part is recomputed
            log.warning("part %s is unreadable (%s): recomputing it", path, exc)
            return False
        if n != self.expected_rows(chunk):
            log.warning("part %s has %d rows, expected %d: recomputing it", path, n, self.expected_rows(chunk))
            return False
        return True

    def write(self, chunk: Chunk, rows: pd.DataFrame) -> Path:
        final = self.part(chunk)
        tmp = final.with_name(f".{final.name}.tmp")
        with tmp.open("wb") as fh:
            rows.to_parquet(fh, index=False)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, final)
        return final

    def read(self) -> pd.DataFrame:
        return read_rows(self.root)


def open_dataset(root: Path, study: Study, raw: dict[str, Any], chunks: list[Chunk]) -> Dataset:
    """Create the run folder, or reopen one of the same study (refusing one of another study)."""
    from etasmc_sitl import __version__ as version

    root = Path(root)
    fingerprint = study.fingerprint(raw)
    manifest_path = root / "manifest.json"
    if manifest_path.exists():
        old = json.loads(manifest_path.read_text())
        if old.get("fingerprint") != fingerprint:
            raise ConfigError(
                f"--out {root}: this folder holds a different study ({old.get('name')!r}, fingerprint "
                f"{str(old.get('fingerprint'))[:12]}); the study file or its base scenario has changed since. "
                "Use a new --out, or remove the folder to start again")
    elif root.exists() and any(root.iterdir()):
        raise ConfigError(f"--out {root}: the folder exists, is not empty and holds no sweep (no manifest.json); "
                          "accepted: a new or empty folder, or the folder of an earlier run of this study")
    (root / ROWS).mkdir(parents=True, exist_ok=True)
    for tmp in (root / ROWS).glob(".part-*.tmp"):
        log.info("removing %s, left by an interrupted run", tmp)
        tmp.unlink()
    if not manifest_path.exists():
        (root / "study.toml").write_text(
            f"# study {study.name!r} as given to etasmc-sitl sweep (base resolved to base_scenario.toml)\n\n"
            + to_toml(raw))
        # a SITL study keeps its base mission (base_mission.toml), a numerical one its base scenario
        base_name, base_text = (study.base_record() if hasattr(study, "base_record")
                                else ("base_scenario.toml", study.scenario.to_toml()))
        (root / base_name).write_text(base_text)
        manifest = {"name": study.name, "mode": getattr(study, "mode", "numerical"),
                    "fingerprint": fingerprint, "package_version": version,
                    "algorithms": study.algorithms, "scenarios": study.scenarios, "seed": study.seed,
                    "varied": sorted(k for k, d in study.vary.dimensions().items() if d.varies),
                    "chunks": [{"key": c.key, "n_followers": c.n_followers, "indices": list(c.indices)}
                               for c in chunks]}
        tmp = manifest_path.with_name(".manifest.json.tmp")
        tmp.write_text(json.dumps(manifest, indent=1))
        os.replace(tmp, manifest_path)
    return Dataset(root, study)


def read_rows(root: str | Path) -> pd.DataFrame:
    """Every finished row of a run folder, sorted by scenario, algorithm, follower."""
    rows_dir = Path(root) / ROWS
    if not rows_dir.is_dir() or not any(rows_dir.glob("part-*.parquet")):
        raise ConfigError(f"{root}: no finished chunks (expected {rows_dir}/part-*.parquet)")
    df = pd.read_parquet(rows_dir)
    manifest = Path(root) / "manifest.json"
    algs = json.loads(manifest.read_text())["algorithms"] if manifest.exists() else sorted(df["algorithm"].unique())
    from etasmc_sitl.sweep.execute import sort_rows
    return sort_rows(df, algs)


def read_manifest(root: str | Path) -> dict[str, Any]:
    path = Path(root) / "manifest.json"
    if not path.exists():
        raise ConfigError(f"{root}: not a sweep run folder (no manifest.json)")
    return json.loads(path.read_text())
