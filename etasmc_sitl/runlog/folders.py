"""Run-folder naming: every command that writes a run folder and is given no --out writes a new one here."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path

RUNS = Path("runs")


def default_out_dir(kind: str) -> Path:
    """runs/KIND-YYYYmmdd-HHMMSS-micro (relative to the working directory; `runs/` is ignored by git)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return RUNS / f"{kind}-{stamp}"
