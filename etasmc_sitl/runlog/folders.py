"""Run-folder naming: every command that writes a run folder and is given no --out writes a new one here."""

from __future__ import annotations

import datetime as _dt
import os
import tempfile
from pathlib import Path

from etasmc_sitl.errors import ConfigError

RUNS = Path("runs")


def default_out_dir(kind: str) -> Path:
    """runs/KIND-YYYYmmdd-HHMMSS-micro (relative to the working directory; `runs/` is ignored by git)."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S-%f")
    return RUNS / f"{kind}-{stamp}"


def check_out_dir(path: str | Path, flag: str = "--out") -> None:
    """ConfigError unless `path` is a folder that exists or can be made, without making it (a command refused
    later leaves nothing behind): a file there, a file or a read-only folder among its parents, or a parent
    where nothing can be created (`/proc`) is named with the reason."""
    p = Path(path)
    if p.exists():
        if not p.is_dir():
            raise ConfigError(f"{flag} {p}: a file is there; expected a folder (new or existing)")
        probe = p
    else:
        probe = p.absolute().parent
        while not probe.exists():
            probe = probe.parent
        if not probe.is_dir():
            raise ConfigError(f"{flag} {p}: {probe} is a file, so no folder can be made under it")
    try:
        tempfile.TemporaryDirectory(dir=probe, prefix=".etasmc-probe-").cleanup()
    except OSError as exc:
        raise ConfigError(f"{flag} {p}: no folder can be made in {probe} ({os.strerror(exc.errno or 0)})") from None
