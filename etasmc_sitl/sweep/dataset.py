"""The run folder while a sweep writes it: created or reopened for the same study, one part per finished chunk,
finished chunks found again on a rerun. The files and their formats are `etasmc_sitl.runlog.sweep`'s.

A rerun with the same folder skips chunks whose part exists with the expected number of rows; a part that is
unreadable or short is computed again, and temporary files an interrupted run left are removed. A folder of
another study (the study file or what it reads has changed) is refused.
"""

from __future__ import annotations

import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from etasmc_sitl.config import to_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog.sweep import (
    MANIFEST,
    ROWS,
    STUDY,
    make_manifest,
    part_failed,
    part_path,
    part_rows,
    remove_leftovers,
    write_manifest,
    write_part,
)
from etasmc_sitl.sweep.protocol import Chunk, Study

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Dataset:
    root: Path
    study: Study

    def part(self, chunk: Chunk) -> Path:
        return part_path(self.root, chunk.key)

    def expected_rows(self, chunk: Chunk) -> int:
        return len(chunk.indices) * chunk.n_followers * len(self.study.algorithms)

    def finished(self, chunk: Chunk) -> bool:
        path = self.part(chunk)
        if not path.exists():
            return False
        try:
            n = part_rows(path)
        except Exception as exc:  # noqa: BLE001 - any unreadable part is recomputed
            log.warning("part %s is unreadable (%s): recomputing it", path, exc)
            return False
        if n != self.expected_rows(chunk):
            log.warning("part %s has %d rows, expected %d: recomputing it", path, n, self.expected_rows(chunk))
            return False
        return True

    def failed(self, chunk: Chunk) -> bool:
        """A finished part with a row that did not complete (a study whose chunks can fail: `retryable`)."""
        return part_failed(self.part(chunk))

    def write(self, chunk: Chunk, rows: pd.DataFrame) -> Path:
        return write_part(self.root, chunk.key, rows)


def open_dataset(root: Path, study: Study, raw: dict[str, Any], chunks: list[Chunk]) -> Dataset:
    """Create the run folder, or reopen one of the same study (refusing one of another study)."""
    root = Path(root)
    fingerprint = study.fingerprint(raw)
    manifest_path = root / MANIFEST
    if manifest_path.exists():
        old = json.loads(manifest_path.read_text())
        if old.get("fingerprint") != fingerprint:
            raise ConfigError(
                f"--out {root}: this folder holds a different study ({old.get('name')!r}, fingerprint "
                f"{str(old.get('fingerprint'))[:12]}); the study file or its base scenario has changed since. "
                "Use a new --out, or remove the folder to start again")
    elif root.exists() and any(root.iterdir()):
        raise ConfigError(f"--out {root}: the folder exists, is not empty and holds no sweep (no {MANIFEST}); "
                          "accepted: a new or empty folder, or the folder of an earlier run of this study")
    (root / ROWS).mkdir(parents=True, exist_ok=True)
    for tmp in remove_leftovers(root):
        log.info("removed %s, left by an interrupted run", tmp)
    if not manifest_path.exists():
        base_name, base_text = study.base_record()
        (root / STUDY).write_text(
            f"# study {study.name!r} as given to etasmc-sitl sweep (base resolved to {base_name})\n\n" + to_toml(raw))
        (root / base_name).write_text(base_text)
        write_manifest(root, make_manifest(
            name=study.name, mode=study.mode, fingerprint=fingerprint, algorithms=study.algorithms,
            scenarios=study.scenarios, seed=study.seed, varied=study.varied(),
            chunks=[(c.key, c.n_followers, c.indices) for c in chunks]))
    return Dataset(root, study)
