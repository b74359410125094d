"""Study files of the Monte Carlo sweeps: TOML -> a study of its kind, a frozen, self-validating dataclass.

`mode` picks the kind: "numerical" (the default; `sweep.numerical.NumericalStudy`: many scenarios of the
numerical study per chunk) or "sitl" (`sweep.sitl.SitlStudy`: one SITL flight per scenario). Both implement
`sweep.protocol.Study`. Unknown keys are refused at every level, with the keys accepted.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from etasmc_sitl.config import build, read_toml
from etasmc_sitl.errors import ConfigError
from etasmc_sitl.sweep.numerical import NumericalStudy
from etasmc_sitl.sweep.protocol import Study
from etasmc_sitl.sweep.sitl import SitlStudy
from etasmc_sitl.validate import choice

KINDS: dict[str, type[NumericalStudy | SitlStudy]] = {k.mode: k for k in (NumericalStudy, SitlStudy)}


def load_study(path: str | Path) -> tuple[Study, dict[str, Any]]:
    """The study and its raw mapping (kept for the fingerprint and for the run folder's copy)."""
    p = Path(path)
    raw = read_toml(p)
    return study_from_dict(raw, where=str(p), base_dir=p.parent), raw


def study_from_dict(data: dict[str, Any], where: str = "study", base_dir: str | Path = ".") -> Study:
    """A study of the kind `data["mode"]` names (default "numerical"); `base_dir`: where its paths start."""
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: expected a table, got {type(data).__name__} {data!r}")
    kind = KINDS[choice(f"{where}: mode", data.get("mode", NumericalStudy.mode), KINDS)]
    if "base_dir" in data:
        raise ConfigError(f"{where}: unknown key 'base_dir' (it is set from the study file's folder)")
    keys = {k: v for k, v in data.items() if k != "mode"}
    return build(kind, {**keys, "base_dir": str(base_dir)}, where)
