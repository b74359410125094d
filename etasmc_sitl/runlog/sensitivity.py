"""The sensitivity study's run folder: its tables (CSV), the scenario it ran (config.toml) and the plain
values a report needs of it (summary.json); written by the command after the runs, read by analysis.

    sensitivity_beta_tau.csv     (a) the proposed law, beta x tau
    sensitivity_alg37_knobs.csv  (a') Alg 37 at its stated D, beta x k1_factor x rho_b_fraction
    sensitivity_alg37_D.csv      (b) Alg 37 against its assumed bound D and its design factors
    pareto.csv                   (c) every honest run on the events-error plane, fronts flagged
    event_budget.csv             (c) each law's best error within an event budget, two error measures
    sign_chattering.csv          (d) events per follower with tanh(beta S) and sign(S)
    sign_window.csv              (d) follower 1's S_x_m, ideal and applied ut_x and events in a short window

Columns that repeat a scenario parameter keep its name (`beta`, `tau`, `alg37_k1_factor`, ...; docs/records.md).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace

import pandas as pd

from etasmc_sitl.errors import ConfigError
from etasmc_sitl.runlog import dictionary

TABLES = {"beta_tau": "sensitivity_beta_tau.csv", "alg37_knobs": "sensitivity_alg37_knobs.csv",
          "alg37_D": "sensitivity_alg37_D.csv", "pareto": "pareto.csv", "budget": "event_budget.csv",
          "sign": "sign_chattering.csv", "sign_window": "sign_window.csv"}
SUMMARY = "summary.json"
CONFIG = "config.toml"


@dataclass
class SensitivityRun:
    """A sensitivity run folder read back: its tables and `scenario`, the summary's values as attributes
    (scenario.proposed.beta, scenario.alg37.K1, scenario.time.duration_s, ...)."""

    folder: Path
    scenario: SimpleNamespace
    max_abs_d: float
    beta_tau: pd.DataFrame
    alg37_knobs: pd.DataFrame
    alg37_D: pd.DataFrame
    pareto: pd.DataFrame
    budget: pd.DataFrame
    sign: pd.DataFrame
    sign_window: pd.DataFrame


def write_sensitivity_run(out: Path, tables: dict[str, pd.DataFrame], summary: dict, config_toml: str) -> list[Path]:
    """Write every table, summary.json and config.toml into `out`; returns the paths written."""
    missing = sorted(set(TABLES) - set(tables))
    if missing:
        raise ConfigError(f"sensitivity run: tables {missing} missing; a run folder has {sorted(TABLES)}")
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for key, name in TABLES.items():
        dictionary.check(name, tables[key].columns)
        tables[key].to_csv(out / name, index=False, float_format="%.6g")
        paths.append(out / name)
    (out / SUMMARY).write_text(json.dumps(summary, indent=2))
    (out / CONFIG).write_text(config_toml)
    return paths + [out / SUMMARY, out / CONFIG]


def _namespace(d: dict) -> SimpleNamespace:
    return SimpleNamespace(**{k: _namespace(v) if isinstance(v, dict) else v for k, v in d.items()})


def read_sensitivity_run(folder: Path) -> SensitivityRun:
    folder = Path(folder)
    missing = [n for n in (*TABLES.values(), SUMMARY) if not (folder / n).is_file()]
    if missing:
        raise ConfigError(f"{folder}: not a sensitivity run folder (missing {', '.join(missing)})")
    summary = json.loads((folder / SUMMARY).read_text())
    frames = {k: pd.read_csv(folder / n) for k, n in TABLES.items()}
    return SensitivityRun(folder, _namespace(summary), float(summary["max_abs_d"]), **frames)
