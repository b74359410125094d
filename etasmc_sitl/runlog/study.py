"""The numerical study's run folder (`etasmc-sitl table1`):

    config.toml          the scenario as resolved
    summary.json         Theorem 1's omega, the switching and beta, Alg 37's K1 and rho_b
    table1.csv           Table 1: TABLE1_COLUMNS, one row per (algorithm, follower)
    zeno.csv             Theorem 2's bound per follower of the proposed law against the measured gaps
    observer.csv         the proposed law's observer: |d - dh| and corr(d, dh) per follower after the transient
    alg37_designs.csv    Alg 37 at the stated D and at D = the true max |d|, per follower
    broadcast.csv        the followers' messages to their neighbours ([communication]), per (algorithm, follower)
    timeseries.parquet   every sample (`records.write_timeseries`)

The writers take plain rows and text, so the study that fills them and the reports that read them never
meet; `read_table1` and `read_zeno` read them back.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from etasmc_sitl.runlog import dictionary
from etasmc_sitl.runlog.stats import TABLE1_COLUMNS

CONFIG, SUMMARY, TABLE1, ZENO, TIMESERIES = "config.toml", "summary.json", "table1.csv", "zeno.csv", "timeseries.parquet"
OBSERVER, ALG37_DESIGNS, BROADCAST = dictionary.OBSERVER, dictionary.ALG37_DESIGNS, dictionary.BROADCAST


def write_config_and_summary(out: Path, config_toml: str, summary: dict[str, Any]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / CONFIG).write_text(config_toml)
    (out / SUMMARY).write_text(json.dumps(summary, indent=2))


def write_tables(out: Path, table1_rows: list[dict], zeno_rows: list[dict], observer_rows: list[dict] = (),
                 alg37_design_rows: list[dict] = (), broadcast_rows: list[dict] = ()) -> None:
    """table1.csv (exactly TABLE1_COLUMNS), zeno.csv, observer.csv (when the proposed law ran),
    alg37_designs.csv (when Alg 37 ran) and broadcast.csv, their columns checked against the data dictionary."""
    import pandas as pd

    out.mkdir(parents=True, exist_ok=True)
    zeno = pd.DataFrame(zeno_rows)          # no rows (the proposed law not run): an empty file, as before
    dictionary.check(TABLE1, TABLE1_COLUMNS)
    dictionary.check(ZENO, zeno.columns)
    pd.DataFrame(table1_rows).reindex(columns=TABLE1_COLUMNS).to_csv(out / TABLE1, index=False)
    zeno.to_csv(out / ZENO, index=False)
    if observer_rows:
        observer = pd.DataFrame(list(observer_rows)).reindex(columns=dictionary.columns(OBSERVER))
        dictionary.check(OBSERVER, observer.columns)
        observer.to_csv(out / OBSERVER, index=False, float_format="%.6g")
    if alg37_design_rows:
        designs = pd.DataFrame(list(alg37_design_rows)).reindex(columns=dictionary.columns(ALG37_DESIGNS))
        designs.to_csv(out / ALG37_DESIGNS, index=False, float_format="%.6g")
    if broadcast_rows:
        sent = pd.DataFrame(list(broadcast_rows)).reindex(columns=dictionary.columns(BROADCAST))
        dictionary.check(BROADCAST, sent.columns)
        sent.to_csv(out / BROADCAST, index=False, float_format="%.6g")


def read_table1(out: Path):
    import pandas as pd

    return pd.read_csv(Path(out) / TABLE1)


def read_zeno(out: Path):
    import pandas as pd

    return pd.read_csv(Path(out) / ZENO)


def read_observer(out: Path):
    """observer.csv, or None for a run without the proposed law (or written before the file existed)."""
    import pandas as pd

    path = Path(out) / OBSERVER
    return pd.read_csv(path) if path.is_file() else None
