"""What a study is to the sweep, whatever its kind: the `Study` protocol, its `Chunk`s and per-scenario seeds.

Two kinds implement it: `sweep.numerical.NumericalStudy` (batched runs of the numerics engine, many scenarios
per chunk) and `sweep.sitl.SitlStudy` (one SITL flight per scenario and chunk). The runner, the run folder and
the CLI use a study only through this protocol; `sweep.study.load_study` makes one of either kind.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol, runtime_checkable

import numpy as np
import pandas as pd


def scenario_seed(study_seed: int, index: int) -> int:
    """Scenario `index`'s seed: the first 63 bits of `numpy.random.SeedSequence([study_seed, index])`. It depends
    on nothing else (not on the worker, the chunk or the order of execution)."""
    state = np.random.SeedSequence([int(study_seed), int(index)]).generate_state(2, np.uint32)
    return int(((int(state[0]) << 32) | int(state[1])) & ((1 << 63) - 1))


@dataclass(frozen=True)
class Chunk:
    """One task: scenarios of one follower count. Keys depend only on the study, so a rerun finds them again."""

    key: str                      # "n005-c00003" (numerical: follower count, chunk number), "s00003" (SITL)
    n_followers: int
    indices: tuple[int, ...]


@runtime_checkable
class Study(Protocol):
    """A study of either kind, as the runner, the run folder (sweep.dataset) and the CLI see it."""

    mode: str                     # the kind, as the manifest names it: "numerical" or "sitl" (runlog.sweep.MODES)
    retryable: bool               # its chunks may finish with failed rows, which --retry-failed computes again
    name: str
    algorithms: list[str]
    scenarios: int
    seed: int

    def fingerprint(self, raw: dict[str, Any]) -> str:
        """What a rerun must match to resume: the study's own keys and the text of the files it reads."""

    def base_record(self) -> tuple[str, str]:
        """(file name, text) of the resolved base (scenario or mission) that the run folder keeps."""

    def varied(self) -> list[str]:
        """The names of the dimensions that take more than one value, sorted."""

    def draw(self, index: int) -> Any:
        """Scenario `index`, rebuilt from its seed (`scenario_seed(seed, index)`)."""

    def plan(self) -> list[Chunk]:
        """Every chunk of the study."""

    def run(self, chunk: Chunk, run_dir: Path | None = None) -> pd.DataFrame:
        """The rows of one chunk, computed here (in this process or on a Dask worker). `run_dir`: the run folder
        on this machine, for a kind that writes more than rows (a SITL flight's records)."""

    def default_workers(self) -> int:
        """LocalCluster worker processes when none are asked for."""
